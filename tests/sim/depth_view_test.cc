// The depth mesh in the operator's view, against the simulator's truth: the pit seen from the
// side lies at its true depth instead of on the dome's flat ground (seed 000 Fig. 12), every
// drawing path shows the same mesh, and the paper's positional check: checker-cloth corners
// found in the dome image and the same corners in the depth data are within 1 % of the
// sensor's distance of each other (seed 000 §4.3 reports 3.3 %).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "scene/rgbd_updater.h"
#include "scene/virtual_camera.h"
#include "sim/sim_world.h"

namespace excaview::sim {
namespace {

class DepthViewTest : public SimWorldTest<1024> {
 protected:
  struct Frame {
    scene::JointAngles angles;
    scene::RgbdFrame rgbd;
    cv::Mat labels;  // the simulator's truth: what each depth pixel sees
    std::shared_ptr<const scene::DepthMeshFrame> depth;
    std::shared_ptr<const scene::FrameState> state;
  };

  // `site_only`: the depth pixels that see the machine (the bucket) are dropped, so that every
  // mesh point is ground or pit, whose true height is known.
  static Frame MakeFrame(const scene::JointAngles& angles, const DepthNoiseModel& noise, bool site_only = false,
                         scene::DepthBvhUpdate bvh = scene::kDefaultDepthBvhUpdate,
                         const scene::Renderer* renderer = nullptr) {
    Frame f;
    f.angles = angles;
    auto images = sim_->RenderCameras(angles);
    EXPECT_TRUE(images.ok()) << images.status();
    cv::Mat labels;
    auto rgbd = sim_->RenderRgbd(*rig_->rgbd, angles, noise, 1'000'000, &labels);
    EXPECT_TRUE(rgbd.ok()) << rgbd.status();
    if (!images.ok() || !rgbd.ok()) return f;
    f.rgbd = *rgbd;
    f.labels = labels;
    if (site_only) f.rgbd.depth_mm.setTo(0, labels == static_cast<std::uint8_t>(TruthLabel::kMachine));
    auto updater = scene::DepthMeshUpdater::Create(device_, sim_->machine(), *rig_->rgbd, bvh);
    EXPECT_TRUE(updater.ok()) << updater.status();
    const absl::Status updated = (*updater)->Update(f.rgbd, angles, f.rgbd.capture_us);
    EXPECT_TRUE(updated.ok()) << updated;
    f.depth = (*updater)->Current(f.rgbd.capture_us);
    auto state = (renderer ? renderer : renderer_.get())->PrepareFrame(angles, *std::move(images), 0xFF, f.depth);
    EXPECT_TRUE(state.ok()) << state.status();
    if (state.ok()) f.state = *state;
    return f;
  }

  // From beside the pit, level with the ground, looking across it (base frame).
  static scene::VirtualCamera SideView() {
    scene::VirtualCamera view;
    view.projection = scene::Projection::kPinhole;
    view.frame = scene::ViewFrame::kBase;
    view.width = 480;
    view.height = 270;
    view.horizontal_fov_deg = 70.0;
    view.parent_from_view = scene::OpticalFromBodyPose({6.8, -6.0, 1.6}, {0.0, 0.12, M_PI / 2});
    return view;
  }

  // The renderer through the dome texture, a frame at t = 4 s with its depth mesh (no BVH:
  // drawn by the raster, as in the daemon) and the two views that see much of the mesh: from
  // beside the pit and the front-high preset. Empty (no frame state) on failure.
  struct MeshViews {
    std::unique_ptr<scene::Renderer> textured;
    Frame f;
    std::vector<std::pair<std::string, scene::VirtualCamera>> views;
  };
  static MeshViews MakeMeshViews() {
    MeshViews m;
    m.textured = MakeTexturedRenderer();
    if (!m.textured) return m;
    m.f = MakeFrame(DiggingCycle::At(4.0), DepthNoiseModel{}, false, scene::DepthBvhUpdate::kNone, m.textured.get());
    auto front_high = scene::ViewPreset("front-high", 480, 272, 0.05);
    EXPECT_TRUE(front_high.ok());
    if (!front_high.ok()) m.f.state = nullptr;
    m.views = {{"side", SideView()}, {"front-high", front_high.ok() ? *front_high : SideView()}};
    return m;
  }

