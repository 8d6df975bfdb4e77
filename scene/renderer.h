// The arbitrary-viewpoint renderer (seed 000 §3): fisheye images projected onto the dome, the
// machine's arm removed by per-vertex camera masks, the machine drawn as a CG model.
//
// Two stages, as the server runs them:
//  - PrepareFrame (once per sensor frame, shared by every viewer): validate and pose the
//    machine, build the frame's top-level scenes, run the occlusion pass, keep the images.
//    The result is immutable and can be read by any number of render threads.
//  - Render (per viewer): one primary ray per pixel into dome + machine; a dome hit takes its
//    place in the two cameras with the smallest incidence angle among those the mask allows
//    (Eq. 4-6) from its triangle's corners (each dome vertex is mapped into every camera once
//    per rig, like texture coordinates) and is bilinearly sampled there; machine hits are
//    textured and shaded.
#pragma once

#include <array>
#include <functional>
#include <memory>
#include <vector>

#include <opencv2/core.hpp>

#include "absl/status/statusor.h"
#include "scene/dome.h"
#include "scene/dome_camera_map.h"
#include "scene/depth_layers.h"
#include "scene/dome_raster.h"
#include "scene/dome_texture.h"
#include "scene/embree_device.h"
#include "scene/image_io.h"
#include "scene/machine_model.h"
#include "scene/machine_scene.h"
#include "scene/occlusion_pass.h"
#include "scene/pixel_rays.h"
#include "scene/rig.h"
#include "scene/virtual_camera.h"

namespace excaview::scene {

enum class RenderMode {
  kProposed,      // arm removed: only cameras that see past the machine (seed 000)
  kConventional,  // every camera that images the point, the arm smeared on the dome
};
enum class ArmStyle { kSolid, kGhost, kHidden };
// Where a view's dome pixels take their colours from.
enum class DomeSampling {
  kCameras,  // straight from the camera images, per pixel (exact: one resampling)
  kTexture,  // from the frame's dome texture (scene/dome_texture.h): blended once per frame and
             // shared by every view; falls back to kCameras on a renderer built without one
};

struct RenderOptions {
  RenderMode mode = RenderMode::kProposed;
  ArmStyle arm = ArmStyle::kSolid;
  float ghost_opacity = 0.35f;
  DomeSampling dome = DomeSampling::kCameras;
  // How the frame's RGB-D depth mesh is drawn, if it has one (scene/depth_layers.h); layers 0
  // leaves the dome's flat ground as the only ground.
  DepthLayerStyle depth;
  // Draw the height colour map's legend into the frame when the wireframe is on and drawn.
  bool depth_legend = false;
};

// What does not change while a viewer holds still in the upper frame: per pixel, the dome
// triangle its ray hits, where that point lands in each camera that images it (the best
// kMaxCandidates by incidence angle, sorted), and the links fixed in the upper frame, already
// shaded. With it a frame costs a mask lookup and one or two texture samples per pixel; only
// tiles the moving links can cover are traced again. 40 bytes per pixel.
struct ViewCache {
  static constexpr int kMaxCandidates = DomeSampleRecord::kMaxCandidates;
  static constexpr std::uint16_t kNoCamera = DomeSampleRecord::kNoCamera;
  static constexpr std::uint32_t kNoHit = DomeSampleRecord::kNoHit;
  static constexpr float kIncidenceScale = DomeSampleRecord::kIncidenceScale;
  using DomePixel = DomeSampleRecord;  // kNoHit where the pixel's ray leaves the dome

  // The view it was built for, in the upper frame.
  Eigen::Matrix4d upper_from_view = Eigen::Matrix4d::Zero();
  VirtualCamera view;
  int uv_shift = 4;  // fractional bits of `uv`: the most that fit the rig's widest camera
  std::vector<DomePixel> dome;
  // The links fixed in the upper frame: 0xAABBGGRR with AA = 0xFF where one is hit.
  std::vector<std::uint32_t> body_rgb;
  std::vector<float> body_depth;  // ray distance to that hit, +inf elsewhere
  std::vector<std::uint8_t> tile_moving;  // per frame scratch: tiles the moving links can cover
  DomeRaster raster;                      // scratch: the dome (or the machine) drawn into the newest view
  bool raster_holds_dome = false;         // the dome, for the view of last_view
  DepthLayerImage depth_layer;            // scratch: the depth mesh drawn into the newest view
  // The view of the newest frame, to tell a viewer that holds still from one that moves.
  VirtualCamera last_view;
  Eigen::Vector2i last_view_size = Eigen::Vector2i::Zero();
  Eigen::Matrix4d last_upper_from_view = Eigen::Matrix4d::Zero();
  int renders_of_last_view = 0;  // consecutive renders of it, the newest included

