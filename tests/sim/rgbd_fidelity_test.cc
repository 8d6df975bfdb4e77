// The arm RGB-D sensor against the simulator's truth: the depth mesh must put the pit floor at
// its true depth, exactly without noise and within the noise model's reach with it; the noise
// model itself does what it promises.
#include <algorithm>
#include <cmath>
#include <memory>

#include <gtest/gtest.h>

#include "scene/rgbd_updater.h"
#include "sim/sim_rig.h"
#include "sim/simulator.h"

namespace excaview::sim {
namespace {

class RgbdFidelityTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    device_ = *scene::EmbreeDevice::Create();
    rig_ = std::make_unique<scene::Rig>(MakeSimulatedRig(EXCAVIEW_ASSETS_DIR, 512));
    auto sim = Simulator::Create(*rig_, device_);
    ASSERT_TRUE(sim.ok()) << sim.status();
    sim_ = std::move(*sim);
  }
  static void TearDownTestSuite() {
    sim_.reset();
    rig_.reset();
    device_.reset();
  }

  // Digging at t = 3 s: the bucket is in the pit, the sensor about 3 m above the floor.
  static constexpr double kTime = 3.0;

  struct FloorStats {
    size_t vertices = 0;
    double median_height_error_m = 0.0;  // |median height - true floor height|
    double median_range_m = 0.0;         // sensor to floor vertex
    double p90_abs_error_m = 0.0;
    // Over every ground and pit vertex (walls and rim included): |z - true surface z| at its x, y.
    size_t surface_vertices = 0;
    double surface_p90_error_m = 0.0;
  };
  // The mesh of one simulated frame and the heights of its vertices over the pit floor's
  // footprint (shrunk by 0.1 m, so vertices a few cm off laterally cannot reach the walls),
  // leaving out the pixels the truth labels as the machine (the bucket over the floor).
  static FloorStats MeasureFloor(const DepthNoiseModel& noise) {
    FloorStats stats;
    const scene::RgbdSensor& sensor = *rig_->rgbd;
    const scene::JointAngles angles = DiggingCycle::At(kTime);
    cv::Mat labels;
    auto frame = sim_->RenderRgbd(sensor, angles, noise, 5'000'000, &labels);
    EXPECT_TRUE(frame.ok()) << frame.status();
    if (!frame.ok()) return stats;
    auto updater = scene::DepthMeshUpdater::Create(device_, sim_->machine(), sensor);
    EXPECT_TRUE(updater.ok()) << updater.status();
    const absl::Status updated = (*updater)->Update(*frame, angles, 5'000'000);
    EXPECT_TRUE(updated.ok()) << updated;
    auto current = (*updater)->Current(5'000'000);
    if (current == nullptr) return stats;
    const scene::DepthMesh& mesh = current->mesh;
    std::vector<Eigen::Vector3f> in_base;
    mesh.PositionsInBase(&in_base);
    const PitSpec& pit = sim_->site().spec().pit;
    Eigen::AlignedBox2d floor = PitFloorFootprint(pit);
    floor.min() += Eigen::Vector2d::Constant(0.1);
    floor.max() -= Eigen::Vector2d::Constant(0.1);
    const Eigen::Vector3d eye = mesh.base_from_upper * mesh.upper_from_sensor.translation();
    std::vector<double> heights, errors, ranges, surface_errors;
    for (size_t k = 0; k < mesh.vertex_count(); ++k) {
      if (!mesh.valid[k]) continue;
      const int u = static_cast<int>(k % mesh.cols) * mesh.step, v = static_cast<int>(k / mesh.cols) * mesh.step;
      const auto label = static_cast<TruthLabel>(labels.at<std::uint8_t>(v, u));
      if (label == TruthLabel::kGround || label == TruthLabel::kPit) {
        surface_errors.push_back(std::abs(in_base[k].z() + PitDepth(pit, in_base[k].x(), in_base[k].y())));
      }
      if (label == TruthLabel::kMachine) continue;
      if (!floor.contains(in_base[k].head<2>().cast<double>())) continue;
      heights.push_back(mesh.height_m[k]);
      errors.push_back(std::abs(mesh.height_m[k] + pit.depth_m));
      ranges.push_back((in_base[k].cast<double>() - eye).norm());
    }
    stats.vertices = heights.size();
    if (heights.empty()) return stats;
    auto median = [](std::vector<double> v) {
      std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
      return v[v.size() / 2];
    };
    stats.median_height_error_m = std::abs(median(heights) + pit.depth_m);
    stats.median_range_m = median(ranges);
    std::sort(errors.begin(), errors.end());
    stats.p90_abs_error_m = errors[errors.size() * 9 / 10];
    stats.surface_vertices = surface_errors.size();
    std::sort(surface_errors.begin(), surface_errors.end());
    if (!surface_errors.empty()) stats.surface_p90_error_m = surface_errors[surface_errors.size() * 9 / 10];
    return stats;
  }

