// The OCam model against the toolbox's own cam2world output, and pixel -> ray -> pixel over the
// whole field of view of every real and synthetic OCam camera.
#include <cmath>
#include <numbers>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "calib/calib_io.h"
#include "calib/ocam_model.h"
#include "test_data.h"

namespace excaview::calib {
namespace {

using testing::ReadText;
using testing::TestData;

constexpr double kDeg = std::numbers::pi / 180.0;

struct ReferenceRay {
  double row, col;  // toolbox pixel
  Eigen::Vector3d ray_toolbox;
};

std::vector<ReferenceRay> ReadReference(const std::string& relative) {
  std::vector<ReferenceRay> rays;
  std::istringstream lines(ReadText(TestData(relative)));
  std::string line;
  while (std::getline(lines, line)) {
    if (line.empty() || line[0] == '#' || line[0] == 'r') continue;  // comments, header
    ReferenceRay r;
    char comma;
    std::istringstream fields(line);
    fields >> r.row >> comma >> r.col >> comma >> r.ray_toolbox.x() >> comma >>
        r.ray_toolbox.y() >> comma >> r.ray_toolbox.z();
    EXPECT_FALSE(fields.fail()) << line;
    rays.push_back(r);
  }
  return rays;
}

OCamModel ReadOrDie(const std::string& relative) {
  absl::StatusOr<OCamModel> model = ReadOCamCalib(TestData(relative));
  EXPECT_TRUE(model.ok()) << model.status();
  return model.ok() ? *model : OCamModel{};
}

struct ReferenceCase {
  const char* calib;
  const char* reference;
};

void PrintTo(const ReferenceCase& c, std::ostream* os) { *os << c.calib; }

class OCamReferenceTest : public ::testing::TestWithParam<ReferenceCase> {};

TEST_P(OCamReferenceTest, MatchesToolboxCam2World) {
  const OCamModel model = ReadOrDie(GetParam().calib);
  // The reference grid reaches the image corners, beyond the derived field of view; the
  // formulas are checked there too with the limit lifted.
  OCamModel unlimited = model;
  unlimited.max_incidence_rad = std::numbers::pi;
  const std::vector<ReferenceRay> reference = ReadReference(GetParam().reference);
  ASSERT_EQ(reference.size(), 256u);
  double max_ray_error = 0.0;
  double max_pixel_error = 0.0;
  int in_view = 0;
  for (const ReferenceRay& r : reference) {
    const Eigen::Vector2d pixel(r.col + 0.5, r.row + 0.5);
    const Eigen::Vector3d expected(r.ray_toolbox.y(), r.ray_toolbox.x(), -r.ray_toolbox.z());
    const Eigen::Vector3d ray = model.CamFromImg(pixel);
    max_ray_error = std::max(max_ray_error, (ray - expected).cwiseAbs().maxCoeff());
    EXPECT_NEAR((ray - expected).norm(), 0.0, 1e-9) << "pixel " << pixel.transpose();

    Eigen::Vector2d back;
    ASSERT_TRUE(unlimited.ImgFromCam(expected, &back));
    max_pixel_error = std::max(max_pixel_error, (back - pixel).norm());
    EXPECT_LT((back - pixel).norm(), 0.01) << "pixel " << pixel.transpose();
    // Within the derived field of view the limited model must accept the ray as well.
    if (std::acos(ray.z()) <= model.max_incidence_rad) {
      ++in_view;
      EXPECT_TRUE(model.ImgFromCam(expected, &back));
    }
  }
  EXPECT_GT(in_view, 50);
  RecordProperty("max_ray_error", testing::Measured(max_ray_error));
  RecordProperty("max_pixel_error", testing::Measured(max_pixel_error));
}

INSTANTIATE_TEST_SUITE_P(
    Toolbox, OCamReferenceTest,
    ::testing::Values(
        ReferenceCase{"ocamcalib_sample/calib_results_fisheye.txt",
                      "ocamcalib_sample/reference_cam2world.csv"},
        ReferenceCase{"nxp_ocam_rig/calib_results_1.txt", "nxp_ocam_rig/reference_cam2world_1.csv"}));

// Every pixel centre whose ray is within the field of view goes back to itself. Returns the
// largest error and counts the pixels checked.
double MaxRoundTripError(const OCamModel& model, int* checked) {
  double max_error = 0.0;
  *checked = 0;
  Eigen::Vector2d back;
  for (int v = 0; v < model.height; ++v) {
    for (int u = 0; u < model.width; ++u) {
      const Eigen::Vector2d pixel(u + 0.5, v + 0.5);
      const Eigen::Vector3d ray = model.CamFromImg(pixel);
      if (std::acos(std::clamp(ray.z(), -1.0, 1.0)) > model.max_incidence_rad) continue;
      ++*checked;
      if (!model.ImgFromCam(ray, &back)) {
        ADD_FAILURE() << "in-view ray rejected at pixel " << pixel.transpose();
        return INFINITY;
      }
      max_error = std::max(max_error, (back - pixel).norm());
    }
  }
  return max_error;
}

class OCamFileRoundTripTest : public ::testing::TestWithParam<const char*> {};

TEST_P(OCamFileRoundTripTest, PixelRayPixelOverFieldOfView) {
  const OCamModel model = ReadOrDie(GetParam());
  ASSERT_GT(model.max_incidence_rad, 30.0 * kDeg);
  int checked = 0;
  const double max_error = MaxRoundTripError(model, &checked);
  EXPECT_LT(max_error, 0.05);
  // The field of view is the circle inscribed in the image: about pi/4 of a square's pixels.
  const double room = std::min({model.xc + 0.5, model.height - model.xc - 0.5, model.yc + 0.5,
                                model.width - model.yc - 0.5});
  EXPECT_NEAR(checked / (std::numbers::pi * room * room), 1.0, 0.02);
  RecordProperty("max_round_trip_px", testing::Measured(max_error));
}

TEST_P(OCamFileRoundTripTest, RejectsRaysBeyondFieldOfView) {
  const OCamModel model = ReadOrDie(GetParam());
  Eigen::Vector2d pixel;
  for (double azimuth = 0.0; azimuth < 2.0 * std::numbers::pi; azimuth += 0.1) {
    for (double delta : {-1e-6, 1e-6}) {
      const double t = model.max_incidence_rad + delta;
      const Eigen::Vector3d ray(std::sin(t) * std::cos(azimuth), std::sin(t) * std::sin(azimuth),
                                std::cos(t));
      EXPECT_EQ(model.ImgFromCam(ray, &pixel), delta < 0.0) << azimuth;
      if (delta < 0.0) {
        // Inside: the pixel must be inside the image, that is the point of the limit.
        EXPECT_GE(pixel.x(), 0.0);
        EXPECT_GE(pixel.y(), 0.0);
        EXPECT_LE(pixel.x(), model.width);
        EXPECT_LE(pixel.y(), model.height);
      }
    }
  }
}

INSTANTIATE_TEST_SUITE_P(RealFiles, OCamFileRoundTripTest,
                         ::testing::Values("ocamcalib_sample/calib_results_fisheye.txt",
                                           "nxp_ocam_rig/calib_results_1.txt",
                                           "nxp_ocam_rig/calib_results_2.txt",
                                           "nxp_ocam_rig/calib_results_3.txt",
                                           "nxp_ocam_rig/calib_results_4.txt"));

TEST(OCamModelTest, ToolboxPixelAndAxisConventions) {
  const OCamModel model = ReadOrDie("ocamcalib_sample/calib_results_fisheye.txt");
  // The toolbox's centre (row xc, column yc) is the project's pixel (yc + 0.5, xc + 0.5).
  const Eigen::Vector3d axis = model.CamFromImg({model.yc + 0.5, model.xc + 0.5});
  EXPECT_NEAR((axis - Eigen::Vector3d::UnitZ()).norm(), 0.0, 1e-12);
  // Right of the centre is +x, below is +y (c = 1, d = e = 0 in this file).
  const Eigen::Vector3d right = model.CamFromImg({model.yc + 100.5, model.xc + 0.5});
  EXPECT_GT(right.x(), 0.1);
  EXPECT_NEAR(right.y(), 0.0, 1e-15);
  const Eigen::Vector3d below = model.CamFromImg({model.yc + 0.5, model.xc + 100.5});
  EXPECT_GT(below.y(), 0.1);
  EXPECT_NEAR(below.x(), 0.0, 1e-15);
  Eigen::Vector2d pixel;
  EXPECT_FALSE(model.ImgFromCam(Eigen::Vector3d::Zero(), &pixel));
  EXPECT_FALSE(model.ImgFromCam(-Eigen::Vector3d::UnitZ(), &pixel));
}

// --- MakeEquidistantOCam -----------------------------------------------------------------------

struct EquidistantCase {
  int size;
  double radius;
};

void PrintTo(const EquidistantCase& c, std::ostream* os) {
  *os << c.size << "x" << c.size << ", radius " << c.radius;
}

class EquidistantOCamTest : public ::testing::TestWithParam<EquidistantCase> {};

TEST_P(EquidistantOCamTest, HasTheRequestedFieldOfView) {
  const auto [size, radius] = GetParam();
  const OCamModel model = MakeEquidistantOCam(size, size, 185.0, radius);
  EXPECT_EQ(model.width, size);
  EXPECT_EQ(model.height, size);
  EXPECT_DOUBLE_EQ(model.max_incidence_rad, 92.5 * kDeg);
  EXPECT_DOUBLE_EQ(model.xc, size / 2 - 0.5);
  EXPECT_DOUBLE_EQ(model.yc, size / 2 - 0.5);
  EXPECT_EQ(model.pol[1], 0.0);  // the toolbox's a1 = 0
  EXPECT_LT(model.pol[0], 0.0);
}

TEST_P(EquidistantOCamTest, IsEquidistant) {
  const auto [size, radius] = GetParam();
  const OCamModel model = MakeEquidistantOCam(size, size, 185.0, radius);
  const double px_per_rad = radius / (92.5 * kDeg);
  const Eigen::Vector2d centre(size / 2.0, size / 2.0);
  double max_error = 0.0;
  // Along several azimuths, through the public interface: incidence * k must equal the radius.
  for (double azimuth = 0.0; azimuth < 2.0 * std::numbers::pi; azimuth += 0.7) {
    const Eigen::Vector2d direction(std::cos(azimuth), std::sin(azimuth));
    for (double rho = 0.0; rho <= radius; rho += 0.5) {
      const Eigen::Vector3d ray = model.CamFromImg(centre + rho * direction);
      const double incidence = std::atan2(ray.head<2>().norm(), ray.z());
      max_error = std::max(max_error, std::abs(incidence * px_per_rad - rho));
    }
  }
  EXPECT_LT(max_error, 0.05);
  // The rim of the circle is the field-of-view edge.
  Eigen::Vector2d rim;
  const double t = 92.5 * kDeg;
  ASSERT_TRUE(model.ImgFromCam({std::sin(t), 0.0, std::cos(t)}, &rim));
  EXPECT_NEAR((rim - centre).norm(), radius, 0.05);
  RecordProperty("max_equidistance_error_px", testing::Measured(max_error));
}

TEST_P(EquidistantOCamTest, PixelRayPixelOverFieldOfView) {
  const auto [size, radius] = GetParam();
  const OCamModel model = MakeEquidistantOCam(size, size, 185.0, radius);
  int checked = 0;
  const double max_error = MaxRoundTripError(model, &checked);
  // What MakeEquidistantOCam promises, as the toolbox's findinvpoly does.
  EXPECT_LT(max_error, 0.01);
  // Exactly the image circle is in view (and no stray corner where the polynomial turns back).
  EXPECT_NEAR(checked / (std::numbers::pi * radius * radius), 1.0, 0.01);
  RecordProperty("max_round_trip_px", testing::Measured(max_error));
}

TEST_P(EquidistantOCamTest, RoundTripsAfterAFileWithDerivedFieldOfView) {
  // A file does not carry max_incidence_rad: read back, the field of view becomes the inscribed
  // circle, and the model must still be consistent out there.
  const auto [size, radius] = GetParam();
  const std::filesystem::path path = testing::ScratchDir() / "equidistant.txt";
  ASSERT_TRUE(WriteOCamCalib(MakeEquidistantOCam(size, size, 185.0, radius), path).ok());
  absl::StatusOr<OCamModel> model = ReadOCamCalib(path);
  ASSERT_TRUE(model.ok()) << model.status();
  // Equidistant out there too, within 0.2 px: the direct polynomial was fitted only to the
  // image circle and is extrapolated beyond it.
  const double px_per_rad = radius / (92.5 * kDeg);
  EXPECT_NEAR(model->max_incidence_rad * px_per_rad, size / 2.0, 0.2);
  int checked = 0;
  EXPECT_LT(MaxRoundTripError(*model, &checked), 0.01);
  EXPECT_NEAR(checked / (std::numbers::pi * size * size / 4), 1.0, 0.01);
}

INSTANTIATE_TEST_SUITE_P(SimulatedCameras, EquidistantOCamTest,
                         ::testing::Values(EquidistantCase{2048, 1000.0},
                                           EquidistantCase{512, 250.0},
                                           // The simulator's choice: radius 0.49 * size.
                                           EquidistantCase{1024, 0.49 * 1024}));

}  // namespace
}  // namespace excaview::calib
