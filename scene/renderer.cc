#include "scene/renderer.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <tbb/parallel_for.h>

#include "absl/strings/str_cat.h"

namespace excaview::scene {
namespace {

}  // namespace

absl::StatusOr<std::unique_ptr<Renderer>> Renderer::Create(const Rig& rig, std::shared_ptr<EmbreeDevice> device) {
  std::unique_ptr<Renderer> r(new Renderer());
  r->rig_ = rig;
  r->device_ = std::move(device);
  auto machine = MachineModel::Load(rig.machine);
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
  for (const RigCamera& cam : rig.cameras) {
    r->cam_from_upper_.push_back(cam.cam_from_upper().matrix().topRows<3>().cast<float>());
  }
  if (auto s = r->device_->TakeError(); !s.ok()) return s;
  return r;
}

absl::StatusOr<std::shared_ptr<const FrameState>> Renderer::PrepareFrame(const JointAngles& angles,
                                                                         std::vector<cv::Mat> images) const {
  if (images.size() != rig_.cameras.size()) {
    return absl::InvalidArgumentError(absl::StrCat("expected ", rig_.cameras.size(), " camera images, got ", images.size()));
  }
  for (size_t c = 0; c < images.size(); ++c) {
    const calib::CameraModel& model = rig_.cameras[c].model;
    if (images[c].type() != CV_8UC3 || images[c].cols != model.width() || images[c].rows != model.height()) {
      return absl::InvalidArgumentError(absl::StrCat("camera '", rig_.cameras[c].id, "': image is ", images[c].cols, "x",
                                                     images[c].rows, " RGB8=", images[c].type() == CV_8UC3,
                                                     ", calibration expects ", model.width(), "x", model.height()));
    }
  }
  auto valid = machine_->Validate(angles);
  if (!valid.ok()) return valid.status();

  auto frame = std::make_shared<FrameState>();
  frame->joint_angles = *valid;
  frame->swing_rad = frame->joint_angles.count(machine_->swing_joint()) ? frame->joint_angles.at(machine_->swing_joint()) : 0.0;
  frame->upper_from_links = machine_->UpperFromLinks(frame->joint_angles);

  std::vector<EmbreeDevice::Instance> render_instances = {{dome_scene_.get(), Eigen::Isometry3d::Identity()}};
  frame->render_instance_link = {-1};
  const auto visual = MachineScenes::Representation::kVisual;
  for (const auto& inst : machine_scenes_->Instances(frame->upper_from_links, visual, false)) render_instances.push_back(inst);
  for (int link : machine_scenes_->InstanceLinks(visual, false)) frame->render_instance_link.push_back(link);
  frame->render_scene = device_->MakeInstanceScene(render_instances);

  const auto occluder = MachineScenes::Representation::kOccluder;
  frame->occluder_scene = device_->MakeInstanceScene(machine_scenes_->Instances(frame->upper_from_links, occluder, true));
  frame->occlusion = RunOcclusionPass(map_, frame->occluder_scene.get(),
                                      PosedOccluderSpheres(*machine_scenes_, frame->upper_from_links), &frame->vertex_mask);
  frame->images = std::move(images);
  if (auto s = device_->TakeError(); !s.ok()) return s;
  return std::shared_ptr<const FrameState>(std::move(frame));
}

void Renderer::Render(const FrameState& frame, const VirtualCamera& view, const RenderOptions& options,
                      cv::Mat* rgb, ViewCache* cache) const {
  rgb->create(view.height, view.width, CV_8UC3);
  const Eigen::Isometry3d upper_from_view =
      view.frame == ViewFrame::kUpper ? view.parent_from_view
                                      : MachineModel::BaseFromUpper(frame.swing_rad).inverse() * view.parent_from_view;
  const Eigen::Matrix3f rot = upper_from_view.linear().cast<float>();
  const Eigen::Vector3f trans = upper_from_view.translation().cast<float>();
  const std::vector<CameraMask>& mask = options.mode == RenderMode::kProposed ? frame.vertex_mask : map_.fov_mask;
  RTCScene scene = options.arm == ArmStyle::kHidden ? dome_scene_.get() : frame.render_scene.get();
  const float theta_th = static_cast<float>(rig_.blend.theta_th_rad);
  const int num_cameras = static_cast<int>(rig_.cameras.size());

  // Seed 000 Eq. 5-6 for the two cameras with the smallest incidence angles (-1: none).
  auto blend = [&](int c0, const Eigen::Vector2f& px0, float theta0, int c1, const Eigen::Vector2f& px1,
                   float theta1) -> Eigen::Vector3f {
    if (c0 < 0) return Eigen::Vector3f::Zero();
    const Eigen::Vector3f a = SampleBilinear(frame.images[c0], px0.x(), px0.y());
    if (c1 < 0) return a;
    const float alpha = BlendAlpha(theta1 - theta0, theta_th);
    if (alpha >= 1.0f) return a;
    return alpha * a + (1.0f - alpha) * SampleBilinear(frame.images[c1], px1.x(), px1.y());
  };

  if (cache != nullptr && !cache->Matches(view, upper_from_view)) BuildViewCache(view, upper_from_view, cache);

  // Colour of a dome point, or black where no allowed camera images it.
  auto shade_dome = [&](const Eigen::Vector3f& p, unsigned prim) -> Eigen::Vector3f {
    const std::uint32_t* tri = dome_.indices.data() + 3 * prim;
    const CameraMask allowed = mask[tri[0]] & mask[tri[1]] & mask[tri[2]];
    int best[2] = {-1, -1};
    float best_theta[2] = {std::numeric_limits<float>::infinity(), std::numeric_limits<float>::infinity()};
    Eigen::Vector2d best_px[2];
    for (int c = 0; c < num_cameras; ++c) {
      if (!(allowed & (1u << c))) continue;
      Eigen::Vector2d px;
      float theta;
      if (!ProjectDomePoint(c, p, &px, &theta) || theta >= best_theta[1]) continue;
      if (theta < best_theta[0]) {
        best[1] = best[0]; best_theta[1] = best_theta[0]; best_px[1] = best_px[0];
        best[0] = c; best_theta[0] = theta; best_px[0] = px;
      } else {
        best[1] = c; best_theta[1] = theta; best_px[1] = px;
      }
    }
    return blend(best[0], best_px[0].cast<float>(), best_theta[0], best[1], best_px[1].cast<float>(), best_theta[1]);
  };

  // The same from a view cache: the candidates are sorted by incidence, so the first two that
  // the mask allows are the two with the smallest angles.
  auto shade_cached = [&](size_t pixel) -> Eigen::Vector3f {
    const std::uint32_t prim = cache->triangle[pixel];
    if (prim == ViewCache::kNoHit) return Eigen::Vector3f::Zero();
    const std::uint32_t* tri = dome_.indices.data() + 3 * prim;
    const CameraMask allowed = mask[tri[0]] & mask[tri[1]] & mask[tri[2]];
    const ViewCache::Candidate* c = &cache->candidates[pixel * ViewCache::kMaxCandidates];
    const ViewCache::Candidate* found[2] = {nullptr, nullptr};
    for (int k = 0, n = cache->count[pixel]; k < n && !found[1]; ++k) {
      if (allowed & (1u << c[k].camera)) (found[0] ? found[1] : found[0]) = &c[k];
    }
    auto px = [](const ViewCache::Candidate* f) {
      return Eigen::Vector2f(f->u / ViewCache::kPixelScale, f->v / ViewCache::kPixelScale);
    };
    auto theta = [](const ViewCache::Candidate* f) { return f->incidence / ViewCache::kIncidenceScale; };
    if (!found[0]) return Eigen::Vector3f::Zero();
    if (!found[1]) return blend(found[0]->camera, px(found[0]), theta(found[0]), -1, {}, 0.0f);
    return blend(found[0]->camera, px(found[0]), theta(found[0]), found[1]->camera, px(found[1]), theta(found[1]));
  };

  auto trace_dome = [&](const Eigen::Vector3f& o, const Eigen::Vector3f& d) -> Eigen::Vector3f {
    RTCIntersectContext context;
    rtcInitIntersectContext(&context);
    RTCRayHit rh = MakeRayHit(o, d);
    rtcIntersect1(dome_scene_.get(), &context, &rh);
    if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) return Eigen::Vector3f::Zero();
    return shade_dome(o + rh.ray.tfar * d, rh.hit.primID);
  };