  static inline std::shared_ptr<scene::EmbreeDevice> device_;
  static inline std::unique_ptr<scene::Rig> rig_;
  static inline std::unique_ptr<Simulator> sim_;
};

TEST_F(RgbdFidelityTest, PitFloorAtItsTrueDepthWithoutNoise) {
  const FloorStats stats = MeasureFloor(DepthNoiseModel::Exact());
  std::printf("exact: %zu floor vertices at median range %.2f m, median height error %.4f m, p90 |error| %.4f m\n",
              stats.vertices, stats.median_range_m, stats.median_height_error_m, stats.p90_abs_error_m);
  EXPECT_GT(stats.vertices, 1000u);
  EXPECT_GT(stats.median_range_m, 2.5);
  EXPECT_LT(stats.median_range_m, 3.5);
  EXPECT_LT(stats.median_height_error_m, 0.02);
  // Not only the median: without noise nearly every floor vertex is on the floor, and every
  // ground vertex on the true surface at its x, y (which a lateral error would break on the
  // walls, where the floor alone cannot tell).
  EXPECT_LT(stats.p90_abs_error_m, 0.02);
  std::printf("exact: %zu ground and pit vertices, p90 |z - true surface| %.4f m\n", stats.surface_vertices,
              stats.surface_p90_error_m);
  EXPECT_GT(stats.surface_vertices, 20000u);
  EXPECT_LT(stats.surface_p90_error_m, 0.01);
}

TEST_F(RgbdFidelityTest, PitFloorWithinFiveCentimetresWithTheNoiseModel) {
  const FloorStats stats = MeasureFloor(DepthNoiseModel());
  std::printf("noisy: %zu floor vertices at median range %.2f m, median height error %.4f m, p90 |error| %.4f m\n",
              stats.vertices, stats.median_range_m, stats.median_height_error_m, stats.p90_abs_error_m);
  EXPECT_GT(stats.vertices, 1000u);
  EXPECT_LT(stats.median_height_error_m, 0.05);
  // The noise is there: single vertices stray by about sigma (1.4 cm at 3 m along the ray).
  EXPECT_GT(stats.p90_abs_error_m, 0.01);
}

