// The pinhole model, and the variant wrapper: it must dispatch to exactly the concrete model.
#include <cmath>
#include <numbers>
#include <random>

#include <gtest/gtest.h>

#include "calib/calib_io.h"
#include "calib/camera_model.h"
#include "test_data.h"

namespace excaview::calib {
namespace {

using testing::TestData;

TEST(PinholeModelTest, FromFov) {
  const PinholeModel model = PinholeModel::FromFov(640, 480, 90.0);
  EXPECT_DOUBLE_EQ(model.fx, 320.0);
  EXPECT_DOUBLE_EQ(model.fy, 320.0);
  EXPECT_DOUBLE_EQ(model.cx, 320.0);
  EXPECT_DOUBLE_EQ(model.cy, 240.0);
  // The left and right borders are 45 degrees off the axis.
  const Eigen::Vector3d right = model.CamFromImg({640.0, 240.0});
  EXPECT_NEAR(std::atan2(right.x(), right.z()), std::numbers::pi / 4, 1e-12);
  // The corner is farthest: atan(hypot(320, 240) / 320).
  EXPECT_NEAR(model.MaxIncidenceRad(), std::atan(1.25), 1e-12);
  EXPECT_NEAR(model.MaxIncidenceRad(), std::acos(model.CamFromImg({0.0, 480.0}).z()), 1e-12);
}

TEST(PinholeModelTest, OffCentreMaxIncidenceUsesFarthestCorner) {
  PinholeModel model{.fx = 100.0, .fy = 200.0, .cx = 10.0, .cy = 300.0, .width = 50, .height = 400};
  // Farthest corner: (50, 0): normalised (0.4, -1.5).
  EXPECT_NEAR(model.MaxIncidenceRad(), std::atan(std::hypot(0.4, 1.5)), 1e-12);
}

TEST(PinholeModelTest, RoundTripOverImage) {
  const PinholeModel model = PinholeModel::FromFov(640, 480, 100.0);
  double max_error = 0.0;
  Eigen::Vector2d back;
  for (int v = 0; v <= 480; v += 4) {
    for (int u = 0; u <= 640; u += 4) {
      const Eigen::Vector2d pixel(u, v);
      const Eigen::Vector3d ray = model.CamFromImg(pixel);
      ASSERT_NEAR(ray.norm(), 1.0, 1e-12);
      ASSERT_TRUE(model.ImgFromCam(3.7 * ray, &back));
      max_error = std::max(max_error, (back - pixel).norm());
    }
  }
  EXPECT_LT(max_error, 1e-9);
  EXPECT_FALSE(model.ImgFromCam({0.1, 0.2, 0.0}, &back));
  EXPECT_FALSE(model.ImgFromCam({0.1, 0.2, -1.0}, &back));
}

// Same answers, bit for bit, through CameraModel as through the concrete model.
template <typename Model>
void ExpectSameAsConcrete(const Model& concrete, std::string_view name) {
  const CameraModel model = concrete;
  EXPECT_EQ(model.ModelName(), name);
  EXPECT_EQ(model.width(), concrete.width);
  EXPECT_EQ(model.height(), concrete.height);
  EXPECT_EQ(model.MaxIncidenceRad(), concrete.MaxIncidenceRad());
  EXPECT_TRUE(std::holds_alternative<Model>(model.variant()));
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  int projected = 0;
  for (int i = 0; i < 500; ++i) {
    const Eigen::Vector2d pixel(unit(rng) * concrete.width, unit(rng) * concrete.height);
    const Eigen::Vector3d ray = model.CamFromImg(pixel);
    EXPECT_EQ(ray, concrete.CamFromImg(pixel));
    const Eigen::Vector3d point(unit(rng) - 0.5, unit(rng) - 0.5, unit(rng) - 0.2);
    Eigen::Vector2d via_variant(-1.0, -1.0), via_concrete(-1.0, -1.0);
    const bool ok = model.ImgFromCam(point, &via_variant);
    ASSERT_EQ(ok, concrete.ImgFromCam(point, &via_concrete));
    if (ok) {
      ++projected;
      EXPECT_EQ(via_variant, via_concrete);
    }
  }
  EXPECT_GT(projected, 100);
  // Visit hands over the concrete model itself.
  EXPECT_TRUE(model.Visit([](const auto& m) { return std::is_same_v<std::decay_t<decltype(m)>, Model>; }));
}

TEST(CameraModelTest, DispatchesToPinhole) {
  ExpectSameAsConcrete(PinholeModel::FromFov(800, 600, 70.0), "pinhole");
}

TEST(CameraModelTest, DispatchesToOCam) {
  absl::StatusOr<OCamModel> ocam = ReadOCamCalib(TestData("nxp_ocam_rig/calib_results_1.txt"));
  ASSERT_TRUE(ocam.ok()) << ocam.status();
  ExpectSameAsConcrete(*ocam, "ocam");
}

TEST(CameraModelTest, DispatchesToKannalaBrandt) {
  absl::StatusOr<KannalaBrandtModel> kb =
      ReadOpenCvFisheyeYaml(TestData("svs_real_4cam/yaml/left.yaml"));
  ASSERT_TRUE(kb.ok()) << kb.status();
  ExpectSameAsConcrete(*kb, "kannala_brandt");
}

TEST(CameraModelTest, InImageIsTheClosedRectangle) {
  const CameraModel model = PinholeModel::FromFov(64, 48, 60.0);
  EXPECT_TRUE(model.InImage({0.0, 0.0}));
  EXPECT_TRUE(model.InImage({64.0, 48.0}));
  EXPECT_FALSE(model.InImage({-1e-9, 10.0}));
  EXPECT_FALSE(model.InImage({10.0, 48.0 + 1e-9}));
}

}  // namespace
}  // namespace excaview::calib