  static Eigen::Isometry3d UpperFromView(const Frame& f, const scene::VirtualCamera& view) {
    return scene::Renderer::UpperFromView(*f.state, view);
  }
};

TEST_F(DepthViewTest, PitIsSeenInThreeDFromTheSide) {
  const Frame f = MakeFrame(DiggingCycle::At(4.0), DepthNoiseModel::Exact(), /*site_only=*/true);
  ASSERT_TRUE(f.state && f.depth);
  const scene::VirtualCamera view = SideView();
  scene::RenderOptions options;
  options.arm = scene::ArmStyle::kHidden;  // nothing in front of the mesh: every mesh pixel is the mesh
  options.depth.layers = scene::kDepthSurface;
  scene::ViewCache cache;
  cv::Mat rgb;
  renderer_->Render(*f.state, view, options, &rgb, &cache);
  const scene::DepthLayerImage& layer = cache.depth_layer;
  ASSERT_TRUE(layer.drawn());

  const Eigen::Isometry3d upper_from_view = UpperFromView(f, view);
  const scene::PixelRays rays(view, upper_from_view);
  const Eigen::Isometry3d base_from_upper = scene::MachineModel::BaseFromUpper(f.state->swing_rad);
  const PitSpec& pit = sim_->site().spec().pit;
  std::vector<double> errors;
  int below = 0, mismatched = 0, covered = 0;
  for (int y = 0; y < view.height; ++y) {
    for (int x = 0; x < view.width; ++x) {
      const size_t pixel = static_cast<size_t>(y) * view.width + x;
      const std::uint32_t c = layer.rgba(pixel);
      if ((c >> 24) != 255) continue;
      ++covered;
      const cv::Vec3b out = rgb.at<cv::Vec3b>(y, x);
      mismatched += out != cv::Vec3b(c & 0xFF, (c >> 8) & 0xFF, (c >> 16) & 0xFF);
      Eigen::Vector3f o, d;
      rays.Ray(x, y, &o, &d);
      const Eigen::Vector3d p = base_from_upper * (o + layer.distance(pixel) * d).cast<double>();
      if (p.z() < -0.3) ++below;
      if (PitDepth(pit, p.x(), p.y()) > 0.05) errors.push_back(std::abs(p.z() + PitDepth(pit, p.x(), p.y())));
    }
  }
  // The frame shows the mesh wherever it is drawn: the dome's ground does not hide it.
  EXPECT_EQ(mismatched, 0) << "of " << covered;
  // Seen from the side, much of the view looks into the pit, below the ground plane: a flat
  // ground would put all of it at z = 0.
  EXPECT_GT(below, 3000) << "of " << covered;
  ASSERT_GT(errors.size(), 3000u);
  std::sort(errors.begin(), errors.end());
  const double median = errors[errors.size() / 2], p90 = errors[errors.size() * 9 / 10];
  RecordProperty("pit_pixels", static_cast<int>(errors.size()));
  RecordProperty("pit_median_error_mm", static_cast<int>(std::lround(median * 1000)));
  RecordProperty("pit_p90_error_mm", static_cast<int>(std::lround(p90 * 1000)));
  std::printf("pit pixels %zu below ground %d, height error median %.1f mm p90 %.1f mm\n", errors.size(), below,
              median * 1000, p90 * 1000);
  EXPECT_LT(median, 0.02);
  EXPECT_LT(p90, 0.05);
}

TEST_F(DepthViewTest, EveryPathDrawsTheSameMesh) {
  const Frame f = MakeFrame(DiggingCycle::At(4.0), DepthNoiseModel{});
  ASSERT_TRUE(f.state && f.depth);
  const scene::VirtualCamera view = SideView();  // 270 rows: the last row of 4 x 4 tiles is cut
  auto differing = [](const cv::Mat& a, const cv::Mat& b) {
    cv::Mat diff;
    cv::absdiff(a, b, diff);
    cv::Mat sum;
    cv::transform(diff, sum, cv::Matx13f(1, 1, 1));
    return cv::countNonZero(sum > 24);
  };
  const int n = view.width * view.height;
  for (const scene::ArmStyle arm : {scene::ArmStyle::kSolid, scene::ArmStyle::kHidden}) {
    SCOPED_TRACE(arm == scene::ArmStyle::kSolid ? "solid" : "hidden");
    scene::RenderOptions options;
    options.arm = arm;
    options.depth.layers = scene::kDefaultDepthLayers | scene::kDepthPoints;
    // From this far the raster would draw a coarser grid (checked below): the three paths are
    // held to each other on the full grid.
    options.depth.shape_grid_max_px = options.depth.colour_grid_max_px = 0.0f;
    cv::Mat offline, moving, held;
    renderer_->Render(*f.state, view, options, &offline);  // no cache: the mesh traced
    scene::ViewCache cache;
    renderer_->Render(*f.state, view, options, &moving, &cache);  // first frame: rasterised
    renderer_->Render(*f.state, view, options, &held, &cache);    // held: from the view cache
    EXPECT_EQ(cache.depth_layer.level(), 0);
    // By default the raster draws the mesh's blocks from every 2nd vertex (near) to every 8th
    // (far), coloured from every 2nd, which moves the wireframe's lines by under a pixel: 3.8 %
    // (solid) and 4.7 % (hidden) of the view differ, where the full grid's paths differ on
    // under 0.5 %. The grids' pictures are compared in depth_layers_test.
    {
      scene::RenderOptions coarse = options;
      coarse.depth.shape_grid_max_px = scene::DepthLayerStyle().shape_grid_max_px;
      coarse.depth.colour_grid_max_px = scene::DepthLayerStyle().colour_grid_max_px;
      cv::Mat coarse_moving;
      scene::ViewCache coarse_cache;
      renderer_->Render(*f.state, view, coarse, &coarse_moving, &coarse_cache);
      EXPECT_EQ(coarse_cache.depth_layer.finest_level(), 1);
      EXPECT_EQ(coarse_cache.depth_layer.level(), 3);
      EXPECT_EQ(coarse_cache.depth_layer.colour_level(), 1);
      EXPECT_LT(differing(moving, coarse_moving), n / 15);
    }
    cv::Mat no_mesh;
    options.depth.layers = 0;
    renderer_->Render(*f.state, view, options, &no_mesh);
    EXPECT_LT(differing(offline, moving), n / 200);
    EXPECT_LT(differing(moving, held), n / 200);
    // And the mesh is there at all: without it a good part of the view changes.
    EXPECT_GT(differing(offline, no_mesh), n / 20);
  }
}

// The daemon builds no BVH for the mesh (DepthBvhUpdate::kNone): its live views rasterise it,
// and so does a render without a view cache, which would otherwise trace it.
TEST_F(DepthViewTest, AMeshWithoutABvhIsDrawnByTheRaster) {
  const scene::JointAngles angles = DiggingCycle::At(4.0);
  const Frame traced = MakeFrame(angles, DepthNoiseModel::Exact());
  const Frame untraced = MakeFrame(angles, DepthNoiseModel::Exact(), false, scene::DepthBvhUpdate::kNone);
  ASSERT_TRUE(traced.state && untraced.state && traced.depth && untraced.depth);
  EXPECT_TRUE(traced.depth->traceable());
  EXPECT_FALSE(untraced.depth->traceable());
  EXPECT_EQ(untraced.depth->mesh.triangle_count(), traced.depth->mesh.triangle_count());
  const scene::VirtualCamera view = SideView();
  scene::RenderOptions options;
  options.depth.layers = scene::kDefaultDepthLayers;
  // A live view's frames: the same mesh, the same raster, the same pixels.
  cv::Mat live_traced, live_untraced;
  scene::ViewCache cache_a, cache_b;
  renderer_->Render(*traced.state, view, options, &live_traced, &cache_a);
  renderer_->Render(*untraced.state, view, options, &live_untraced, &cache_b);
  EXPECT_EQ(cv::norm(live_traced, live_untraced, cv::NORM_INF), 0.0);
  // Offline: the frame with a BVH is traced, the other rasterised; on the full grid (the
  // trace's) they differ at edge pixels only, and both show the mesh.
  options.depth.shape_grid_max_px = options.depth.colour_grid_max_px = 0.0f;
  cv::Mat offline_traced, offline_untraced, no_mesh;
  renderer_->Render(*traced.state, view, options, &offline_traced);
  renderer_->Render(*untraced.state, view, options, &offline_untraced);
  options.depth.layers = 0;
  renderer_->Render(*untraced.state, view, options, &no_mesh);
  auto differing = [](const cv::Mat& a, const cv::Mat& b) {
    cv::Mat diff, sum;
    cv::absdiff(a, b, diff);
    cv::transform(diff, sum, cv::Matx13f(1, 1, 1));
    return cv::countNonZero(sum > 24);
  };
  const int n = view.width * view.height;
  EXPECT_LT(differing(offline_traced, offline_untraced), n / 100);
  EXPECT_GT(differing(offline_untraced, no_mesh), n / 20);
}

// Through the dome texture, 8 x 8 blocks that only the depth mesh covers are shaded as smooth
// blocks of the dome with the mesh laid over them (or are the mesh alone where it covers every
// pixel opaquely). They must match the 4 x 4 tiles, which evaluate every pixel exactly, as
// closely as blocks without the mesh do (FidelityTest.SmoothTextureBlocksRenderWhatTheTilesRender):
// a mesh left out, drawn twice or shifted by a pixel would differ all over its part of the view.
TEST_F(DepthViewTest, SmoothBlocksUnderTheMeshRenderWhatTheTilesRender) {
  const MeshViews m = MakeMeshViews();
  ASSERT_TRUE(m.textured && m.f.state && m.f.depth);
  scene::Renderer* textured = m.textured.get();
  const Frame& f = m.f;
  for (const auto& [name, view] : m.views) {
    for (const scene::ArmStyle arm : {scene::ArmStyle::kSolid, scene::ArmStyle::kHidden}) {
      SCOPED_TRACE(name + (arm == scene::ArmStyle::kSolid ? " solid" : " hidden"));
      scene::RenderOptions options;
      options.dome = scene::DomeSampling::kTexture;
      options.arm = arm;
      options.depth.layers = scene::kDefaultDepthLayers;  // the surface and its translucent wireframe
      cv::Mat blocks, tiles, no_mesh, diff;
      scene::ViewCache cache_blocks, cache_tiles, cache_no_mesh;
      textured->set_smooth_texture_blocks(true);
      textured->Render(*f.state, view, options, &blocks, &cache_blocks);
      textured->set_smooth_texture_blocks(false);
      textured->Render(*f.state, view, options, &tiles, &cache_tiles);
      textured->set_smooth_texture_blocks(true);
      cv::absdiff(blocks, tiles, diff);
      diff = diff.reshape(1);
      const double mean = cv::mean(diff)[0];
      const double over_two = static_cast<double>(cv::countNonZero(diff > 2)) / static_cast<double>(diff.total());
      // The mesh is a good part of the view, so a wrong mesh over the blocks would show.
      options.depth.layers = 0;
      textured->Render(*f.state, view, options, &no_mesh, &cache_no_mesh);
      cv::Mat mesh_diff;
      cv::absdiff(blocks, no_mesh, mesh_diff);
      cv::transform(mesh_diff, mesh_diff, cv::Matx13f(1, 1, 1));
      const double mesh_share = static_cast<double>(cv::countNonZero(mesh_diff > 24)) / static_cast<double>(mesh_diff.total());
      std::printf("%s: blocks vs tiles mean difference %.3f levels, %.4f %% over 2; the mesh changes %.1f %% of the view\n",
                  name.c_str(), mean, 100 * over_two, 100 * mesh_share);
      EXPECT_GT(mesh_share, 0.02);  // 3.4 - 9.8 % measured
      EXPECT_LT(mean, 0.05);
      EXPECT_LT(over_two, 0.003);
    }
  }
}

TEST_F(DepthViewTest, MachineTilesWithoutTheDomeKeepTheMeshInFront) {
  // A solid machine's tile that skips the dome still holds its hits to the depth mesh: where
  // the mesh is nearer (the pit's rim before the tracks, seen from beside the pit), the pixel
  // shows the mesh over the dome, which the tile then evaluates after all. The picture must
  // be the one the tiles draw with the dome evaluated everywhere (with the mesh left out of
  // the skipping tiles' test, 42 and 129 values differ).
  const MeshViews m = MakeMeshViews();
  ASSERT_TRUE(m.textured && m.f.state && m.f.depth);
  scene::Renderer* textured = m.textured.get();
  const Frame& f = m.f;
  for (const auto& [name, view] : m.views) {
    SCOPED_TRACE(name);
    scene::RenderOptions options;
    options.dome = scene::DomeSampling::kTexture;
    options.depth.layers = scene::kDefaultDepthLayers;
    cv::Mat skipped, evaluated, no_mesh, diff;
    scene::ViewCache cache_skipped, cache_evaluated, cache_no_mesh;
    textured->Render(*f.state, view, options, &skipped, &cache_skipped);
    textured->set_machine_tiles_skip_dome(false);
    textured->Render(*f.state, view, options, &evaluated, &cache_evaluated);
    textured->set_machine_tiles_skip_dome(true);
    options.depth.layers = 0;
    textured->Render(*f.state, view, options, &no_mesh, &cache_no_mesh);
    cv::absdiff(skipped, no_mesh, diff);
    EXPECT_GT(cv::countNonZero(diff.reshape(1)), 1000);  // the mesh is in the view
    cv::absdiff(skipped, evaluated, diff);
    EXPECT_EQ(cv::countNonZero(diff.reshape(1)), 0);
  }
}

// Seed 000 §4.3: the cloth's corners in the dome image and in the RGB-D data.
TEST_F(DepthViewTest, ClothCornersInTheDomeAndTheDepthDataAgree) {
  // The arm drawn in, swung towards the cloth: the sensor sees all 35 inner corners from 5 m.
  scene::JointAngles angles = DiggingCycle::At(8.5);
  angles[sim_->machine().swing_joint()] = 0.7;
  const Frame f = MakeFrame(angles, DepthNoiseModel{});
  ASSERT_TRUE(f.state && f.depth);
  const ClothSpec& cloth = sim_->site().spec().cloth;
  const scene::RgbdSensor& sensor = *rig_->rgbd;
  const Eigen::Isometry3d base_from_upper = scene::MachineModel::BaseFromUpper(f.state->swing_rad);
  const Eigen::Isometry3d base_from_sensor = base_from_upper * f.depth->mesh.upper_from_sensor;

  // The dome alone (no mesh drawn), straight down over the cloth, 8 mm per pixel.
  scene::VirtualCamera top;
  top.projection = scene::Projection::kOrthographic;
  top.frame = scene::ViewFrame::kBase;
  top.width = 400;
  top.height = 400;
  top.metres_per_pixel = 0.008;
  const Eigen::Vector3d centre(cloth.center.x(), cloth.center.y(), 0.0);
  top.parent_from_view = scene::LookAt(centre + Eigen::Vector3d(0, 0, 10), centre, Eigen::Vector3d::UnitX());
  scene::RenderOptions options;
  options.depth.layers = 0;
  options.arm = scene::ArmStyle::kHidden;
  cv::Mat dome_rgb, dome_grey, colour_grey;
  renderer_->Render(*f.state, top, options, &dome_rgb);
  cv::cvtColor(dome_rgb, dome_grey, cv::COLOR_RGB2GRAY);
  cv::cvtColor(f.rgbd.rgb, colour_grey, cv::COLOR_RGB2GRAY);
  const Eigen::Isometry3d top_from_base = top.parent_from_view.inverse();

  // Each inner corner, found near its true place in both images by the saddle-point refinement
  // every checkerboard calibration uses; a corner either image does not show is left out.
  const cv::TermCriteria until(cv::TermCriteria::EPS | cv::TermCriteria::COUNT, 50, 1e-3);
  std::vector<double> relative;
  double worst_shift = 0.0;
  for (int i = 1; i < cloth.rows; ++i) {
    for (int j = 1; j < cloth.cols; ++j) {
      const Eigen::Vector3d truth(cloth.center.x() + (i - cloth.rows / 2.0) * cloth.square_m,
                                  cloth.center.y() + (j - cloth.cols / 2.0) * cloth.square_m, 0.0);
      // Dome image: orthographic, so the pixel gives the ground point.
      const Eigen::Vector3d in_top = top_from_base * truth;
      std::vector<cv::Point2f> dome_px = {{static_cast<float>(in_top.x() / top.metres_per_pixel + 0.5 * top.width - 0.5),
                                           static_cast<float>(in_top.y() / top.metres_per_pixel + 0.5 * top.height - 0.5)}};
      const cv::Point2f dome_start = dome_px[0];
      cv::Scalar mean, sd;
      cv::meanStdDev(dome_grey(cv::Rect(cv::Point(dome_px[0]) - cv::Point(6, 6), cv::Size(13, 13))), mean, sd);
      if (sd[0] < 20.0) continue;  // no camera shows it there (black) or no contrast
      cv::cornerSubPix(dome_grey, dome_px, cv::Size(5, 5), cv::Size(-1, -1), until);
      if (cv::norm(dome_px[0] - dome_start) > 4.0) continue;
      const Eigen::Vector3d dome_in_top((dome_px[0].x + 0.5 - 0.5 * top.width) * top.metres_per_pixel,
                                        (dome_px[0].y + 0.5 - 0.5 * top.height) * top.metres_per_pixel, 0.0);
      Eigen::Vector3d dome_point = top.parent_from_view * Eigen::Vector3d(dome_in_top.x(), dome_in_top.y(), 10.0);
      dome_point.z() = 0.0;

      // Depth data: the corner in the registered colour image, its ray through the plane the
      // depth points around it lie on (a least-squares fit over 11 x 11 pixels: one pixel's
      // depth carries the sensor's noise, the cloth is flat).
      Eigen::Vector2d sensor_px;
      double depth_m;
      if (!scene::PixelDepthFromSensor(sensor.intrinsics, base_from_sensor.inverse() * truth, &sensor_px, &depth_m)) {
        continue;
      }
      std::vector<cv::Point2f> rgbd_px = {{static_cast<float>(sensor_px.x() - 0.5), static_cast<float>(sensor_px.y() - 0.5)}};
      const cv::Point2f rgbd_start = rgbd_px[0];
      cv::cornerSubPix(colour_grey, rgbd_px, cv::Size(5, 5), cv::Size(-1, -1), until);
      if (cv::norm(rgbd_px[0] - rgbd_start) > 4.0) continue;
      const int cu = static_cast<int>(std::lround(rgbd_px[0].x)), cv_ = static_cast<int>(std::lround(rgbd_px[0].y));
      // Which corners count is the truth's to say (one the bucket hides from the sensor is
      // not a measurement); where they are is the images' and the depth data's.
      const cv::Rect window(cu - 5, cv_ - 5, 11, 11);
      if ((window & cv::Rect(0, 0, f.labels.cols, f.labels.rows)) != window) continue;
      if (cv::countNonZero(f.labels(window) == static_cast<std::uint8_t>(TruthLabel::kMachine)) > 0) continue;
      std::vector<Eigen::Vector3d> points;
      for (int v = cv_ - 5; v <= cv_ + 5; ++v) {
        for (int u = cu - 5; u <= cu + 5; ++u) {
          if (u < 0 || v < 0 || u >= f.rgbd.depth_mm.cols || v >= f.rgbd.depth_mm.rows) continue;
          const std::uint16_t mm = f.rgbd.depth_mm.at<std::uint16_t>(v, u);
          if (mm == 0) continue;
          points.push_back(scene::SensorFromPixelDepth(sensor.intrinsics, {u + 0.5, v + 0.5}, mm * scene::kDepthUnitM));
        }
      }
      if (points.size() < 60) continue;
      Eigen::Vector3d mean_p = Eigen::Vector3d::Zero();
      for (const auto& p : points) mean_p += p;
      mean_p /= static_cast<double>(points.size());
      Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
      for (const auto& p : points) scatter += (p - mean_p) * (p - mean_p).transpose();
      const Eigen::Vector3d normal = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(scatter).eigenvectors().col(0);
      const Eigen::Vector3d ray =
          scene::SensorFromPixelDepth(sensor.intrinsics, {rgbd_px[0].x + 0.5, rgbd_px[0].y + 0.5}, 1.0);
      const double s = normal.dot(mean_p) / normal.dot(ray);
      const Eigen::Vector3d depth_point = base_from_sensor * (s * ray);

      const double shift = (depth_point.head<2>() - dome_point.head<2>()).norm();
      const double distance = (depth_point - base_from_sensor.translation()).norm();
      worst_shift = std::max(worst_shift, shift);
      relative.push_back(shift / distance);
    }
  }
  ASSERT_GE(relative.size(), 20u) << "corners found in both images";
  std::sort(relative.begin(), relative.end());
  double mean = 0.0;
  for (double r : relative) mean += r;
  mean /= static_cast<double>(relative.size());
  std::printf("cloth corners %zu: shift / sensor distance mean %.2f %% max %.2f %% (worst %.1f mm)\n",
              relative.size(), 100 * mean, 100 * relative.back(), 1000 * worst_shift);
  RecordProperty("corners", static_cast<int>(relative.size()));
  RecordProperty("mean_percent_x100", static_cast<int>(std::lround(mean * 1e4)));
  RecordProperty("max_percent_x100", static_cast<int>(std::lround(relative.back() * 1e4)));
  EXPECT_LT(mean, 0.01);
  EXPECT_LT(relative.back(), 0.01);
}

}  // namespace
}  // namespace excaview::sim