  bool Matches(const VirtualCamera& v, const Eigen::Isometry3d& upper_from_v) const;
  // Everything it holds, scratch buffers included, bytes.
  size_t Bytes() const;
};

// One sensor frame, ready to render.
struct FrameState {
  JointAngles joint_angles;                       // validated
  double swing_rad = 0.0;
  std::vector<Eigen::Isometry3d> upper_from_links;
  ScenePtr machine_scene;                         // visual meshes of every link
  std::vector<int> machine_instance_link;         // instance id -> link index
  ScenePtr moving_scene;                          // visual meshes of the links that move
  std::vector<int> moving_instance_link;          // instance id -> link index
  ScenePtr occluder_scene;                        // moving hulls, upper frame
  std::vector<CameraMask> vertex_mask;            // proposed per-vertex camera mask
  std::vector<CameraMask> triangle_mask;          // AND of its vertices' masks, per triangle
  CameraMask usable_cameras = 0xFF;               // as given to PrepareFrame
  // Conventional mode's per-triangle mask when some camera is not usable (else empty: the
  // renderer's field-of-view mask).
  std::vector<CameraMask> conventional_triangle_mask;
  std::vector<BoundingSphere> moving_spheres;     // bound the moving links, upper frame
  std::vector<cv::Mat> images;                    // RGB8 per rig camera
  // Per camera: images[c] and its halvings. A view samples the level whose pixels are about
  // as large as its own footprint: sharper sampling would alias and touch more memory.
  static constexpr int kMipLevels = 3;
  std::vector<std::array<cv::Mat, kMipLevels>> mips;
  // Per camera: the level its image was given at (0: the calibrated size; l: 1/2^l of it).
  // Finer levels are empty and views sample this one there.
  std::vector<int> base_level;
  // The same as the samplers read it, per camera and wanted level: the level sampled (the
  // wanted one, or the base level where that is finer) and its pixels, one load away instead
  // of through cv::Mat's fields for every sample.
  struct MipPlane {
    const std::uint8_t* data = nullptr;
    size_t step = 0;
    int cols = 0, rows = 0, level = 0;
  };
  std::vector<std::array<MipPlane, kMipLevels>> planes;
  OcclusionStats occlusion;
  // The RGB-D depth mesh to draw with this frame (null: none), and where it lies in the upper
  // frame at this frame's swing (a mesh kept from an earlier frame has turned with the swing).
  std::shared_ptr<const DepthMeshFrame> depth;
  Eigen::Isometry3f upper_from_depth_mesh = Eigen::Isometry3f::Identity();
  // The dome texture per render mode (proposed, conventional), blended on demand; null when
  // the renderer has none.
  std::unique_ptr<DomeTextureFrame> texture[2];
  // Every link's visual mesh posed in the upper frame, one vertex array for all links (with a
  // dome texture only: views through it rasterise the machine instead of tracing it).
  std::vector<Eigen::Vector3f> machine_positions;
};

struct RendererOptions {
  // Build the dome texture's records (scene/dome_texture.h): a second or two at start-up and
  // about 150 MB for the default dome, paid once; DomeSampling::kTexture needs it.
  bool dome_texture = false;
  DomeTextureOptions texture;
};

class Renderer {
 public:
  // Loads the machine, builds the dome and the dome-camera map. Long for big domes (about a
  // second per 100k vertices and camera); prints nothing, the caller reports progress.
  static absl::StatusOr<std::unique_ptr<Renderer>> Create(const Rig& rig,
                                                          std::shared_ptr<EmbreeDevice> device,
                                                          const RendererOptions& options = {});