  auto shade_machine = [&](int link, const RTCRayHit& rh, const Eigen::Vector3f& d) -> Eigen::Vector3f {
    const Eigen::Vector3f albedo = machine_->links()[link].visual.AlbedoAt(rh.hit.primID, rh.hit.u, rh.hit.v);
    // Geometric normal from the object space of the instance, rotated into the upper frame.
    const Eigen::Vector3f n_obj(rh.hit.Ng_x, rh.hit.Ng_y, rh.hit.Ng_z);
    const Eigen::Vector3f n = (frame.upper_from_links[link].linear().cast<float>() * n_obj).normalized();
    // Headlight plus a fixed sun: enough shape cues without pretending to be a lighting model.
    const Eigen::Vector3f sun = Eigen::Vector3f(0.3f, 0.2f, 0.93f).normalized();
    const float shade = 0.35f + 0.4f * std::abs(n.dot(d)) + 0.25f * std::max(0.0f, std::abs(n.dot(sun)));
    return albedo * std::min(shade, 1.0f);
  };

  // Pixels the machine can cover: each link's box projected into the view. Everywhere else
  // the ray only needs the dome's own (single-level) BVH, or with a view cache no ray at all.
  struct Rect { int x0, y0, x1, y1; };
  std::vector<Rect> machine_rects;
  if (scene != dome_scene_.get()) {
    const Eigen::Isometry3d view_from_upper = upper_from_view.inverse();
    for (size_t l = 0; l < machine_->links().size(); ++l) {
      const TriangleMesh& mesh = machine_->links()[l].visual;
      if (mesh.num_triangles() == 0) continue;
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

  // 4 x 4 pixel tiles traced as one packet of 16 coherent rays.
  constexpr int kTile = 4;
  const int tiles_x = (view.width + kTile - 1) / kTile;
  const int tiles_y = (view.height + kTile - 1) / kTile;
  tbb::parallel_for(tbb::blocked_range<int>(0, tiles_y, 2), [&](const tbb::blocked_range<int>& tile_rows) {
    RTCIntersectContext context;
    RTCRayHit16 packet;
    alignas(64) int valid[16];  // Embree requires the valid mask aligned like the packet
    Eigen::Vector3f origins[16], dirs[16];
    for (int ty = tile_rows.begin(); ty != tile_rows.end(); ++ty) {
      for (int tx = 0; tx < tiles_x; ++tx) {
        const int x0 = tx * kTile, y0 = ty * kTile;
        const bool machine_tile = machine_can_cover(x0, y0, x0 + kTile - 1, y0 + kTile - 1);
        if (cache != nullptr && !machine_tile) {
          // Nothing but the dome can be here: no ray at all.
          for (int y = y0; y < std::min(y0 + kTile, view.height); ++y) {
            std::uint8_t* out = rgb->ptr<std::uint8_t>(y);
            for (int x = x0; x < std::min(x0 + kTile, view.width); ++x) {
              StoreRgb(shade_cached(static_cast<size_t>(y) * view.width + x), out + 3 * x);
            }
          }
          continue;
        }
        RTCScene tile_scene = machine_tile ? scene : dome_scene_.get();
        for (int i = 0; i < 16; ++i) {
          const int x = x0 + i % kTile, y = y0 + i / kTile;
          valid[i] = (x < view.width && y < view.height) ? -1 : 0;
          Eigen::Vector3d o_view, d_view;
          view.RayInView(std::min(x, view.width - 1) + 0.5, std::min(y, view.height - 1) + 0.5, &o_view, &d_view);
          origins[i] = rot * o_view.cast<float>() + trans;
          dirs[i] = rot * d_view.cast<float>();
          packet.ray.org_x[i] = origins[i].x(); packet.ray.org_y[i] = origins[i].y(); packet.ray.org_z[i] = origins[i].z();
          packet.ray.dir_x[i] = dirs[i].x(); packet.ray.dir_y[i] = dirs[i].y(); packet.ray.dir_z[i] = dirs[i].z();
          packet.ray.tnear[i] = 0.0f;
          packet.ray.tfar[i] = std::numeric_limits<float>::infinity();
          packet.ray.time[i] = 0.0f;
          packet.ray.mask[i] = 0xFFFFFFFF;
          packet.ray.id[i] = 0;
          packet.ray.flags[i] = 0;
          packet.hit.geomID[i] = RTC_INVALID_GEOMETRY_ID;
          packet.hit.instID[0][i] = RTC_INVALID_GEOMETRY_ID;
        }
        rtcInitIntersectContext(&context);
        rtcIntersect16(valid, tile_scene, &context, &packet);
        for (int i = 0; i < 16; ++i) {
          if (!valid[i]) continue;
          const int x = x0 + i % kTile, y = y0 + i / kTile;
          const Eigen::Vector3f& o = origins[i];
          const Eigen::Vector3f& d = dirs[i];
          Eigen::Vector3f color = Eigen::Vector3f::Zero();
          if (packet.hit.geomID[i] != RTC_INVALID_GEOMETRY_ID) {
            const unsigned inst = packet.hit.instID[0][i];
            const bool dome_hit = tile_scene == dome_scene_.get() || frame.render_instance_link[inst] < 0;
            const size_t pixel = static_cast<size_t>(y) * view.width + x;
            if (dome_hit) {
              color = cache ? shade_cached(pixel) : shade_dome(o + packet.ray.tfar[i] * d, packet.hit.primID[i]);
            } else {
              RTCRayHit rh;
              rh.hit.primID = packet.hit.primID[i];
              rh.hit.u = packet.hit.u[i];
              rh.hit.v = packet.hit.v[i];
              rh.hit.Ng_x = packet.hit.Ng_x[i];
              rh.hit.Ng_y = packet.hit.Ng_y[i];
              rh.hit.Ng_z = packet.hit.Ng_z[i];
              const Eigen::Vector3f machine = shade_machine(frame.render_instance_link[inst], rh, d);
              if (options.arm == ArmStyle::kGhost) {
                color = options.ghost_opacity * machine +
                        (1.0f - options.ghost_opacity) * (cache ? shade_cached(pixel) : trace_dome(o, d));
              } else {
                color = machine;
              }
            }
          }
          StoreRgb(color, rgb->ptr<std::uint8_t>(y) + 3 * x);
        }
      }
    }
  });
}

bool Renderer::ProjectDomePoint(int c, const Eigen::Vector3f& p, Eigen::Vector2d* pixel, float* incidence) const {
  const Eigen::Vector3f q = cam_from_upper_[c].leftCols<3>() * p + cam_from_upper_[c].col(3);
  const calib::CameraModel& model = rig_.cameras[c].model;
  if (!model.ImgFromCam(q.cast<double>(), pixel) || !model.InImage(*pixel)) return false;
  *incidence = std::atan2(std::sqrt(q.x() * q.x() + q.y() * q.y()), q.z());
  return true;
}

bool ViewCache::Matches(const VirtualCamera& v, const Eigen::Isometry3d& upper_from_v) const {
  return v.width == view.width && v.height == view.height && v.projection == view.projection &&
         v.horizontal_fov_deg == view.horizontal_fov_deg && v.metres_per_pixel == view.metres_per_pixel &&
         upper_from_v.matrix() == upper_from_view && static_cast<size_t>(v.width) * v.height == triangle.size();
}

size_t ViewCache::Bytes() const {
  return triangle.size() * sizeof(std::uint32_t) + count.size() + candidates.size() * sizeof(Candidate);
}

void Renderer::BuildViewCache(const VirtualCamera& view, const Eigen::Isometry3d& upper_from_view, ViewCache* cache) const {
  const size_t n = static_cast<size_t>(view.width) * view.height;
  cache->view = view;
  cache->upper_from_view = upper_from_view.matrix();
  cache->triangle.assign(n, ViewCache::kNoHit);
  cache->count.assign(n, 0);
  cache->candidates.resize(n * ViewCache::kMaxCandidates);
  const Eigen::Matrix3f rot = upper_from_view.linear().cast<float>();
  const Eigen::Vector3f trans = upper_from_view.translation().cast<float>();
  const int num_cameras = static_cast<int>(rig_.cameras.size());
  tbb::parallel_for(tbb::blocked_range<int>(0, view.height, 4), [&](const tbb::blocked_range<int>& rows) {
    RTCIntersectContext context;
    for (int y = rows.begin(); y != rows.end(); ++y) {
      for (int x = 0; x < view.width; ++x) {
        const size_t pixel = static_cast<size_t>(y) * view.width + x;
        Eigen::Vector3d o_view, d_view;
        view.RayInView(x + 0.5, y + 0.5, &o_view, &d_view);
        const Eigen::Vector3f o = rot * o_view.cast<float>() + trans;
        const Eigen::Vector3f d = rot * d_view.cast<float>();
        rtcInitIntersectContext(&context);
        RTCRayHit rh = MakeRayHit(o, d);
        rtcIntersect1(dome_scene_.get(), &context, &rh);
        if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) continue;
        cache->triangle[pixel] = rh.hit.primID;
        const Eigen::Vector3f p = o + rh.ray.tfar * d;
        const std::uint32_t* tri = dome_.indices.data() + 3 * rh.hit.primID;
        const CameraMask in_view = map_.fov_mask[tri[0]] & map_.fov_mask[tri[1]] & map_.fov_mask[tri[2]];
        std::pair<float, ViewCache::Candidate> found[kMaxCameras];
        int num_found = 0;
        // ReadRig allows at most kMaxCameras; the bound keeps `found` safe for any rig.
        for (int c = 0; c < std::min(num_cameras, kMaxCameras); ++c) {
          if (!(in_view & (1u << c))) continue;
          Eigen::Vector2d px;
          float theta;
          if (!ProjectDomePoint(c, p, &px, &theta)) continue;
          ViewCache::Candidate cand;
          cand.camera = static_cast<std::uint8_t>(c);
          cand.u = static_cast<std::uint16_t>(std::lround(px.x() * ViewCache::kPixelScale));
          cand.v = static_cast<std::uint16_t>(std::lround(px.y() * ViewCache::kPixelScale));
          cand.incidence = static_cast<std::uint16_t>(std::lround(std::clamp(theta, 0.0f, 3.2f) * ViewCache::kIncidenceScale));
          found[num_found++] = {theta, cand};
        }
        // Insertion sort by incidence: at most kMaxCameras entries.
        for (int i = 1; i < num_found; ++i)
          for (int j = i; j > 0 && found[j].first < found[j - 1].first; --j) std::swap(found[j], found[j - 1]);
        const int keep = std::min(num_found, ViewCache::kMaxCandidates);
        for (int k = 0; k < keep; ++k) cache->candidates[pixel * ViewCache::kMaxCandidates + k] = found[k].second;
        cache->count[pixel] = static_cast<std::uint8_t>(keep);
      }
    }
  });
}

}  // namespace excaview::scene
