// The Kannala-Brandt model against cv::fisheye on the real svs_real_4cam calibrations.
#include <array>
#include <cmath>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include "calib/calib_io.h"
#include "calib/kannala_brandt_model.h"
#include "test_data.h"

namespace excaview::calib {
namespace {

using testing::TestData;

KannalaBrandtModel ReadOrDie(const char* name) {
  absl::StatusOr<KannalaBrandtModel> model =
      ReadOpenCvFisheyeYaml(TestData(std::string("svs_real_4cam/yaml/") + name));
  EXPECT_TRUE(model.ok()) << model.status();
  return model.ok() ? *model : KannalaBrandtModel{};
}

class KannalaBrandtYamlTest : public ::testing::TestWithParam<const char*> {};

// The numbers in each file's camera_matrix and dist_coeffs; cx and cy as the file has them
// (OpenCV's first pixel centre at 0).
struct YamlNumbers {
  const char* file;
  double fx, fy, cx, cy;
  std::array<double, 4> k;
};
constexpr YamlNumbers kYamlNumbers[] = {
    {"front.yaml", 3.0245305983229298e+02, 3.2074618594392325e+02, 4.9664001463163459e+02, 3.3119980984361649e+02,
     {-4.3735601598704078e-02, 2.1692522970939803e-02, -2.6388839028513571e-02, 8.4123126605702321e-03}},
    {"back.yaml", 3.0434907840374234e+02, 3.2477726176795460e+02, 4.8133979392511606e+02, 3.1646476882040702e+02,
     {-4.1568299226312187e-02, 3.1480645089822291e-03, -2.3982702848139551e-03, 2.3821781880039081e-05}},
    {"left.yaml", 3.0334009006384287e+02, 3.2229678244636966e+02, 4.8649280066241465e+02, 3.2388095214561167e+02,
     {-3.5510560636666778e-02, -1.9848228876245811e-02, 2.6080053057044101e-02, -9.7183762742328750e-03}},
    {"right.yaml", 3.0290778983957682e+02, 3.2250139109237318e+02, 4.5799765697290070e+02, 3.1001321001054703e+02,
     {-4.1177772399310822e-02, 4.6179881138489094e-03, -4.4499171471619296e-03, 8.2316738506075550e-04}},
};

// The field of view derived from these numbers is FieldOfViewStaysInsideImage's subject.
TEST_P(KannalaBrandtYamlTest, ReadsTheFile) {
  const YamlNumbers* expected = nullptr;
  for (const YamlNumbers& n : kYamlNumbers) {
    if (std::string(n.file) == GetParam()) expected = &n;
  }
  ASSERT_NE(expected, nullptr) << GetParam();
  const KannalaBrandtModel model = ReadOrDie(GetParam());
  EXPECT_EQ(model.width, 960);
  EXPECT_EQ(model.height, 640);
  EXPECT_EQ(model.fx, expected->fx);
  EXPECT_EQ(model.fy, expected->fy);
  // The project puts the first pixel's centre at 0.5.
  EXPECT_EQ(model.cx, expected->cx + 0.5);
  EXPECT_EQ(model.cy, expected->cy + 0.5);
  for (int i = 0; i < 4; ++i) EXPECT_EQ(model.k[i], expected->k[i]) << "k" << i + 1;
}

TEST_P(KannalaBrandtYamlTest, AgreesWithOpenCvFisheye) {
  const KannalaBrandtModel model = ReadOrDie(GetParam());
  // cv::fisheye images every z > 0; compare the formulas over that whole half-space.
  KannalaBrandtModel half_space = model;
  half_space.max_incidence_rad = std::numbers::pi / 2;
  std::mt19937 rng(20240611);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::vector<cv::Point3d> points;
  while (points.size() < 2000) {
    const cv::Point3d p(unit(rng), unit(rng), unit(rng));
    if (p.z > 1e-3) points.push_back(p * (0.5 + 10.0 * (unit(rng) + 1.0)));
  }
  // OpenCV's parameters straight from the file, not through our reader.
  cv::FileStorage storage(TestData(std::string("svs_real_4cam/yaml/") + GetParam()).string(),
                          cv::FileStorage::READ);
  cv::Mat camera, dist;
  storage["camera_matrix"] >> camera;
  storage["dist_coeffs"] >> dist;
  ASSERT_EQ(camera.size(), cv::Size(3, 3));
  ASSERT_EQ(dist.total(), 4u);
  std::vector<cv::Point2d> expected;
  cv::fisheye::projectPoints(points, expected, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), camera,
                             dist);
  double max_error = 0.0;
  for (size_t i = 0; i < points.size(); ++i) {
    Eigen::Vector2d pixel;
    ASSERT_TRUE(half_space.ImgFromCam({points[i].x, points[i].y, points[i].z}, &pixel));
    // OpenCV's first pixel centre is at 0, the project's at 0.5.
    const double error = std::hypot(pixel.x() - 0.5 - expected[i].x, pixel.y() - 0.5 - expected[i].y);
    max_error = std::max(max_error, error);
  }
  EXPECT_LT(max_error, 1e-6);
  RecordProperty("max_error_vs_opencv_px", testing::Measured(max_error));
}

// Where DistortTheta stops increasing, whatever the image size.
double MonotonicEnd(const KannalaBrandtModel& model) {
  KannalaBrandtModel boundless = model;
  boundless.cx = boundless.cy = 5e8;
  boundless.width = boundless.height = 1000000000;
  boundless.DeriveMaxIncidence();
  return boundless.max_incidence_rad;
}

TEST_P(KannalaBrandtYamlTest, PixelRayPixelOverWholeImage) {
  const KannalaBrandtModel model = ReadOrDie(GetParam());
  // Pixels beyond the derived field of view (image corners) must unproject exactly as well:
  // poses are derived from points clicked there. Only pixels beyond the image of DistortTheta's
  // first maximum (corners of back and left, whose calibrations turn at 109 and 87 degrees)
  // have no ray.
  KannalaBrandtModel unlimited = model;
  unlimited.max_incidence_rad = std::numbers::pi;
  const double monotonic_end = MonotonicEnd(model);
  ASSERT_GT(monotonic_end, model.max_incidence_rad);
  double max_error = 0.0;
  int in_view = 0;
  int beyond_model = 0;
  Eigen::Vector2d back;
  for (int v = 0; v < model.height; ++v) {
    for (int u = 0; u < model.width; ++u) {
      const Eigen::Vector2d pixel(u + 0.5, v + 0.5);
      const Eigen::Vector3d ray = model.CamFromImg(pixel);
      ASSERT_NEAR(ray.norm(), 1.0, 1e-12);
      const double theta = std::acos(ray.z());
      if (theta <= model.max_incidence_rad) {
        ++in_view;
        ASSERT_TRUE(model.ImgFromCam(ray, &back)) << pixel.transpose();
      } else {
        ASSERT_TRUE(unlimited.ImgFromCam(ray, &back)) << pixel.transpose();
        if (theta >= monotonic_end - 1e-9) {
          // No ray: the nearest the model has is the one at its maximum, inward of the pixel.
          ++beyond_model;
          EXPECT_NEAR(theta, monotonic_end, 1e-7);
          EXPECT_LT((back - Eigen::Vector2d(model.cx, model.cy)).norm(),
                    (pixel - Eigen::Vector2d(model.cx, model.cy)).norm());
          continue;
        }
      }
      max_error = std::max(max_error, (back - pixel).norm());
    }
  }
  EXPECT_LT(max_error, 1e-6);
  EXPECT_GT(in_view, model.width * model.height / 4);
  EXPECT_LT(beyond_model, model.width * model.height / 3);
  RecordProperty("max_round_trip_px", testing::Measured(max_error));
  RecordProperty("pixels_without_ray", std::to_string(beyond_model));
}

TEST_P(KannalaBrandtYamlTest, FieldOfViewStaysInsideImage) {
  const KannalaBrandtModel model = ReadOrDie(GetParam());
  Eigen::Vector2d pixel;
  for (double azimuth = 0.0; azimuth < 2.0 * std::numbers::pi; azimuth += 0.05) {
    const double t = model.max_incidence_rad;
    const Eigen::Vector3d inside(std::sin(t) * std::cos(azimuth), std::sin(t) * std::sin(azimuth),
                                 std::cos(t));
    ASSERT_TRUE(model.ImgFromCam(inside, &pixel));
    EXPECT_GE(pixel.x(), -1e-9);
    EXPECT_GE(pixel.y(), -1e-9);
    EXPECT_LE(pixel.x(), model.width + 1e-9);
    EXPECT_LE(pixel.y(), model.height + 1e-9);
    const double t_out = t + 1e-6;
    EXPECT_FALSE(model.ImgFromCam({std::sin(t_out) * std::cos(azimuth),
                                   std::sin(t_out) * std::sin(azimuth), std::cos(t_out)},
                                  &pixel));
  }
}

INSTANTIATE_TEST_SUITE_P(SvsReal4Cam, KannalaBrandtYamlTest,
                         ::testing::Values("front.yaml", "back.yaml", "left.yaml", "right.yaml"));

TEST(KannalaBrandtModelTest, UnprojectsNearTheAxisAndBeyondNinetyDegrees) {
  KannalaBrandtModel model;
  model.fx = 300.0;
  model.fy = 310.0;
  model.cx = 480.0;
  model.cy = 320.0;
  model.k = {0.02, -0.004, 0.0005, -0.00002};
  model.width = 960;
  model.height = 640;
  model.max_incidence_rad = 100.0 * std::numbers::pi / 180.0;
  // On the axis, and a hair off it: no 0/0.
  EXPECT_EQ(model.CamFromImg({480.0, 320.0}), Eigen::Vector3d::UnitZ());
  const Eigen::Vector3d near_axis = model.CamFromImg({480.0 + 1e-9, 320.0});
  EXPECT_NEAR(near_axis.x(), ((480.0 + 1e-9) - 480.0) / 300.0, 1e-24);
  EXPECT_NEAR(near_axis.z(), 1.0, 1e-15);
  // A lens wider than 180 degrees: rays behind the image plane still project and come back.
  const double t = 98.0 * std::numbers::pi / 180.0;
  const Eigen::Vector3d behind(std::sin(t) * 0.6, std::sin(t) * 0.8, std::cos(t));
  Eigen::Vector2d pixel;
  ASSERT_TRUE(model.ImgFromCam(behind, &pixel));
  EXPECT_NEAR((model.CamFromImg(pixel) - behind).norm(), 0.0, 1e-12);
  EXPECT_FALSE(model.ImgFromCam(-Eigen::Vector3d::UnitZ(), &pixel));
  EXPECT_FALSE(model.ImgFromCam(Eigen::Vector3d::Zero(), &pixel));
}

TEST(KannalaBrandtModelTest, FieldOfViewEndsWhereDistortionTurns) {
  KannalaBrandtModel model;
  model.fx = model.fy = 100.0;
  model.cx = model.cy = 5000.0;  // so large an image that only the turn limits
  model.width = model.height = 10000;
  model.k = {-0.1, 0.0, 0.0, 0.0};  // theta_d' = 1 - 0.3 theta^2 = 0 at theta = sqrt(1/0.3)
  model.DeriveMaxIncidence();
  EXPECT_NEAR(model.max_incidence_rad, std::sqrt(1.0 / 0.3), 1e-9);
  model.k = {0.0, 0.0, 0.0, 0.0};  // never turns: capped at pi
  model.DeriveMaxIncidence();
  EXPECT_DOUBLE_EQ(model.max_incidence_rad, std::numbers::pi);
  model.cx = 50.0;  // 50 px to the left border at 100 px/rad: theta_d = 0.5
  model.DeriveMaxIncidence();
  EXPECT_NEAR(model.max_incidence_rad, 0.5, 1e-9);
}

}  // namespace
}  // namespace excaview::calib
