#include "server/view_request.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "calib/rigid.h"
#include "scene/machine_model.h"

namespace excaview::server {
namespace {

const char* PresetName(v1::ViewPreset preset) {
  switch (preset) {
    case v1::VIEW_PRESET_REAR: return "rear";
    case v1::VIEW_PRESET_LEFT: return "left";
    case v1::VIEW_PRESET_RIGHT: return "right";
    case v1::VIEW_PRESET_FRONT_HIGH: return "front-high";
    case v1::VIEW_PRESET_OPERATOR: return "operator";
    default: return "birdseye";
  }
}

// The REP-103 body pose whose forward axis is the optical z axis.
v1::ViewPose BodyPoseFromOptical(const Eigen::Isometry3d& parent_from_optical) {
  Eigen::Matrix3d optical_from_body;
  optical_from_body << 0, -1, 0,
                       0, 0, -1,
                       1, 0, 0;
  const Eigen::Matrix3d r = parent_from_optical.linear() * optical_from_body;
  const Eigen::Vector3d rpy = calib::RpyFromRotation(r);
  v1::ViewPose pose;
  pose.set_x_m(parent_from_optical.translation().x());
  pose.set_y_m(parent_from_optical.translation().y());
  pose.set_z_m(parent_from_optical.translation().z());
  pose.set_roll_rad(rpy.x());
  pose.set_pitch_rad(rpy.y());
  pose.set_yaw_rad(rpy.z());
  return pose;
}

}  // namespace

absl::StatusOr<ResolvedView> ResolveViewRequest(const v1::ViewRequest& request, const ViewLimits& limits) {
  ResolvedView out;
  out.request_id = request.request_id();

  int width = request.width(), height = request.height();
  if (width < 0 || height < 0) {
    return absl::InvalidArgumentError(absl::StrCat("width and height must not be negative, got ", width, "x", height));
  }
  if (width == 0 && height == 0) {
    width = kDefaultViewWidth;
    height = kDefaultViewHeight;
  } else if (width == 0) {
    width = static_cast<int>(std::lround(height * 16.0 / 9.0));
  } else if (height == 0) {
    height = static_cast<int>(std::lround(width * 9.0 / 16.0));
  }
  width = std::max(width, 1);
  height = std::max(height, 1);
  if (width > limits.max_width || height > limits.max_height) {
    return absl::ResourceExhaustedError(absl::StrCat("view ", width, "x", height, " is larger than this daemon allows (",
                                                     limits.max_width, "x", limits.max_height, ")"));
  }

  const double mpp = request.metres_per_pixel();
  if (!std::isfinite(mpp) || mpp < 0.0 || mpp >= 10.0) {
    return absl::InvalidArgumentError(absl::StrCat("metres_per_pixel must be in (0, 10) or 0 for the default, got ", mpp));
  }
  const double fov = request.horizontal_fov_deg();
  if (!std::isfinite(fov) || (fov != 0.0 && !(fov > 1.0 && fov < 170.0))) {
    return absl::InvalidArgumentError(absl::StrCat("horizontal_fov_deg must be in (1, 170) or 0 for the default, got ", fov));
  }

  if (request.has_pose()) {
    const v1::ViewPose& p = request.pose();
    for (double v : {p.x_m(), p.y_m(), p.z_m(), p.roll_rad(), p.pitch_rad(), p.yaw_rad()}) {
      if (!std::isfinite(v)) return absl::InvalidArgumentError("pose: every coordinate must be finite");
    }
    out.camera.width = width;
    out.camera.height = height;
    out.camera.frame = request.pose_frame() == v1::POSE_FRAME_UPPER ? scene::ViewFrame::kUpper : scene::ViewFrame::kBase;
    out.camera.parent_from_view = scene::OpticalFromBodyPose({p.x_m(), p.y_m(), p.z_m()}, {p.roll_rad(), p.pitch_rad(), p.yaw_rad()});
    out.camera.projection = request.projection() == v1::PROJECTION_ORTHOGRAPHIC ? scene::Projection::kOrthographic
                                                                              : scene::Projection::kPinhole;
    out.camera.horizontal_fov_deg = fov != 0.0 ? fov : 90.0;
    out.camera.metres_per_pixel = mpp != 0.0 ? mpp : kDefaultBirdseyeMetresPerPixel;
  } else {
    if (!v1::ViewPreset_IsValid(request.preset())) {
      return absl::InvalidArgumentError(absl::StrCat("preset: unknown value ", request.preset()));
    }
    auto cam = scene::ViewPreset(PresetName(request.preset()), width, height, mpp != 0.0 ? mpp : kDefaultBirdseyeMetresPerPixel);
    if (!cam.ok()) return absl::InvalidArgumentError(cam.status().message());
    out.camera = *cam;
    if (fov != 0.0) out.camera.horizontal_fov_deg = fov;
    if (request.projection() == v1::PROJECTION_ORTHOGRAPHIC) out.camera.projection = scene::Projection::kOrthographic;
    if (request.projection() == v1::PROJECTION_PINHOLE) out.camera.projection = scene::Projection::kPinhole;
    if (out.camera.projection == scene::Projection::kOrthographic && mpp == 0.0)
      out.camera.metres_per_pixel = kDefaultBirdseyeMetresPerPixel;
  }
  if (auto s = out.camera.Validate(); !s.ok()) return absl::InvalidArgumentError(s.message());

  if (!v1::RenderMode_IsValid(request.mode())) return absl::InvalidArgumentError(absl::StrCat("mode: unknown value ", request.mode()));
  if (!v1::ArmStyle_IsValid(request.arm())) return absl::InvalidArgumentError(absl::StrCat("arm: unknown value ", request.arm()));
  out.options.mode = request.mode() == v1::RENDER_MODE_CONVENTIONAL ? scene::RenderMode::kConventional : scene::RenderMode::kProposed;
  out.options.arm = request.arm() == v1::ARM_STYLE_GHOST    ? scene::ArmStyle::kGhost
                    : request.arm() == v1::ARM_STYLE_HIDDEN ? scene::ArmStyle::kHidden
                                                            : scene::ArmStyle::kSolid;
  const double ghost = request.ghost_opacity();
  if (!std::isfinite(ghost) || ghost < 0.0 || ghost > 1.0) {
    return absl::InvalidArgumentError(absl::StrCat("ghost_opacity must be in (0, 1] or 0 for the default, got ", ghost));
  }
  if (ghost > 0.0) out.options.ghost_opacity = static_cast<float>(ghost);

  if (request.has_depth_layers()) {
    const v1::DepthLayers& d = request.depth_layers();
    struct Layer { const char* name; v1::Toggle toggle; unsigned bit; };
    const Layer layers[] = {{"surface", d.surface(), scene::kDepthSurface},
                            {"wireframe", d.wireframe(), scene::kDepthWireframe},
                            {"points", d.points(), scene::kDepthPoints}};
    for (const Layer& l : layers) {
      if (!v1::Toggle_IsValid(l.toggle)) {
        return absl::InvalidArgumentError(absl::StrCat("depth_layers.", l.name, ": unknown value ", l.toggle));
      }
      if (l.toggle == v1::TOGGLE_ON) out.options.depth.layers |= l.bit;
      if (l.toggle == v1::TOGGLE_OFF) out.options.depth.layers &= ~l.bit;
    }
    if (!v1::Toggle_IsValid(d.legend())) {
      return absl::InvalidArgumentError(absl::StrCat("depth_layers.legend: unknown value ", d.legend()));
    }
    out.options.depth_legend = d.legend() == v1::TOGGLE_ON;
    const double range = d.height_range_m();
    if (!std::isfinite(range) || range < 0.0 || range > 100.0) {
      return absl::InvalidArgumentError(
          absl::StrCat("depth_layers.height_range_m must be in (0, 100] or 0 for the default, got ", range));
    }
    if (range > 0.0) out.options.depth.height_range_m = static_cast<float>(range);
  }

  const int quality = request.jpeg_quality();
  if (quality < 0 || quality > 100) return absl::InvalidArgumentError(absl::StrCat("jpeg_quality must be in 1..100, got ", quality));
  out.jpeg_quality = quality == 0 ? kDefaultJpegQuality : quality;

  const double fps = request.max_fps();
  if (!std::isfinite(fps) || fps < 0.0) return absl::InvalidArgumentError(absl::StrCat("max_fps must be >= 0, got ", fps));
  out.max_fps = fps;
  if (limits.max_fps > 0.0 && (out.max_fps == 0.0 || out.max_fps > limits.max_fps)) out.max_fps = limits.max_fps;
  return out;
}

v1::ViewGeometry ViewGeometryToProto(const scene::VirtualCamera& camera, double swing_rad) {
  v1::ViewGeometry g;
  const bool pinhole = camera.projection == scene::Projection::kPinhole;
  g.set_projection(pinhole ? v1::PROJECTION_PINHOLE : v1::PROJECTION_ORTHOGRAPHIC);
  g.set_width(camera.width);
  g.set_height(camera.height);
  if (pinhole) g.set_horizontal_fov_deg(camera.horizontal_fov_deg);
  else g.set_metres_per_pixel(camera.metres_per_pixel);
  const Eigen::Isometry3d base_from_upper = scene::MachineModel::BaseFromUpper(swing_rad);
  const Eigen::Isometry3d upper_from_view =
      camera.frame == scene::ViewFrame::kUpper ? camera.parent_from_view : base_from_upper.inverse() * camera.parent_from_view;
  *g.mutable_pose_in_upper() = BodyPoseFromOptical(upper_from_view);
  *g.mutable_pose_in_base() = BodyPoseFromOptical(base_from_upper * upper_from_view);
  return g;
}

}  // namespace excaview::server
