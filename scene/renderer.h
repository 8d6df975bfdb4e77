// The arbitrary-viewpoint renderer (seed 000 §3): fisheye images projected onto the dome, the
// machine's arm removed by per-vertex camera masks, the machine drawn as a CG model.
//
// Two stages, as the server runs them:
//  - PrepareFrame (once per sensor frame, shared by every viewer): validate and pose the
//    machine, build the frame's top-level scenes, run the occlusion pass, keep the images.
//    The result is immutable and can be read by any number of render threads.
//  - Render (per viewer): one primary ray per pixel into dome + machine; dome hits are
//    projected exactly into the two cameras with the smallest incidence angle among those the
//    mask allows (Eq. 4-6) and bilinearly sampled; machine hits are textured and shaded.
#pragma once

#include <memory>
#include <vector>

#include <opencv2/core.hpp>

#include "absl/status/statusor.h"
#include "scene/dome.h"
#include "scene/dome_camera_map.h"
#include "scene/embree_device.h"
#include "scene/image_io.h"
#include "scene/machine_model.h"
#include "scene/machine_scene.h"
#include "scene/occlusion_pass.h"
#include "scene/rig.h"
#include "scene/virtual_camera.h"

namespace excaview::scene {

enum class RenderMode {
  kProposed,      // arm removed: only cameras that see past the machine (seed 000)
  kConventional,  // every camera that images the point, the arm smeared on the dome
};
enum class ArmStyle { kSolid, kGhost, kHidden };

struct RenderOptions {
  RenderMode mode = RenderMode::kProposed;
  ArmStyle arm = ArmStyle::kSolid;
  float ghost_opacity = 0.35f;
};

// What does not change while a viewer holds still: per pixel, the dome triangle its ray hits
// and where that point lands in each camera that images it (the best kMaxCandidates by
// incidence angle, sorted). With it a frame costs a mask test and one or two texture samples
// per pixel; only pixels the machine can cover are traced again. About 37 bytes per pixel.
struct ViewCache {
  static constexpr int kMaxCandidates = 4;
  struct Candidate {
    std::uint8_t camera;
    std::uint16_t u, v;      // pixel in the camera, 1/16 px fixed point
    std::uint16_t incidence; // radians * kIncidenceScale
  };
  static constexpr float kPixelScale = 16.0f;
  static constexpr float kIncidenceScale = 65535.0f / 3.2f;

  // The view it was built for, in the upper frame.
  Eigen::Matrix4d upper_from_view = Eigen::Matrix4d::Zero();
  VirtualCamera view;
  std::vector<std::uint32_t> triangle;  // per pixel; kNoHit where the ray leaves the dome
  std::vector<std::uint8_t> count;      // candidates per pixel
  std::vector<Candidate> candidates;    // kMaxCandidates per pixel
  static constexpr std::uint32_t kNoHit = 0xFFFFFFFFu;

  bool Matches(const VirtualCamera& v, const Eigen::Isometry3d& upper_from_v) const;
  size_t Bytes() const;
};

// One sensor frame, ready to render.
struct FrameState {
  JointAngles joint_angles;                       // validated
  double swing_rad = 0.0;
  std::vector<Eigen::Isometry3d> upper_from_links;
  ScenePtr render_scene;                          // instance 0: dome, then visual links
  std::vector<int> render_instance_link;          // instance id -> link index (-1: dome)
  ScenePtr occluder_scene;                        // moving hulls, upper frame
  std::vector<CameraMask> vertex_mask;            // proposed per-vertex camera mask
  std::vector<cv::Mat> images;                    // RGB8 per rig camera
  OcclusionStats occlusion;
};

class Renderer {
 public:
  // Loads the machine, builds the dome and the dome-camera map. Long for big domes (about a
  // second per 100k vertices and camera); prints nothing, the caller reports progress.
  static absl::StatusOr<std::unique_ptr<Renderer>> Create(const Rig& rig,
                                                          std::shared_ptr<EmbreeDevice> device);

  // `images[c]` belongs to rig camera c, RGB8, at the camera model's resolution.
  absl::StatusOr<std::shared_ptr<const FrameState>> PrepareFrame(const JointAngles& angles,
                                                                 std::vector<cv::Mat> images) const;

  // Renders into `rgb` (resized to the view, RGB8). The view must be valid.
  // With `cache` (one per viewer), dome hits and camera projections are reused across frames
  // while the view stays where it was in the upper frame; the cache rebuilds itself otherwise.
  void Render(const FrameState& frame, const VirtualCamera& view, const RenderOptions& options,
              cv::Mat* rgb, ViewCache* cache = nullptr) const;

  const Rig& rig() const { return rig_; }
  const MachineModel& machine() const { return *machine_; }
  const MachineScenes& machine_scenes() const { return *machine_scenes_; }
  const DomeMesh& dome() const { return dome_; }
  const DomeCameraMap& dome_camera_map() const { return map_; }
  RTCScene dome_scene() const { return dome_scene_.get(); }

 private:
  Renderer() = default;
  void BuildViewCache(const VirtualCamera& view, const Eigen::Isometry3d& upper_from_view, ViewCache* cache) const;
  // Projects dome point `p` (upper frame) into camera `c`: its pixel and incidence angle
  // (seed 000 Eq. 4). False when the camera does not image it inside its picture.
  bool ProjectDomePoint(int c, const Eigen::Vector3f& p, Eigen::Vector2d* pixel, float* incidence) const;

  Rig rig_;
  std::shared_ptr<EmbreeDevice> device_;
  std::unique_ptr<MachineModel> machine_;
  std::unique_ptr<MachineScenes> machine_scenes_;
  DomeMesh dome_;
  ScenePtr dome_scene_;
  DomeCameraMap map_;
  std::vector<Eigen::Matrix<float, 3, 4>> cam_from_upper_;  // per camera
  std::vector<Eigen::AlignedBox3f> link_bounds_;            // visual mesh bounds, link frame
};

// Seed 000 Eq. 6: weight of the camera with the smaller incidence angle, given the difference
// of the two smallest incidence angles.
inline float BlendAlpha(float theta_diff, float theta_th) {
  if (theta_diff >= theta_th) return 1.0f;
  return 0.5f * (1.0f + std::sin(theta_diff / (2.0f * theta_th) * static_cast<float>(M_PI)));
}

}  // namespace excaview::scene