  // `images[c]` belongs to rig camera c, RGB8, at the camera model's resolution or at one of
  // its halvings (1/2, 1/4; rounded up, as a JPEG decoder scales). Cameras whose bit is not in
  // `usable` (one that fell silent, one that never sent) take part in no blend, in either
  // mode: the dome shows what the others see there, or black. `depth` (optional) is the RGB-D
  // depth mesh current at this frame; it is drawn in front of the dome's ground.
  absl::StatusOr<std::shared_ptr<const FrameState>> PrepareFrame(const JointAngles& angles,
                                                                 std::vector<cv::Mat> images,
                                                                 CameraMask usable = 0xFF,
                                                                 std::shared_ptr<const DepthMeshFrame> depth = nullptr) const;
  // PrepareFrame in two halves, for a caller that decodes the images meanwhile: PoseFrame
  // needs only the joint angles (validation, forward kinematics, the top-level scenes, the
  // occlusion pass and its triangle masks), FinishFrame adds the images, the usable cameras'
  // masks, the pyramids and the depth mesh, with PrepareFrame's errors for them. PrepareFrame
  // is the one after the other, the images checked first. A posed frame is finished once.
  absl::StatusOr<std::shared_ptr<FrameState>> PoseFrame(const JointAngles& angles) const;
  absl::StatusOr<std::shared_ptr<const FrameState>> FinishFrame(std::shared_ptr<FrameState> posed,
                                                                std::vector<cv::Mat> images, CameraMask usable = 0xFF,
                                                                std::shared_ptr<const DepthMeshFrame> depth = nullptr) const;

  // Renders into `rgb` (resized to the view, RGB8). The view must be valid.
  // Where `view` is in the upper frame at `frame`'s swing (a view in the base frame turns
  // the other way as the machine swings).
  static Eigen::Isometry3d UpperFromView(const FrameState& frame, const VirtualCamera& view);
  // With `cache` (one per viewer), dome hits and camera projections are reused across frames
  // while the view stays where it was in the upper frame. A view that changes every frame is
  // drawn without it (the dome rasterised, not traced, or with DomeSampling::kTexture from the
  // frame's dome texture); one held still gets it, in either sampling: from its second frame
  // through the cameras, from its third through the texture.
  // The depth mesh is rasterised with a cache and traced (its Embree scene) without one.
  //
  // `abandon`, where given, is asked while a moving view through the dome texture is shaded
  // (between rows of blocks, from the render's threads) with the share of rows shaded so far;
  // true stops the render there and Render returns false, its picture unfinished. A server
  // uses it to drop a frame of an older sensor state once a newer one is ready.
  bool Render(const FrameState& frame, const VirtualCamera& view, const RenderOptions& options,
              cv::Mat* rgb, ViewCache* cache = nullptr, const std::function<bool(double)>* abandon = nullptr) const;

  const Rig& rig() const { return rig_; }
  const MachineModel& machine() const { return *machine_; }
  const MachineScenes& machine_scenes() const { return *machine_scenes_; }
  const DomeMesh& dome() const { return dome_; }
  const DomeCameraMap& dome_camera_map() const { return map_; }
  RTCScene dome_scene() const { return dome_scene_.get(); }
  // Null unless built with RendererOptions::dome_texture.
  const DomeTextureLayout* dome_texture() const { return texture_.get(); }
  // Through the texture, blocks of 8 x 8 pixels that see one smooth piece of the dome take
  // their texture coordinates from their corners (and 4 x 4 tiles from theirs); off, every
  // pixel's coordinates are evaluated exactly: the reference the blocks must match (tests).
  // Set before rendering, not during.
  void set_smooth_texture_blocks(bool on) { smooth_texture_blocks_ = on; }
  // Through the texture the machine is rasterised with only the front faces of links seen
  // from outside (DomeRaster::FaceRanges); off, both faces of all: the reference (tests).
  // Set before rendering, not during.
  void set_machine_front_faces_only(bool on) { machine_front_faces_only_ = on; }
  // Through the texture, a solid machine's tile skips the dome when every pixel's machine
  // point is inside the dome's solid with the eye (the dome is then behind it); off, the dome
  // is evaluated under every machine tile: the reference (tests). Set before rendering.
  void set_machine_tiles_skip_dome(bool on) { machine_tiles_skip_dome_ = on; }