TEST_F(RgbdFidelityTest, NoiseIsDeterministicAndGrowsWithRangeSquared) {
  const scene::RgbdSensor& sensor = *rig_->rgbd;
  const scene::JointAngles angles = DiggingCycle::At(kTime);
  DepthNoiseModel noise;
  noise.incidence_dropout = false;
  auto exact = sim_->RenderRgbd(sensor, angles, DepthNoiseModel::Exact(), 7);
  auto a = sim_->RenderRgbd(sensor, angles, noise, 7);
  auto b = sim_->RenderRgbd(sensor, angles, noise, 7);
  ASSERT_TRUE(exact.ok() && a.ok() && b.ok());
  EXPECT_EQ(cv::norm(a->depth_mm, b->depth_mm, cv::NORM_INF), 0.0) << "same seed and time, same noise";
  EXPECT_EQ(cv::norm(a->rgb, exact->rgb, cv::NORM_INF), 0.0) << "colour carries no depth noise";
  noise.seed = 2;
  auto c = sim_->RenderRgbd(sensor, angles, noise, 7);
  ASSERT_TRUE(c.ok());
  EXPECT_GT(cv::norm(a->depth_mm, c->depth_mm, cv::NORM_L1), 0.0) << "another seed, other noise";
  // The spread of (noisy - exact) / z^2 is sigma_k wherever it is measured (bins by range).
  double sum[2] = {0, 0}, sum2[2] = {0, 0};
  long n[2] = {0, 0};
  for (int y = 0; y < a->depth_mm.rows; ++y) {
    for (int x = 0; x < a->depth_mm.cols; ++x) {
      const double z = exact->depth_mm.at<std::uint16_t>(y, x) * 1e-3;
      if (z <= 0.0 || a->depth_mm.at<std::uint16_t>(y, x) == 0) continue;
      const int bin = z < 3.2 ? 0 : 1;
      const double r = (a->depth_mm.at<std::uint16_t>(y, x) * 1e-3 - z) / (z * z);
      sum[bin] += r;
      sum2[bin] += r * r;
      ++n[bin];
    }
  }
  for (int bin = 0; bin < 2; ++bin) {
    ASSERT_GT(n[bin], 10000) << bin;
    const double mean = sum[bin] / n[bin];
    const double sigma = std::sqrt(sum2[bin] / n[bin] - mean * mean);
    EXPECT_NEAR(mean, 0.0, 0.0001) << bin;
    EXPECT_NEAR(sigma, noise.sigma_k_per_m, 0.1 * noise.sigma_k_per_m) << bin;
  }
}

TEST_F(RgbdFidelityTest, NoReturnsOnSteepIncidenceAndBeyondTheRange) {
  const scene::RgbdSensor& sensor = *rig_->rgbd;
  const scene::JointAngles angles = DiggingCycle::At(kTime);
  DepthNoiseModel noise = DepthNoiseModel::Exact();
  noise.incidence_dropout = true;
  noise.max_incidence_deg = 30.0;  // low, so the flat ground has pixels on both sides of it
  noise.max_range_m = 3.4;
  cv::Mat labels;
  auto frame = sim_->RenderRgbd(sensor, angles, noise, 0, &labels);
  ASSERT_TRUE(frame.ok());
  auto exact = sim_->RenderRgbd(sensor, angles, DepthNoiseModel::Exact(), 0);
  ASSERT_TRUE(exact.ok());
  auto upper_from_sensor = scene::UpperFromSensor(sim_->machine(), sensor, *sim_->machine().Validate(angles));
  ASSERT_TRUE(upper_from_sensor.ok());
  const Eigen::Isometry3d base_from_sensor = scene::MachineModel::BaseFromUpper(angles.at("swing_joint")) * *upper_from_sensor;
  const PitSpec& pit = sim_->site().spec().pit;
  long kept = 0, dropped = 0;
  for (int y = 0; y < frame->depth_mm.rows; ++y) {
    for (int x = 0; x < frame->depth_mm.cols; ++x) {
      const std::uint16_t mm = frame->depth_mm.at<std::uint16_t>(y, x);
      const std::uint16_t true_mm = exact->depth_mm.at<std::uint16_t>(y, x);
      ASSERT_LE(mm, 3400) << "a return beyond max_range_m";
      if (mm != 0) {
        ASSERT_EQ(mm, true_mm);
      }
      // Flat ground (normal +z): the incidence is the ray's angle from straight down. The last
      // millimetre of the pit's rounded rim is labelled ground but tilted: keep clear of it.
      if (labels.at<std::uint8_t>(y, x) != static_cast<std::uint8_t>(TruthLabel::kGround) || true_mm > 3300) continue;
      const Eigen::Vector3d p =
          base_from_sensor * scene::SensorFromPixelDepth(sensor.intrinsics, {x + 0.5, y + 0.5}, true_mm * 1e-3);
      if ((p.head<2>() - pit.center).cwiseAbs().maxCoeff() < pit.half_extent.maxCoeff() + 0.05) continue;
      const Eigen::Vector3d ray = base_from_sensor.linear() * sensor.intrinsics.CamFromImg({x + 0.5, y + 0.5});
      const double incidence_deg = std::acos(-ray.z()) * 180.0 / M_PI;
      if (incidence_deg < 29.0) {
        ASSERT_NE(mm, 0) << x << ", " << y << " at " << incidence_deg << " deg";
        ++kept;
      } else if (incidence_deg > 31.0) {
        ASSERT_EQ(mm, 0) << x << ", " << y << " at " << incidence_deg << " deg";
        ++dropped;
      }
    }
  }
  EXPECT_GT(kept, 1000);
  EXPECT_GT(dropped, 1000);
  // The default range: nothing beyond 10 m, and the sensor's frame still has returns.
  auto far = sim_->RenderRgbd(sensor, DiggingCycle::At(0.0), DepthNoiseModel(), 0);
  ASSERT_TRUE(far.ok());
  double max_mm = 0.0;
  cv::minMaxLoc(far->depth_mm, nullptr, &max_mm);
  // (Noise is added after the cut: 5 sigma at 10 m is 0.75 m.)
  EXPECT_LE(max_mm, 10750.0);
  EXPECT_GT(cv::countNonZero(far->depth_mm), 1000);
  EXPECT_GT(far->depth_mm.total() - cv::countNonZero(far->depth_mm), 10000u) << "this view reaches past 10 m";
}

