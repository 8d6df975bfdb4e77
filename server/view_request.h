// Operator view requests at the gRPC edge: a v1::ViewRequest with every default resolved into
// what the renderer takes, and checked against the daemon's limits.
#pragma once

#include "absl/status/statusor.h"
#include "excaview/v1/excaview.pb.h"
#include "scene/renderer.h"
#include "scene/virtual_camera.h"

namespace excaview::server {

struct ViewLimits {
  int max_width = scene::kMaxViewSize;
  int max_height = scene::kMaxViewSize;
  double max_fps = 0.0;  // 0 = no daemon-wide cap
};

struct ResolvedView {
  scene::VirtualCamera camera;
  scene::RenderOptions options;
  int jpeg_quality = 85;
  double max_fps = 0.0;  // 0 = as fast as new states arrive and the client reads
  std::uint64_t request_id = 0;
};

constexpr int kDefaultViewWidth = 1280;
constexpr int kDefaultViewHeight = 720;
constexpr double kDefaultBirdseyeMetresPerPixel = 0.02;
constexpr int kDefaultJpegQuality = 85;

// INVALID_ARGUMENT for malformed fields (the message names the field), RESOURCE_EXHAUSTED
// for a size above `limits`.
absl::StatusOr<ResolvedView> ResolveViewRequest(const v1::ViewRequest& request, const ViewLimits& limits);

// The geometry a frame was rendered with, poses in both frames at this swing angle.
v1::ViewGeometry ViewGeometryToProto(const scene::VirtualCamera& camera, double swing_rad);

}  // namespace excaview::server