 private:
  Renderer() = default;
  // One image per rig camera, RGB8, at the calibrated size or a halving of it: the level each
  // is at, or InvalidArgument naming the camera.
  absl::Status CheckImages(const std::vector<cv::Mat>& images, std::vector<int>* base_level) const;
  // One ray per pixel; with `raster` the dome comes from it instead of being traced, with
  // `from_texture` from the analytic dome and the frame's texture. With `machine_raster` (the
  // machine drawn into this view) the machine's pixels come from it instead of being traced.
  // `depth` (may be null) is the depth mesh drawn into this view.
  // False when `abandon` stopped it (through the texture only).
  bool RenderDirect(const FrameState& frame, const Eigen::Isometry3d& upper_from_view, const VirtualCamera& view,
                    const RenderOptions& options, const DepthLayerImage* depth, cv::Mat* rgb,
                    const DomeRaster* raster = nullptr, bool from_texture = false,
                    const DomeRaster* machine_raster = nullptr,
                    const std::function<bool(double)>* abandon = nullptr) const;
  // The dome texture's records: every texel's dome point mapped into the cameras.
  void BuildTextureRecords();
  // Blends one tile of the frame's texture for `mode` into `texels`.
  void FillTextureTile(const FrameState& frame, RenderMode mode, DomePart part, int level, int tile,
                       std::uint32_t* texels) const;
  // Colour of a dome point from its record, by the frame's per-triangle masks (Eq. 4-6).
  void ShadeRecord(const FrameState& frame, const CameraMask* tri_mask, const DomeSampleRecord& record, int to16,
                   std::uint8_t* out) const;
  struct TextureTile;
  // The analytic dome under one tile's rays: distance and texture place per pixel. Without
  // `exact_distance` (no machine ray needs the dome's distance as its limit) smooth tiles are
  // interpolated from their corners.
  void TextureDomeTile(const PixelRays& rays, int x0, int y0, bool exact_distance, TextureTile* out) const;
  // Shades the kTextureBlock x kTextureBlock pixels at (x0, y0), which nothing but the dome
  // covers, from the frame's texture, if they see one smooth piece of the dome: the texture
  // coordinates interpolated from the block's corners are then within 0.02 texels of
  // the exact ones. False, with nothing written, otherwise.
  bool ShadeSmoothTextureBlock(const FrameState& frame, RenderMode mode, const DomeTextureFrame& texture,
                               const PixelRays& rays, int x0, int y0, cv::Mat* rgb) const;
  static constexpr int kTextureBlock = 8;
  void RenderCached(const FrameState& frame, const RenderOptions& options, const DepthLayerImage* depth,
                    ViewCache* cache, cv::Mat* rgb) const;
  // Reads cache->raster, which must hold this view's dome: a view gets its cache on its second
  // frame, and its first drew the raster.
  void BuildViewCache(const VirtualCamera& view, const Eigen::Isometry3d& upper_from_view, ViewCache* cache) const;
  // Which of the machine's links the view's raster draws with their front faces only.
  DomeRaster::FaceRanges MachineFaces(const FrameState& frame, const VirtualCamera& view,
                                      const Eigen::Isometry3d& upper_from_view) const;
  struct TileProjections;
  struct TilePacket;
  struct DomeTile;
  // Pixel (or texel) i of a mapped tile as a record: its triangle and its best candidates.
  static void WriteRecord(const DomeTile& tile, int i, float uv_scale, DomeSampleRecord* out);
  // Traces one tile's 16 rays against the dome (`packet` keeps them) and projects the hits.
  void TraceDomeTile(const PixelRays& rays, int x0, int y0, RTCIntersectContext* context, TilePacket* packet,
                     DomeTile* out) const;
  // Per dome triangle, the cameras a pixel may blend in `mode` (the frame's usable cameras
  // only).
  const CameraMask* AllowedCameras(const FrameState& frame, RenderMode mode) const;
  // The dome hits of one tile from the rasterised dome: triangle, distance, barycentrics.
  void RasterDomeTile(const DomeRaster& raster, const PixelRays& rays, int x0, int y0, DomeTile* out) const;
  // Maps the dome hits of one 4 x 4 tile (triangle and barycentric coordinates) into every
  // camera that images them and picks each one's mip level from its neighbours in the tile.
  void ProjectTile(const int has_point[16], const unsigned prims[16], const float bary_u[16], const float bary_v[16],
                   TileProjections* out) const;
  // Textured, shaded colour of a machine hit (0..255), seen along `d` (upper frame) by a pixel
  // `footprint_m` wide there (PixelRays::Footprint), which picks the texture's level.
  Eigen::Vector3f ShadeMachine(int link, const Eigen::Isometry3d& upper_from_link, unsigned prim, float u, float v,
                               const Eigen::Vector3f& ng_link, const Eigen::Vector3f& d, float footprint_m) const {
    return ShadeMachineUpper(link, prim, u, v, upper_from_link.linear().cast<float>() * ng_link, d, footprint_m);
  }
  // The same with the surface normal `n_upper` (any length) already in the upper frame.
  Eigen::Vector3f ShadeMachineUpper(int link, unsigned prim, float u, float v, const Eigen::Vector3f& n_upper,
                                    const Eigen::Vector3f& d, float footprint_m) const {
    return ShadeMachineTexel(link, PlaceMachineTexel(link, prim, u, v, footprint_m), n_upper.normalized(), d);
  }
  // The same in two steps, so that a tile can find all its texels (and have them fetched)
  // before it reads the first: where the hit samples its link's texture (p null: the link has
  // none), and the colour from there.
  // 16 bytes, so that PlaceMachineTexel returns it in two registers: through memory, the
  // caller's wide load of the narrower stores stalled on store forwarding.
  struct MachineTexel {
    const std::uint32_t* p = nullptr;  // top-left texel
    std::int32_t stride = 0;           // texels per row
    std::uint16_t fx = 0, fy = 0;      // fractions in 1/16 (0 - 16)
  };
  static_assert(sizeof(MachineTexel) == 16, "returned in two registers");
  MachineTexel PlaceMachineTexel(int link, unsigned prim, float u, float v, float footprint_m) const;
  // Its texel shaded for a surface of unit normal `n` (upper frame) seen along `d`.
  Eigen::Vector3f ShadeMachineTexel(int link, const MachineTexel& texel, const Eigen::Vector3f& n,
                                    const Eigen::Vector3f& d) const;
  // Weight of the better camera (0..256) from the difference of two incidence angles in
  // ViewCache units: seed 000 Eq. 6 tabulated once per rig.
  int BlendWeight(int incidence_diff) const {
    const size_t i = static_cast<size_t>(incidence_diff) >> kBlendShift;
    return i < blend_lut_.size() ? blend_lut_[i] : 256;
  }
  static constexpr int kBlendShift = 3;

