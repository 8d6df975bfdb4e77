#include "scene/renderer.h"

#include <algorithm>
#include <cstring>
#include <tuple>

#if defined(__SSSE3__) && defined(__SSE4_1__)
#include <immintrin.h>
#endif
#include <cmath>
#include <limits>

#include <opencv2/imgproc.hpp>
#include <tbb/parallel_for.h>

#include "absl/strings/str_cat.h"

namespace excaview::scene {
namespace {

constexpr int kTile = 4;  // 4 x 4 pixel tiles: one packet of 16 coherent rays

// Bilinear weights of an RGB8 image at (U, V) in 1/16 px (pixel centres at +8), clamped at
// the border: the top-left texel and the four weights, products of 4-bit fractions (sum 256),
// which keeps the whole blend in integers. At the last row or column the pair steps back one
// texel with the full weight on the far one, so a pair of texels always exists.
struct Taps {
  const std::uint8_t* p;
  size_t step;
  int w00, w10, w01, w11;
};
inline Taps BilinearTaps(const cv::Mat& img, int U, int V) {
  const int x = std::max(U - 8, 0), y = std::max(V - 8, 0);
  int x0 = x >> 4, y0 = y >> 4, fx = x & 15, fy = y & 15;
  if (x0 >= img.cols - 1) { x0 = img.cols - 2; fx = 16; }
  if (y0 >= img.rows - 1) { y0 = img.rows - 2; fy = 16; }
  return {img.data + static_cast<size_t>(y0) * img.step + 3 * static_cast<size_t>(x0), img.step,
          (16 - fx) * (16 - fy), fx * (16 - fy), (16 - fx) * fy, fx * fy};
}

#if defined(__SSSE3__) && defined(__SSE4_1__)
// Two horizontally adjacent texels as 16-bit lanes r0 r1 g0 g1 b0 b1 0 0, for pmaddwd. Loaded
// as 4 + 2 bytes straight into the register: a wider load could pass the image's end, and
// assembling the bytes on the stack stalls store forwarding.
inline __m128i TexelPair(const std::uint8_t* p) {
  std::uint32_t lo;
  std::uint16_t hi;
  std::memcpy(&lo, p, 4);
  std::memcpy(&hi, p + 4, 2);
  const __m128i v = _mm_insert_epi16(_mm_cvtsi32_si128(static_cast<int>(lo)), hi, 2);
  return _mm_shuffle_epi8(v, _mm_setr_epi8(0, -1, 3, -1, 1, -1, 4, -1, 2, -1, 5, -1, -1, -1, -1, -1));
}
// Sum of the four taps times their weights scaled by `scale` / 256: int32 lanes R G B 0.
inline __m128i WeightedSample(const Taps& t, int scale) {
  auto pair = [scale](int left, int right) {
    return _mm_set1_epi32(((left * scale + 128) >> 8) | (((right * scale + 128) >> 8) << 16));
  };
  return _mm_add_epi32(_mm_madd_epi16(TexelPair(t.p), pair(t.w00, t.w10)),
                       _mm_madd_epi16(TexelPair(t.p + t.step), pair(t.w01, t.w11)));
}
inline void StoreSum(__m128i sum, std::uint8_t* out) {
  const __m128i v = _mm_srli_epi32(_mm_add_epi32(sum, _mm_set1_epi32(128)), 8);
  const std::uint32_t packed = static_cast<std::uint32_t>(_mm_cvtsi128_si32(_mm_packus_epi16(_mm_packs_epi32(v, v), v)));
  out[0] = packed & 0xFF; out[1] = (packed >> 8) & 0xFF; out[2] = (packed >> 16) & 0xFF;
}
#endif

// A camera chosen for a dome point: its pixel in 1/16 px and its incidence in ViewCache units.
struct Pick {
  int camera = -1;
  int u = 0, v = 0;  // at level 0
  int incidence = 0;
  int level = 0;
};

using Mips = std::vector<std::array<cv::Mat, FrameState::kMipLevels>>;

// Mip level for a footprint of `f` level-0 pixels per output pixel: the coarsest whose
// pixels are not larger than the footprint, so nothing gets blurrier than the view itself.
// From the squared footprint (camera pixels per view pixel, squared): level 0 below 2 px,
// level 1 below 4 px, else level 2.
inline int MipLevel(float f2) { return f2 < 4.0f ? 0 : (f2 < 16.0f || FrameState::kMipLevels < 3) ? 1 : 2; }
// Rounds a non-negative value to the nearest integer (ties up), without lround's call.
inline int RoundNonNegative(float x) { return static_cast<int>(x + 0.5f); }

// Seed 000 Eq. 5: `weight_a` (0..256) of the better camera `a`; black when no camera is left.
// A camera given at reduced size has no finer levels: its picks sample its first level.
inline void BlendPicks(const Mips& mips, const std::vector<int>& base_level, Pick a, Pick b, int weight_a,
                       std::uint8_t* out) {
  if (a.camera < 0) {
    out[0] = out[1] = out[2] = 0;
    return;
  }
  const bool both = b.camera >= 0 && weight_a < 256;
  a.level = std::max(a.level, base_level[a.camera]);
  if (both) b.level = std::max(b.level, base_level[b.camera]);
  const Taps ta = BilinearTaps(mips[a.camera][a.level], a.u >> a.level, a.v >> a.level);
#if defined(__SSSE3__) && defined(__SSE4_1__)
  __m128i sum = WeightedSample(ta, both ? weight_a : 256);
  if (both) {
    sum = _mm_add_epi32(sum, WeightedSample(BilinearTaps(mips[b.camera][b.level], b.u >> b.level, b.v >> b.level),
                                            256 - weight_a));
  }
  StoreSum(sum, out);
#else
  auto sample = [](const Taps& t, int ch) {
    return t.w00 * t.p[ch] + t.w10 * t.p[3 + ch] + t.w01 * t.p[t.step + ch] + t.w11 * t.p[t.step + 3 + ch];
  };
  if (!both) {
    for (int ch = 0; ch < 3; ++ch) out[ch] = static_cast<std::uint8_t>((sample(ta, ch) + 128) >> 8);
    return;
  }
  const Taps tb = BilinearTaps(mips[b.camera][b.level], b.u >> b.level, b.v >> b.level);
  for (int ch = 0; ch < 3; ++ch) {
    out[ch] = static_cast<std::uint8_t>((sample(ta, ch) * weight_a + sample(tb, ch) * (256 - weight_a) + 32768) >> 16);
  }
#endif
}

inline std::uint8_t Mix8(int a, int b, int weight_a) {
  return static_cast<std::uint8_t>((a * weight_a + b * (256 - weight_a) + 128) >> 8);
}

std::vector<CameraMask> TriangleMasks(const std::vector<std::uint32_t>& indices, const std::vector<CameraMask>& vertex) {
  std::vector<CameraMask> out(indices.size() / 3);
  for (size_t t = 0; t < out.size(); ++t) {
    out[t] = vertex[indices[3 * t]] & vertex[indices[3 * t + 1]] & vertex[indices[3 * t + 2]];
  }
  return out;
}

// Marks the tiles that the spheres' projections can touch. Each sphere's bounding box is
// projected (conservative for a pinhole as long as the box is in front of the eye).
void MarkSphereTiles(const std::vector<BoundingSphere>& spheres, const VirtualCamera& view,
                     const Eigen::Isometry3f& view_from_upper, int tiles_x, int tiles_y, std::vector<std::uint8_t>* tiles) {
  const float focal = static_cast<float>(view.FocalPx());
  const float mpp = static_cast<float>(view.metres_per_pixel);
  const float cx = 0.5f * view.width, cy = 0.5f * view.height;
  for (const BoundingSphere& s : spheres) {
    const Eigen::Vector3f c = view_from_upper * s.center;
    float u0, v0, u1, v1;
    if (view.projection == Projection::kPinhole) {
      if (c.z() - s.radius < 1e-3f) {  // reaches behind the eye: anywhere
        std::fill(tiles->begin(), tiles->end(), 1);
        return;
      }
      u0 = v0 = std::numeric_limits<float>::infinity();
      u1 = v1 = -u0;
      for (float dz : {-s.radius, s.radius}) {
        const float z = c.z() + dz;
        for (float dx : {-s.radius, s.radius}) {
          const float u = focal * (c.x() + dx) / z + cx;
          u0 = std::min(u0, u); u1 = std::max(u1, u);
        }
        for (float dy : {-s.radius, s.radius}) {
          const float v = focal * (c.y() + dy) / z + cy;
          v0 = std::min(v0, v); v1 = std::max(v1, v);
        }
      }
    } else {
      u0 = (c.x() - s.radius) / mpp + cx; u1 = (c.x() + s.radius) / mpp + cx;
      v0 = (c.y() - s.radius) / mpp + cy; v1 = (c.y() + s.radius) / mpp + cy;
    }
    const int tx0 = std::max(0, static_cast<int>(std::floor(u0)) / kTile - 1);
    const int ty0 = std::max(0, static_cast<int>(std::floor(v0)) / kTile - 1);
    const int tx1 = std::min(tiles_x - 1, static_cast<int>(std::min(u1, 1e6f)) / kTile + 1);
    const int ty1 = std::min(tiles_y - 1, static_cast<int>(std::min(v1, 1e6f)) / kTile + 1);
    for (int ty = ty0; ty <= ty1; ++ty) {
      std::fill(tiles->begin() + static_cast<size_t>(ty) * tiles_x + tx0,
                tiles->begin() + static_cast<size_t>(ty) * tiles_x + std::max(tx0, tx1 + 1), 1);
    }
  }
}

// The ray (origin `o`, unit direction `d`) against dome triangle `tri`'s plane: distance and
// Embree's barycentric coordinates (hit = (1 - u - v) p0 + u p1 + v p2), clamped into the
// triangle for rays that graze its edge. False for a ray parallel to it.
bool HitTriangle(const DomeMesh& dome, std::uint32_t tri, const Eigen::Vector3f& o, const Eigen::Vector3f& d, float* t,
                 float* u, float* v) {
  const std::uint32_t* corner = &dome.indices[3 * static_cast<size_t>(tri)];
  const Eigen::Vector3f& p0 = dome.positions[corner[0]];
  const Eigen::Vector3f e1 = dome.positions[corner[1]] - p0, e2 = dome.positions[corner[2]] - p0;
  const Eigen::Vector3f pvec = d.cross(e2);
  const float det = e1.dot(pvec);
  if (std::abs(det) < 1e-12f) return false;
  const float inv = 1.0f / det;
  const Eigen::Vector3f tvec = o - p0;
  const Eigen::Vector3f qvec = tvec.cross(e1);
  float bu = tvec.dot(pvec) * inv, bv = d.dot(qvec) * inv;
  *t = std::max(0.0f, e2.dot(qvec) * inv);
  bu = std::clamp(bu, 0.0f, 1.0f);
  bv = std::clamp(bv, 0.0f, 1.0f - bu);
  *u = bu;
  *v = bv;
  return true;
}

}  // namespace

// A packet of the 16 rays of one tile, in the upper frame; rays outside the view are invalid.
struct Renderer::TilePacket {
  RTCRayHit16 rh;
  alignas(64) int valid[16];  // Embree requires the valid mask aligned like the packet
  Eigen::Vector3f origins[16], dirs[16];