TEST(SimulatedRigRgbd, ShippedRigFilesCarryTheGeneratorsSensor) {
  for (const char* name : {"rig.yaml", "rig_512.yaml"}) {
    auto shipped = scene::ReadRig(std::string(EXCAVIEW_ASSETS_DIR) + "/sim_rig/" + name);
    ASSERT_TRUE(shipped.ok()) << shipped.status();
    ASSERT_TRUE(shipped->rgbd.has_value()) << name;
    const scene::RgbdSensor made = SimRgbdSensor();
    const scene::RgbdSensor& s = *shipped->rgbd;
    EXPECT_EQ(s.id, made.id);
    EXPECT_EQ(s.link, made.link);
    EXPECT_TRUE(s.link_from_sensor.isApprox(made.link_from_sensor, 1e-9)) << name;
    EXPECT_EQ(s.intrinsics.fx, made.intrinsics.fx);
    EXPECT_EQ(s.intrinsics.cx, made.intrinsics.cx);
    EXPECT_EQ(s.intrinsics.width, made.intrinsics.width);
    EXPECT_EQ(s.intrinsics.height, made.intrinsics.height);
    EXPECT_EQ(s.rate_hz, made.rate_hz);
    EXPECT_EQ(s.max_depth_m, made.max_depth_m);
    EXPECT_EQ(s.mesh.step, made.mesh.step);
  }
}

TEST(SiteTruth, PitFloorFootprintIsWherePitDepthIsFull) {
  const PitSpec pit = SiteSpec::Default().pit;
  const Eigen::AlignedBox2d floor = PitFloorFootprint(pit);
  EXPECT_NEAR(floor.min().x(), pit.center.x() - pit.half_extent.x() + pit.wall_m, 1e-12);
  // A grid offset from the box's edges (right at an edge the cosine wall is still at full depth
  // to double precision).
  int inside = 0, outside = 0;
  for (double x = pit.center.x() - 2.0137; x <= pit.center.x() + 2.0; x += 0.05) {
    for (double y = pit.center.y() - 2.0137; y <= pit.center.y() + 2.0; y += 0.05) {
      const double depth = PitDepth(pit, x, y);
      if (floor.contains(Eigen::Vector2d(x, y))) {
        ASSERT_DOUBLE_EQ(depth, pit.depth_m) << x << ", " << y;
        ++inside;
      } else {
        ASSERT_LT(depth, pit.depth_m) << x << ", " << y;
        ++outside;
      }
    }
  }
  EXPECT_GT(inside, 500);
  EXPECT_GT(outside, 500);
}

}  // namespace
}  // namespace excaview::sim