  Rig rig_;
  std::shared_ptr<EmbreeDevice> device_;
  std::unique_ptr<MachineModel> machine_;
  std::unique_ptr<MachineScenes> machine_scenes_;
  DomeMesh dome_;
  ScenePtr dome_scene_;
  DomeCameraMap map_;
  std::vector<CameraMask> fov_triangle_mask_;               // conventional mode, per triangle
  ScenePtr body_scene_;                                     // visual meshes fixed in the upper frame
  std::vector<int> body_instance_link_;
  std::vector<BoundingSphere> body_spheres_;                // bound the fixed links, upper frame
  std::vector<Eigen::Isometry3d> neutral_upper_from_links_;  // exact for the fixed links
  std::vector<Eigen::AlignedBox3f> link_bounds_;            // visual mesh bounds, link frame
  // Each link's visual surface as the shading samples it: its texture's mip levels (0xAABBGGRR
  // texels; level 0 is the texture, each next one half as wide; null: untextured) and, per
  // triangle, how many level-0 texels span a metre of it. A view far from the machine then
  // reads a few coarse texels instead of scattered ones across the full-size texture.
  struct MachineSurface {
    std::shared_ptr<const std::vector<cv::Mat>> levels;
    std::vector<float> texels_per_metre;
  };
  std::vector<MachineSurface> machine_surfaces_;
  std::vector<std::uint16_t> blend_lut_;
  std::unique_ptr<DomeTextureLayout> texture_;
  // Texel storage of finished frames for the next ones: a frame has a texture per mode, and
  // the pipeline, the viewers and the frame being prepared hold a few frames at once.
  std::shared_ptr<DomeTexelPool> texel_pool_;
  static constexpr int kSpareTextureFrames = 4;
  // All visual meshes as one: indices into FrameState::machine_positions, and per link the
  // first of its vertices and of its triangles (one more entry at the end: the totals).
  std::vector<std::uint32_t> machine_indices_;
  std::vector<std::uint32_t> machine_first_vertex_, machine_first_triangle_;
  bool smooth_texture_blocks_ = true;
  bool machine_front_faces_only_ = true;
  bool machine_tiles_skip_dome_ = true;
};

// Seed 000 Eq. 6: weight of the camera with the smaller incidence angle, given the difference
// of the two smallest incidence angles.
inline float BlendAlpha(float theta_diff, float theta_th) {
  if (theta_diff >= theta_th) return 1.0f;
  return 0.5f * (1.0f + std::sin(theta_diff / (2.0f * theta_th) * static_cast<float>(M_PI)));
}

}  // namespace excaview::scene
