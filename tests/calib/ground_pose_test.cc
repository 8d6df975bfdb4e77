// SolveCameraPose: a synthetic fisheye wider than 180 degrees over known ground points.
#include "calib/ground_pose.h"

#include <cmath>
#include <random>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "calib/kannala_brandt_model.h"
#include "calib/rigid.h"
#include "test_data.h"

namespace excaview::calib {
namespace {

using ::testing::HasSubstr;
using testing::Measured;

constexpr double kDeg = M_PI / 180.0;

// 1000 x 1000, 250 px per radian: the inscribed circle reaches 2 rad (115 deg); the field of
// view is set to 110 deg so that ground points behind the camera's foot are imaged.
KannalaBrandtModel WideFisheye() {
  KannalaBrandtModel m;
  m.fx = 250.0;
  m.fy = 252.0;
  m.cx = 501.3;
  m.cy = 498.2;
  m.k = {0.012, -0.003, 0.0004, -0.00002};
  m.width = 1000;
  m.height = 1000;
  m.max_incidence_rad = 110.0 * kDeg;
  return m;
}

// A side camera 1.4 m up, looking out to the left and 50 degrees down (as on a car's mirror).
Eigen::Isometry3d TrueWorldFromCam() {
  return IsometryFromXyzRpy({0.35, 1.05, 1.4}, Eigen::Vector3d(-140.0, 3.0, 2.0) * kDeg);
}

struct Pairs {
  std::vector<Eigen::Vector3d> world;
  std::vector<Eigen::Vector2d> pixels;
  int beyond_90 = 0;
};

// Ground points on a 25 cm grid that the camera images, optionally a wall at x = 2.5 m.
Pairs MakePairs(const CameraModel& model, const Eigen::Isometry3d& world_from_cam, bool with_wall) {
  Pairs pairs;
  const Eigen::Isometry3d cam_from_world = world_from_cam.inverse();
  auto add = [&](const Eigen::Vector3d& x) {
    const Eigen::Vector3d p = cam_from_world * x;
    Eigen::Vector2d pixel;
    if (!model.ImgFromCam(p, &pixel) || !model.InImage(pixel)) return;
    pairs.world.push_back(x);
    pairs.pixels.push_back(pixel);
    if (p.z() < 0.0) ++pairs.beyond_90;
  };
  for (double x = -4.0; x <= 4.0; x += 0.25)
    for (double y = -3.0; y <= 6.0; y += 0.25) add({x, y, 0.0});
  if (with_wall) {
    for (double y = 0.0; y <= 4.0; y += 0.25)
      for (double z = 0.25; z <= 2.0; z += 0.25) add({2.5, y, z});
  }
  return pairs;
}

double RotationErrorDeg(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  return Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle() / kDeg;
}

TEST(GroundPoseTest, ExactGroundPointsIncludingBeyond90DegreesGiveTheTruePose) {
  const CameraModel model = WideFisheye();
  const Pairs pairs = MakePairs(model, TrueWorldFromCam(), false);
  ASSERT_GT(pairs.world.size(), 200u);
  // The test is about bearings a pinhole undistortion cannot hold.
  ASSERT_GT(pairs.beyond_90, 20);
  auto result = SolveCameraPose(model, pairs.world, pairs.pixels);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_LT(RotationErrorDeg(result->world_from_cam, TrueWorldFromCam()), 0.01);
  EXPECT_LT((result->world_from_cam.translation() - TrueWorldFromCam().translation()).norm(), 1e-3);
  EXPECT_LT(result->rms_px, 1e-6);
  EXPECT_LT(result->max_deg, 1e-6);
  EXPECT_EQ(result->points, static_cast<int>(pairs.world.size()));
  EXPECT_EQ(result->residuals_px.size(), pairs.world.size());
}

TEST(GroundPoseTest, PointsOffThePlaneUseTheGeneralStart) {
  const CameraModel model = WideFisheye();
  const Pairs pairs = MakePairs(model, TrueWorldFromCam(), true);
  auto result = SolveCameraPose(model, pairs.world, pairs.pixels);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_LT(RotationErrorDeg(result->world_from_cam, TrueWorldFromCam()), 0.01);
  EXPECT_LT((result->world_from_cam.translation() - TrueWorldFromCam().translation()).norm(), 1e-3);
  EXPECT_LT(result->rms_px, 1e-6);
}

TEST(GroundPoseTest, HalfAPixelOfNoiseStaysWithinTolerance) {
  const CameraModel model = WideFisheye();
  Pairs pairs = MakePairs(model, TrueWorldFromCam(), false);
  // Few points, as clicked by hand: 12, spread over the image.
  Pairs few;
  for (size_t i = 0; i < pairs.world.size(); i += pairs.world.size() / 12) {
    few.world.push_back(pairs.world[i]);
    few.pixels.push_back(pairs.pixels[i]);
  }
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0.0, 0.5);
  for (auto& p : few.pixels) p += Eigen::Vector2d(noise(rng), noise(rng));
  for (Eigen::Vector2d& p : few.pixels) p = p.cwiseMax(0.0).cwiseMin(1000.0);
  auto result = SolveCameraPose(model, few.world, few.pixels);
  ASSERT_TRUE(result.ok()) << result.status();
  const double rotation = RotationErrorDeg(result->world_from_cam, TrueWorldFromCam());
  const double translation = (result->world_from_cam.translation() - TrueWorldFromCam().translation()).norm();
  ::testing::Test::RecordProperty("rotation_error_deg", Measured(rotation));
  ::testing::Test::RecordProperty("translation_error_m", Measured(translation));
  EXPECT_LT(rotation, 0.3);
  EXPECT_LT(translation, 0.03);
  // The residual is the noise, not a wrong pose: sigma sqrt(2) shrunk by the 6 fitted values.
  EXPECT_GT(result->rms_px, 0.3);
  EXPECT_LT(result->rms_px, 0.9);
}

TEST(GroundPoseTest, AWrongPairShowsInTheResidualOfThatPair) {
  const CameraModel model = WideFisheye();
  Pairs pairs = MakePairs(model, TrueWorldFromCam(), false);
  pairs.pixels[17] += Eigen::Vector2d(30.0, -20.0);
  auto result = SolveCameraPose(model, pairs.world, pairs.pixels);
  ASSERT_TRUE(result.ok()) << result.status();
  const auto worst = std::max_element(result->residuals_px.begin(), result->residuals_px.end());
  EXPECT_EQ(worst - result->residuals_px.begin(), 17);
  EXPECT_GT(*worst, 20.0);
}

TEST(GroundPoseTest, DegenerateInputIsAClearError) {
  const CameraModel model = WideFisheye();
  const Pairs pairs = MakePairs(model, TrueWorldFromCam(), false);
  const std::vector<Eigen::Vector3d> three_world(pairs.world.begin(), pairs.world.begin() + 3);
  const std::vector<Eigen::Vector2d> three_pixels(pairs.pixels.begin(), pairs.pixels.begin() + 3);
  auto too_few = SolveCameraPose(model, three_world, three_pixels);
  ASSERT_FALSE(too_few.ok());
  EXPECT_THAT(too_few.status().message(), HasSubstr("at least 4 point pairs, got 3"));

  // Every point on the line y = 2 (x varies): a rotation about it is invisible.
  Pairs line;
  const Eigen::Isometry3d cam_from_world = TrueWorldFromCam().inverse();
  for (double x = -2.0; x <= 2.0; x += 0.2) {
    Eigen::Vector2d pixel;
    if (model.ImgFromCam(cam_from_world * Eigen::Vector3d(x, 2.0, 0.0), &pixel)) {
      line.world.push_back({x, 2.0, 0.0});
      line.pixels.push_back(pixel);
    }
  }
  ASSERT_GE(line.world.size(), 6u);
  auto collinear = SolveCameraPose(model, line.world, line.pixels);
  ASSERT_FALSE(collinear.ok());
  EXPECT_EQ(collinear.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(collinear.status().message(), HasSubstr("lie on one line"));

  std::vector<Eigen::Vector3d> same(6, Eigen::Vector3d(1, 2, 0));
  auto coincident = SolveCameraPose(model, same, std::vector<Eigen::Vector2d>(pairs.pixels.begin(), pairs.pixels.begin() + 6));
  ASSERT_FALSE(coincident.ok());
  EXPECT_THAT(coincident.status().message(), HasSubstr("at one place"));

  std::vector<Eigen::Vector2d> outside = pairs.pixels;
  outside[4] = {1000.5, 10.0};
  auto off_image = SolveCameraPose(model, pairs.world, outside);
  ASSERT_FALSE(off_image.ok());
  EXPECT_THAT(off_image.status().message(), HasSubstr("pair 5: pixel (1000.5, 10) is outside the 1000x1000 image"));

  std::vector<Eigen::Vector3d> nan_world = pairs.world;
  nan_world[2].z() = std::nan("");
  EXPECT_FALSE(SolveCameraPose(model, nan_world, pairs.pixels).ok());
}

}  // namespace
}  // namespace excaview::calib