  void Fill(const PixelRays& rays, int x0, int y0, const float* tfar = nullptr) {  // per tile pixel, or infinity
    for (int i = 0; i < 16; ++i) {
      const int x = x0 + i % kTile, y = y0 + i / kTile;
      valid[i] = (x < rays.width && y < rays.height) ? -1 : 0;
      rays.Ray(std::min(x, rays.width - 1), std::min(y, rays.height - 1), &origins[i], &dirs[i]);
      rh.ray.org_x[i] = origins[i].x(); rh.ray.org_y[i] = origins[i].y(); rh.ray.org_z[i] = origins[i].z();
      rh.ray.dir_x[i] = dirs[i].x(); rh.ray.dir_y[i] = dirs[i].y(); rh.ray.dir_z[i] = dirs[i].z();
      rh.ray.tnear[i] = 0.0f;
      rh.ray.tfar[i] = tfar ? tfar[i] : std::numeric_limits<float>::infinity();
      rh.ray.time[i] = 0.0f;
      rh.ray.mask[i] = 0xFFFFFFFF;
      rh.ray.id[i] = 0;
      rh.ray.flags[i] = 0;
      rh.hit.geomID[i] = RTC_INVALID_GEOMETRY_ID;
      rh.hit.instID[0][i] = RTC_INVALID_GEOMETRY_ID;
    }
  }
};

absl::StatusOr<std::unique_ptr<Renderer>> Renderer::Create(const Rig& rig, std::shared_ptr<EmbreeDevice> device) {
  std::unique_ptr<Renderer> r(new Renderer());
  r->rig_ = rig;
  r->device_ = std::move(device);
  auto machine = rig.has_machine() ? MachineModel::Load(rig.machine) : MachineModel::None();
  if (!machine.ok()) return machine.status();
  r->machine_ = std::make_unique<MachineModel>(std::move(*machine));
  r->machine_scenes_ = std::make_unique<MachineScenes>(r->device_, *r->machine_);
  auto dome = DomeMesh::Build(rig.dome);
  if (!dome.ok()) return dome.status();
  r->dome_ = std::move(*dome);
  r->dome_scene_ = r->device_->MakeTriangleScene(r->dome_.positions, r->dome_.indices);

  // The links fixed in the upper frame hide the same dome points in every frame: bake them into
  // the map once, with their visual meshes (no margin: their pose relative to the cameras is
  // exact, and an inflated body would swallow cameras mounted on it).
  const std::vector<Eigen::Isometry3d> upper_from_links = r->machine_->UpperFromLinks(r->machine_->NeutralPose());
  std::vector<EmbreeDevice::Instance> fixed;
  for (const LinkScenes& l : r->machine_scenes_->links()) {
    if (l.visual && r->machine_->links()[l.link_index].fixed_in_upper)
      fixed.push_back({l.visual.get(), upper_from_links[l.link_index]});
  }
  ScenePtr fixed_scene = r->device_->MakeInstanceScene(fixed);
  r->map_ = DomeCameraMap::Build(r->dome_, rig.cameras, fixed.empty() ? nullptr : fixed_scene.get());
  for (const MachineLink& link : r->machine_->links()) r->link_bounds_.push_back(link.visual.Bounds());
  r->fov_triangle_mask_ = TriangleMasks(r->dome_.indices, r->map_.fov_mask);
  r->neutral_upper_from_links_ = upper_from_links;
  r->body_scene_ = std::move(fixed_scene);
  for (const LinkScenes& l : r->machine_scenes_->links()) {
    if (!l.visual || !r->machine_->links()[l.link_index].fixed_in_upper) continue;
    r->body_instance_link_.push_back(l.link_index);
    const Eigen::Isometry3f upper_from_link = upper_from_links[l.link_index].cast<float>();
    for (const BoundingSphere& b : l.visual_spheres) r->body_spheres_.push_back({upper_from_link * b.center, b.radius});
  }
  // Eq. 6 in steps of 2^kBlendShift incidence units (0.4 mrad), up to where it reaches 1.
  const double th_units = rig.blend.theta_th_rad * ViewCache::kIncidenceScale;
  for (int i = 0;; ++i) {
    const double diff = (static_cast<double>(i) + 0.5) * (1 << kBlendShift);
    if (diff >= th_units) break;
    const float alpha = BlendAlpha(static_cast<float>(diff / ViewCache::kIncidenceScale), static_cast<float>(rig.blend.theta_th_rad));
    r->blend_lut_.push_back(static_cast<std::uint16_t>(std::lround(alpha * 256.0f)));
  }
  if (auto s = r->device_->TakeError(); !s.ok()) return s;
  return r;
}

absl::StatusOr<std::shared_ptr<const FrameState>> Renderer::PrepareFrame(const JointAngles& angles,
                                                                         std::vector<cv::Mat> images,
                                                                         CameraMask usable,
                                                                         std::shared_ptr<const DepthMeshFrame> depth) const {
  if (images.size() != rig_.cameras.size()) {
    return absl::InvalidArgumentError(absl::StrCat("expected ", rig_.cameras.size(), " camera images, got ", images.size()));
  }
  // Each image at the calibrated size, or at one of its halvings (a decoder that scales down
  // saves most of its time); the finer levels are then missing.
  std::vector<int> base_level(images.size(), -1);
  for (size_t c = 0; c < images.size(); ++c) {
    const calib::CameraModel& model = rig_.cameras[c].model;
    int w = model.width(), h = model.height();
    for (int l = 0; l < FrameState::kMipLevels && base_level[c] < 0; ++l, w = (w + 1) / 2, h = (h + 1) / 2) {
      if (images[c].cols == w && images[c].rows == h) base_level[c] = l;
    }
    if (images[c].type() != CV_8UC3 || base_level[c] < 0) {
      return absl::InvalidArgumentError(absl::StrCat("camera '", rig_.cameras[c].id, "': image is ", images[c].cols, "x",
                                                     images[c].rows, " RGB8=", images[c].type() == CV_8UC3,
                                                     ", calibration expects ", model.width(), "x", model.height(),
                                                     " (or a halving of it, down to 1/", 1 << (FrameState::kMipLevels - 1),
                                                     ")"));
    }
  }
  auto valid = machine_->Validate(angles);
  if (!valid.ok()) return valid.status();

  auto frame = std::make_shared<FrameState>();
  frame->joint_angles = *valid;
  frame->swing_rad = frame->joint_angles.count(machine_->swing_joint()) ? frame->joint_angles.at(machine_->swing_joint()) : 0.0;
  frame->upper_from_links = machine_->UpperFromLinks(frame->joint_angles);

  const auto visual = MachineScenes::Representation::kVisual;
  frame->machine_scene = device_->MakeInstanceScene(machine_scenes_->Instances(frame->upper_from_links, visual, false));
  frame->machine_instance_link = machine_scenes_->InstanceLinks(visual, false);
  frame->moving_scene = device_->MakeInstanceScene(machine_scenes_->Instances(frame->upper_from_links, visual, true));
  frame->moving_instance_link = machine_scenes_->InstanceLinks(visual, true);
  frame->moving_spheres = machine_scenes_->PosedSpheres(frame->upper_from_links, visual, true);

  const auto occluder = MachineScenes::Representation::kOccluder;
  frame->occluder_scene = device_->MakeInstanceScene(machine_scenes_->Instances(frame->upper_from_links, occluder, true));
  frame->occlusion = RunOcclusionPass(map_, frame->occluder_scene.get(),
                                      PosedOccluderSpheres(*machine_scenes_, frame->upper_from_links), &frame->vertex_mask);
  frame->usable_cameras = usable;
  const CameraMask all = static_cast<CameraMask>((1u << std::min<size_t>(rig_.cameras.size(), kMaxCameras)) - 1);
  if ((usable & all) != all) {
    for (CameraMask& m : frame->vertex_mask) m &= usable;
    frame->conventional_triangle_mask = fov_triangle_mask_;
    for (CameraMask& m : frame->conventional_triangle_mask) m &= usable;
  }
  frame->triangle_mask = TriangleMasks(dome_.indices, frame->vertex_mask);
  frame->images = std::move(images);
  frame->mips.resize(frame->images.size());
  frame->base_level = std::move(base_level);
  tbb::parallel_for(size_t{0}, frame->images.size(), [&](size_t c) {
    const int base = frame->base_level[c];
    frame->mips[c][base] = frame->images[c];
    for (int l = base + 1; l < FrameState::kMipLevels; ++l) {
      const cv::Mat& finer = frame->mips[c][l - 1];
      // A 2 x 2 box: level l pixel (i, j) covers level 0 pixels [i 2^l, (i+1) 2^l) (exactly for
      // even sizes; an odd size stretches the last pixel by at most half a pixel).
      cv::resize(finer, frame->mips[c][l], cv::Size((finer.cols + 1) / 2, (finer.rows + 1) / 2), 0, 0, cv::INTER_AREA);
    }
  });
  if (depth && depth->geometry) {
    frame->upper_from_depth_mesh = depth->mesh.UpperNowFromMesh(frame->swing_rad).cast<float>();
    frame->depth = std::move(depth);
  }
  if (auto s = device_->TakeError(); !s.ok()) return s;
  return std::shared_ptr<const FrameState>(std::move(frame));
}

void Renderer::Render(const FrameState& frame, const VirtualCamera& view, const RenderOptions& options,
                      cv::Mat* rgb, ViewCache* cache) const {
  rgb->create(view.height, view.width, CV_8UC3);
  const Eigen::Isometry3d upper_from_view =
      view.frame == ViewFrame::kUpper ? view.parent_from_view
                                      : MachineModel::BaseFromUpper(frame.swing_rad).inverse() * view.parent_from_view;
  // The depth mesh changes with every RGB-D frame, so it is drawn into every view afresh, before
  // the dome: where it covers a pixel it is that pixel's background.
  const DepthLayerImage* depth = nullptr;
  DepthLayerImage offline_depth;
  if (frame.depth && options.depth.layers != 0) {
    DepthLayerImage* target = cache ? &cache->depth_layer : &offline_depth;
    target->Draw(*frame.depth, frame.upper_from_depth_mesh, view, upper_from_view, options.depth,
                 cache ? DepthLayerImage::Method::kRaster : DepthLayerImage::Method::kTrace);
    if (target->drawn()) depth = target;
  }
  auto finish = [&] {
    if (depth && options.depth_legend && (options.depth.layers & kDepthWireframe)) {
      DrawHeightLegend(options.depth.height_range_m, rgb);
    }
  };
  if (cache == nullptr) {
    RenderDirect(frame, upper_from_view, view, options, depth, rgb);
    finish();
    return;
  }
  if (!cache->Matches(view, upper_from_view)) {
    // A view held for a second frame gets a cache; a moving one is drawn without: building
    // the cache costs more than the frame it would serve.
    const bool held = cache->last_view_size == Eigen::Vector2i(view.width, view.height) &&
                      cache->last_view.projection == view.projection &&
                      cache->last_view.horizontal_fov_deg == view.horizontal_fov_deg &&
                      cache->last_view.metres_per_pixel == view.metres_per_pixel &&
                      cache->last_upper_from_view == upper_from_view.matrix();
    cache->last_view = view;
    cache->last_view_size = Eigen::Vector2i(view.width, view.height);
    cache->last_upper_from_view = upper_from_view.matrix();
    if (!held) {
      cache->raster.Draw(dome_, view, upper_from_view.inverse().cast<float>());
      RenderDirect(frame, upper_from_view, view, options, depth, rgb, &cache->raster);
      finish();
      return;
    }
    // Held: the previous frame was this view, drawn from the raster, which is still current.
    BuildViewCache(view, upper_from_view, cache);
  }
  RenderCached(frame, options, depth, cache, rgb);
  finish();
}

Eigen::Vector3f Renderer::ShadeMachine(int link, const Eigen::Isometry3d& upper_from_link, unsigned prim, float u,
                                       float v, const Eigen::Vector3f& ng_link, const Eigen::Vector3f& d) const {
  const Eigen::Vector3f albedo = machine_->links()[link].visual.AlbedoAt(prim, u, v);
  const Eigen::Vector3f n = (upper_from_link.linear().cast<float>() * ng_link).normalized();
  // Headlight plus a fixed sun: enough shape cues without pretending to be a lighting model.
  const Eigen::Vector3f sun = Eigen::Vector3f(0.3f, 0.2f, 0.93f).normalized();
  const float shade = 0.35f + 0.4f * std::abs(n.dot(d)) + 0.25f * std::abs(n.dot(sun));
  return albedo * std::min(shade, 1.0f);
}

struct Renderer::TileProjections {
  struct Projection {
    int camera;
    float u, v;     // level 0 pixel
    int incidence;  // ViewCache units
    int level;
  };
  int count[16];
  Projection p[16][kMaxCameras];  // sorted by incidence, then camera
};

void Renderer::ProjectTile(const int has_point[16], const unsigned prims[16], const float bary_u[16],
                           const float bary_v[16], TileProjections* out) const {
  const int num_cameras = std::min(static_cast<int>(rig_.cameras.size()), kMaxCameras);
  // Where each pixel lands in each camera (NaN: nowhere), for the footprints below.
  float u[16][kMaxCameras], v[16][kMaxCameras];
  for (int i = 0; i < 16; ++i) {
    out->count[i] = 0;
    for (int c = 0; c < num_cameras; ++c) u[i][c] = std::numeric_limits<float>::quiet_NaN();
    if (!has_point[i]) continue;
    // A camera images the hit when it images all three corners; the hit's pixel and incidence
    // interpolate theirs with the hit's barycentric coordinates. Triangles are small enough
    // (a few camera pixels) for the lens's curvature across one not to show.
    const CameraMask in_view = fov_triangle_mask_[prims[i]];
    const std::uint32_t* corner = &dome_.indices[3 * static_cast<size_t>(prims[i])];
    const float w1 = bary_u[i], w2 = bary_v[i], w0 = 1.0f - w1 - w2;
    for (int c = 0; c < num_cameras; ++c) {
      if (!(in_view & (1u << c))) continue;
      const DomeCameraMap::VertexPixel& a = map_.Pixel(corner[0], c);
      const DomeCameraMap::VertexPixel& b = map_.Pixel(corner[1], c);
      const DomeCameraMap::VertexPixel& d = map_.Pixel(corner[2], c);
      u[i][c] = w0 * a.u + w1 * b.u + w2 * d.u;
      v[i][c] = w0 * a.v + w1 * b.v + w2 * d.v;
      const float theta = w0 * a.incidence + w1 * b.incidence + w2 * d.incidence;
      TileProjections::Projection& p = out->p[i][out->count[i]++];
      p = {c, u[i][c], v[i][c], static_cast<int>(std::clamp(theta, 0.0f, 3.2f) * ViewCache::kIncidenceScale + 0.5f), 0};
      // Insertion sort: at most kMaxCameras entries.
      for (int j = out->count[i] - 1; j > 0; --j) {
        auto& x = out->p[i][j - 1];
        auto& y = out->p[i][j];
        if (std::tie(y.incidence, y.camera) >= std::tie(x.incidence, x.camera)) break;
        std::swap(x, y);
      }
    }
  }
  // Footprint: the step to the neighbour in x and in y inside the tile (the other side at the
  // tile's edge), so the same pixel gets the same level on every path.
  for (int i = 0; i < 16; ++i) {
    const int ix = i % kTile, iy = i / kTile;
    const int nx = ix + 1 < kTile ? i + 1 : i - 1;
    const int ny = iy + 1 < kTile ? i + kTile : i - kTile;
    for (int k = 0; k < out->count[i]; ++k) {
      TileProjections::Projection& p = out->p[i][k];
      float f2 = 0.0f;
      for (int n : {nx, ny}) {
        if (std::isnan(u[n][p.camera])) continue;
        const float du = u[n][p.camera] - p.u, dv = v[n][p.camera] - p.v;
        f2 = std::max(f2, du * du + dv * dv);
      }
      p.level = MipLevel(f2);
    }
  }
}

struct Renderer::DomeTile {
  int has_point[16];
  unsigned prims[16];
  float bary_u[16], bary_v[16];  // Embree's: hit = (1 - u - v) p0 + u p1 + v p2
  float t[16];  // ray distance to the dome (infinity: no hit)
  TileProjections proj;
};

void Renderer::TraceDomeTile(const PixelRays& rays, int x0, int y0, RTCIntersectContext* context, TilePacket* packet,
                             DomeTile* out) const {
  packet->Fill(rays, x0, y0);
  rtcInitIntersectContext(context);
  rtcIntersect16(packet->valid, dome_scene_.get(), context, &packet->rh);
  for (int i = 0; i < 16; ++i) {
    out->has_point[i] = packet->rh.hit.geomID[i] != RTC_INVALID_GEOMETRY_ID;
    out->t[i] = packet->rh.ray.tfar[i];
    out->prims[i] = packet->rh.hit.primID[i];
    out->bary_u[i] = packet->rh.hit.u[i];
    out->bary_v[i] = packet->rh.hit.v[i];
  }
  ProjectTile(out->has_point, out->prims, out->bary_u, out->bary_v, &out->proj);
}

const CameraMask* Renderer::AllowedCameras(const FrameState& frame, RenderMode mode) const {
  if (mode == RenderMode::kProposed) return frame.triangle_mask.data();
  return (frame.conventional_triangle_mask.empty() ? fov_triangle_mask_ : frame.conventional_triangle_mask).data();
}

void Renderer::RasterDomeTile(const DomeRaster& raster, const PixelRays& rays, int x0, int y0, DomeTile* out) const {
  for (int i = 0; i < 16; ++i) {
    const int x = x0 + i % kTile, y = y0 + i / kTile;
    out->has_point[i] = 0;
    out->t[i] = std::numeric_limits<float>::infinity();
    if (x >= rays.width || y >= rays.height) continue;
    const std::uint32_t tri = raster.TriangleAt(x, y);
    if (tri == DomeRaster::kNoTriangle) continue;
    Eigen::Vector3f o, d;
    rays.Ray(x, y, &o, &d);
    out->has_point[i] = HitTriangle(dome_, tri, o, d, &out->t[i], &out->bary_u[i], &out->bary_v[i]);
    out->prims[i] = tri;
  }
  ProjectTile(out->has_point, out->prims, out->bary_u, out->bary_v, &out->proj);
}

void Renderer::RenderDirect(const FrameState& frame, const Eigen::Isometry3d& upper_from_view,
                            const VirtualCamera& view, const RenderOptions& options, const DepthLayerImage* depth,
                            cv::Mat* rgb, const DomeRaster* raster) const {
  const PixelRays rays(view, upper_from_view);
  const CameraMask* tri_mask = AllowedCameras(frame, options.mode);
  const bool draw_machine = options.arm != ArmStyle::kHidden;
  const int ghost = static_cast<int>(std::lround(options.ghost_opacity * 256.0f));

  // Pixels the machine can cover: each link's box projected into the view. Elsewhere only
  // the dome is traced.
  struct Rect { int x0, y0, x1, y1; };
  std::vector<Rect> machine_rects;
  if (draw_machine) {
    const Eigen::Isometry3d view_from_upper = upper_from_view.inverse();
    for (size_t l = 0; l < machine_->links().size(); ++l) {
      if (machine_->links()[l].visual.num_triangles() == 0) continue;
      const Eigen::AlignedBox3f& box = link_bounds_[l];
      double u0 = 1e30, v0 = 1e30, u1 = -1e30, v1 = -1e30;
      bool everywhere = false;
      for (int corner = 0; corner < 8 && !everywhere; ++corner) {
        const Eigen::Vector3d p = view_from_upper * (frame.upper_from_links[l] * box.corner(static_cast<Eigen::AlignedBox3f::CornerType>(corner)).cast<double>());
        double u, v;
        if (view.projection == Projection::kPinhole) {
          if (p.z() < 1e-3) { everywhere = true; break; }  // the box reaches behind the eye
          u = view.FocalPx() * p.x() / p.z() + 0.5 * view.width;
          v = view.FocalPx() * p.y() / p.z() + 0.5 * view.height;
        } else {
          u = p.x() / view.metres_per_pixel + 0.5 * view.width;
          v = p.y() / view.metres_per_pixel + 0.5 * view.height;
        }
        u0 = std::min(u0, u); v0 = std::min(v0, v); u1 = std::max(u1, u); v1 = std::max(v1, v);
      }
      if (everywhere) {
        machine_rects.push_back({0, 0, view.width - 1, view.height - 1});
      } else {
        machine_rects.push_back({static_cast<int>(std::max(-1.0, std::floor(u0) - 1)), static_cast<int>(std::max(-1.0, std::floor(v0) - 1)),
                                 static_cast<int>(std::min<double>(view.width, std::ceil(u1) + 1)),
                                 static_cast<int>(std::min<double>(view.height, std::ceil(v1) + 1))});
      }
    }
  }
  auto machine_can_cover = [&](int x0, int y0, int x1, int y1) {
    for (const Rect& r : machine_rects)
      if (x1 >= r.x0 && x0 <= r.x1 && y1 >= r.y0 && y0 <= r.y1) return true;
    return false;
  };

  const int tiles_x = (view.width + kTile - 1) / kTile;
  const int tiles_y = (view.height + kTile - 1) / kTile;
  tbb::parallel_for(tbb::blocked_range<int>(0, tiles_y, 2), [&](const tbb::blocked_range<int>& tile_rows) {
    RTCIntersectContext context;
    TilePacket packet;
    DomeTile dome;
    for (int ty = tile_rows.begin(); ty != tile_rows.end(); ++ty) {
      for (int tx = 0; tx < tiles_x; ++tx) {
        const int x0 = tx * kTile, y0 = ty * kTile;
        if (raster != nullptr) {
          RasterDomeTile(*raster, rays, x0, y0, &dome);
        } else {
          TraceDomeTile(rays, x0, y0, &context, &packet, &dome);
        }

        // The two allowed cameras with the smallest incidence angles (Eq. 4-6).
        auto shade_dome = [&](int i, std::uint8_t* out) {
          Pick picks[2];
          int n = 0;
          if (dome.has_point[i]) {
            const CameraMask allowed = tri_mask[dome.prims[i]];
            for (int k = 0; k < dome.proj.count[i] && n < 2; ++k) {
              const TileProjections::Projection& p = dome.proj.p[i][k];
              if (!(allowed & (1u << p.camera))) continue;
              picks[n++] = {p.camera, RoundNonNegative(p.u * 16.0f), RoundNonNegative(p.v * 16.0f),
                            p.incidence, p.level};
            }
          }
          BlendPicks(frame.mips, frame.base_level, picks[0], picks[1], n == 2 ? BlendWeight(picks[1].incidence - picks[0].incidence) : 256, out);
        };
        // The depth mesh where it is drawn, over the dome where it does not cover the pixel.
        auto shade_background = [&](int i, std::uint8_t* out) {
          if (depth == nullptr) {
            shade_dome(i, out);
            return;
          }
          const std::uint32_t over = depth->rgba(static_cast<size_t>(y0 + i / kTile) * view.width + x0 + i % kTile);
          if ((over >> 24) == 0xFF) {
            out[0] = over & 0xFF; out[1] = (over >> 8) & 0xFF; out[2] = (over >> 16) & 0xFF;
            return;
          }
          shade_dome(i, out);
          CompositeDepthLayer(over, out);
        };

        const bool machine_tile = draw_machine && machine_can_cover(x0, y0, x0 + kTile - 1, y0 + kTile - 1);
        if (machine_tile) {
          // Only machine hits in front of the dome and the depth mesh count.
          float tfar[16];
          for (int i = 0; i < 16; ++i) {
            tfar[i] = dome.t[i];
            const int x = x0 + i % kTile, y = y0 + i / kTile;
            if (depth && x < view.width && y < view.height) {
              tfar[i] = std::min(tfar[i], depth->distance(static_cast<size_t>(y) * view.width + x));
            }
          }
          packet.Fill(rays, x0, y0, tfar);
          rtcInitIntersectContext(&context);
          rtcIntersect16(packet.valid, frame.machine_scene.get(), &context, &packet.rh);
        }
        const RTCHit16& hit = packet.rh.hit;
        for (int i = 0; i < 16; ++i) {
          // The view's edge, not packet.valid: a rasterised tile without the machine fills no
          // packet.
          if (x0 + i % kTile >= view.width || y0 + i / kTile >= view.height) continue;
          std::uint8_t* out = rgb->ptr<std::uint8_t>(y0 + i / kTile) + 3 * (x0 + i % kTile);
          if (!machine_tile || hit.geomID[i] == RTC_INVALID_GEOMETRY_ID) {
            shade_background(i, out);
            continue;
          }
          const int link = frame.machine_instance_link[hit.instID[0][i]];
          const Eigen::Vector3f machine = ShadeMachine(link, frame.upper_from_links[link], hit.primID[i], hit.u[i], hit.v[i],
                                                       {hit.Ng_x[i], hit.Ng_y[i], hit.Ng_z[i]}, packet.dirs[i]);
          StoreRgb(machine, out);
          if (options.arm == ArmStyle::kGhost) {
            std::uint8_t behind[3];
            shade_background(i, behind);
            for (int ch = 0; ch < 3; ++ch) out[ch] = Mix8(out[ch], behind[ch], ghost);
          }
        }
      }
    }
  });
}

void Renderer::RenderCached(const FrameState& frame, const RenderOptions& options, const DepthLayerImage* depth,
                            ViewCache* cache, cv::Mat* rgb) const {
  const VirtualCamera& view = cache->view;
  const Eigen::Isometry3d upper_from_view(cache->upper_from_view);
  const PixelRays rays(view, upper_from_view);
  const CameraMask* tri_mask = AllowedCameras(frame, options.mode);
  const bool draw_machine = options.arm != ArmStyle::kHidden;
  const int ghost = static_cast<int>(std::lround(options.ghost_opacity * 256.0f));
  const int to16 = 4 - cache->uv_shift;
  const int tiles_x = (view.width + kTile - 1) / kTile;
  const int tiles_y = (view.height + kTile - 1) / kTile;
  cache->tile_moving.assign(static_cast<size_t>(tiles_x) * tiles_y, 0);
  if (draw_machine) {
    MarkSphereTiles(frame.moving_spheres, view, upper_from_view.inverse().cast<float>(), tiles_x, tiles_y,
                    &cache->tile_moving);
  }

  // The candidates are sorted by incidence, so the first two the mask allows are the two with
  // the smallest angles.
  auto shade_dome = [&](size_t pixel, std::uint8_t* out) {
    const ViewCache::DomePixel& px = cache->dome[pixel];
    if (px.triangle == ViewCache::kNoHit) {
      out[0] = out[1] = out[2] = 0;
      return;
    }
    const CameraMask allowed = tri_mask[px.triangle];
    Pick picks[2];
    int n = 0;
    for (int k = 0; k < ViewCache::kMaxCandidates; ++k) {
      const int cam = (px.cameras >> (4 * k)) & 0xF;
      if (cam == ViewCache::kNoCamera) break;
      if (!(allowed & (1u << cam))) continue;
      picks[n] = {cam, px.uv[2 * k] << to16, px.uv[2 * k + 1] << to16, px.incidence[k], (px.levels >> (2 * k)) & 3};
      if (++n == 2) break;
    }
    BlendPicks(frame.mips, frame.base_level, picks[0], picks[1], n == 2 ? BlendWeight(picks[1].incidence - picks[0].incidence) : 256, out);
  };
  // The depth mesh where it is drawn, over the dome where it does not cover the pixel.
  auto shade_background = [&](size_t pixel, std::uint8_t* out) {
    if (depth == nullptr) {
      shade_dome(pixel, out);
      return;
    }
    const std::uint32_t over = depth->rgba(pixel);
    if ((over >> 24) == 0xFF) {
      out[0] = over & 0xFF; out[1] = (over >> 8) & 0xFF; out[2] = (over >> 16) & 0xFF;
      return;
    }
    shade_dome(pixel, out);
    CompositeDepthLayer(over, out);
  };
  // Distance to the nearest of the fixed body, the depth mesh and the dome along the pixel's
  // ray: moving links count only in front of it.
  auto static_depth = [&](size_t pixel) {
    const float body = cache->body_depth[pixel];
    return depth ? std::min(body, depth->distance(pixel)) : body;
  };
  // What is there without the moving links: the fixed body (already shaded), the depth mesh or
  // the dome.
  auto shade_static = [&](size_t pixel, std::uint8_t* out) {
    const std::uint32_t body = cache->body_rgb[pixel];
    if (!draw_machine || (body >> 24) == 0 || (depth && depth->distance(pixel) < cache->body_depth[pixel])) {
      shade_background(pixel, out);
      return;
    }
    if (options.arm == ArmStyle::kSolid) {
      out[0] = body & 0xFF; out[1] = (body >> 8) & 0xFF; out[2] = (body >> 16) & 0xFF;
      return;
    }
    shade_background(pixel, out);
    for (int ch = 0; ch < 3; ++ch) out[ch] = Mix8((body >> (8 * ch)) & 0xFF, out[ch], ghost);
  };

  tbb::parallel_for(tbb::blocked_range<int>(0, tiles_y, 2), [&](const tbb::blocked_range<int>& tile_rows) {
    RTCIntersectContext context;
    TilePacket packet;
    for (int ty = tile_rows.begin(); ty != tile_rows.end(); ++ty) {
      const int y0 = ty * kTile, y_end = std::min(y0 + kTile, view.height);
      for (int tx = 0; tx < tiles_x; ++tx) {
        const int x0 = tx * kTile, x_end = std::min(x0 + kTile, view.width);
        if (!cache->tile_moving[static_cast<size_t>(ty) * tiles_x + tx]) {
          for (int y = y0; y < y_end; ++y) {
            std::uint8_t* row = rgb->ptr<std::uint8_t>(y);
            for (int x = x0; x < x_end; ++x) shade_static(static_cast<size_t>(y) * view.width + x, row + 3 * x);
          }
          continue;
        }
        // Only hits in front of the fixed body or the dome count: tfar is their distance.
        float tfar[16];
        for (int i = 0; i < 16; ++i) {
          const int x = std::min(x0 + i % kTile, view.width - 1), y = std::min(y0 + i / kTile, view.height - 1);
          tfar[i] = static_depth(static_cast<size_t>(y) * view.width + x);
        }
        packet.Fill(rays, x0, y0, tfar);
        rtcInitIntersectContext(&context);
        rtcIntersect16(packet.valid, frame.moving_scene.get(), &context, &packet.rh);
        const RTCHit16& hit = packet.rh.hit;
        for (int i = 0; i < 16; ++i) {
          if (!packet.valid[i]) continue;
          const int x = x0 + i % kTile, y = y0 + i / kTile;
          const size_t pixel = static_cast<size_t>(y) * view.width + x;
          std::uint8_t* out = rgb->ptr<std::uint8_t>(y) + 3 * x;
          if (hit.geomID[i] == RTC_INVALID_GEOMETRY_ID) {
            shade_static(pixel, out);
            continue;
          }
          const int link = frame.moving_instance_link[hit.instID[0][i]];
          const Eigen::Vector3f machine = ShadeMachine(link, frame.upper_from_links[link], hit.primID[i], hit.u[i],
                                                       hit.v[i], {hit.Ng_x[i], hit.Ng_y[i], hit.Ng_z[i]}, packet.dirs[i]);
          if (options.arm == ArmStyle::kGhost) {
            // Behind a ghosted arm is the dome, never the body: the arm hides the body only
            // where it is in front of it, and ghosting shows the restored background there.
            std::uint8_t behind[3], arm[3];
            shade_background(pixel, behind);
            StoreRgb(machine, arm);
            for (int ch = 0; ch < 3; ++ch) out[ch] = Mix8(arm[ch], behind[ch], ghost);
          } else {
            StoreRgb(machine, out);
          }
        }
      }
    }
  });
}

bool ViewCache::Matches(const VirtualCamera& v, const Eigen::Isometry3d& upper_from_v) const {
  return v.width == view.width && v.height == view.height && v.projection == view.projection &&
         v.horizontal_fov_deg == view.horizontal_fov_deg && v.metres_per_pixel == view.metres_per_pixel &&
         upper_from_v.matrix() == upper_from_view && static_cast<size_t>(v.width) * v.height == dome.size();
}

size_t ViewCache::Bytes() const {
  return dome.size() * sizeof(DomePixel) + body_rgb.size() * sizeof(std::uint32_t) +
         body_depth.size() * sizeof(float) + tile_moving.size() + raster.Bytes() + depth_layer.Bytes();
}

void Renderer::BuildViewCache(const VirtualCamera& view, const Eigen::Isometry3d& upper_from_view, ViewCache* cache) const {
  const size_t n = static_cast<size_t>(view.width) * view.height;
  cache->view = view;
  cache->upper_from_view = upper_from_view.matrix();
  int widest = 1;
  for (const RigCamera& cam : rig_.cameras) widest = std::max({widest, cam.model.width(), cam.model.height()});
  cache->uv_shift = 4;
  while (cache->uv_shift > 0 && (widest << cache->uv_shift) > 0xFFFF) --cache->uv_shift;
  const float uv_scale = static_cast<float>(1 << cache->uv_shift);
  cache->dome.assign(n, ViewCache::DomePixel{});
  cache->body_rgb.assign(n, 0);
  cache->body_depth.assign(n, std::numeric_limits<float>::infinity());
  const PixelRays rays(view, upper_from_view);
  const Eigen::Isometry3f view_from_upper = upper_from_view.inverse().cast<float>();
  // Which triangle each pixel sees comes from the raster the view's first frame drew; the ray
  // through the pixel's centre then gives the hit on that triangle as a traced ray would.
  const int tiles_x = (view.width + kTile - 1) / kTile;
  const int tiles_y = (view.height + kTile - 1) / kTile;
  // The fixed body is traced only where its bounding spheres can be.
  cache->tile_moving.assign(static_cast<size_t>(tiles_x) * tiles_y, 0);
  MarkSphereTiles(body_spheres_, view, view_from_upper, tiles_x, tiles_y, &cache->tile_moving);
  tbb::parallel_for(tbb::blocked_range<int>(0, tiles_y, 1), [&](const tbb::blocked_range<int>& tile_rows) {
    RTCIntersectContext context;
    TilePacket packet;
    DomeTile dome;
    for (int ty = tile_rows.begin(); ty != tile_rows.end(); ++ty) {
      for (int tx = 0; tx < tiles_x; ++tx) {
        const int x0 = tx * kTile, y0 = ty * kTile;
        RasterDomeTile(cache->raster, rays, x0, y0, &dome);
        for (int i = 0; i < 16; ++i) {
          if (!dome.has_point[i]) continue;
          const size_t pixel = static_cast<size_t>(y0 + i / kTile) * view.width + x0 + i % kTile;
          ViewCache::DomePixel& out = cache->dome[pixel];
          out.triangle = dome.prims[i];
          cache->body_depth[pixel] = dome.t[i];
          for (int k = 0; k < std::min(dome.proj.count[i], ViewCache::kMaxCandidates); ++k) {
            const TileProjections::Projection& p = dome.proj.p[i][k];
            out.cameras = static_cast<std::uint16_t>((out.cameras & ~(0xF << (4 * k))) | (p.camera << (4 * k)));
            out.levels = static_cast<std::uint8_t>(out.levels | (p.level << (2 * k)));
            out.incidence[k] = static_cast<std::uint16_t>(p.incidence);
            out.uv[2 * k] = static_cast<std::uint16_t>(RoundNonNegative(p.u * uv_scale));
            out.uv[2 * k + 1] = static_cast<std::uint16_t>(RoundNonNegative(p.v * uv_scale));
          }
        }
        if (!cache->tile_moving[static_cast<size_t>(ty) * tiles_x + tx]) continue;
        // The body fixed in the upper frame does not move in this view: shade it once.
        packet.Fill(rays, x0, y0, dome.t);
        rtcInitIntersectContext(&context);
        rtcIntersect16(packet.valid, body_scene_.get(), &context, &packet.rh);
        const RTCHit16& hit = packet.rh.hit;
        for (int i = 0; i < 16; ++i) {
          if (!packet.valid[i] || hit.geomID[i] == RTC_INVALID_GEOMETRY_ID) continue;
          const size_t pixel = static_cast<size_t>(y0 + i / kTile) * view.width + x0 + i % kTile;
          const int link = body_instance_link_[hit.instID[0][i]];
          const Eigen::Vector3f c = ShadeMachine(link, neutral_upper_from_links_[link], hit.primID[i], hit.u[i], hit.v[i],
                                                 {hit.Ng_x[i], hit.Ng_y[i], hit.Ng_z[i]}, packet.dirs[i]);
          std::uint8_t rgb8[3];
          StoreRgb(c, rgb8);
          cache->body_rgb[pixel] = 0xFF000000u | rgb8[0] | (rgb8[1] << 8) | (rgb8[2] << 16);
          cache->body_depth[pixel] = packet.rh.ray.tfar[i];
        }
      }
    }
  });
}

}  // namespace excaview::scene
