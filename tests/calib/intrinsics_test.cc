// Fisheye intrinsics on synthetic checkerboard corners (exact, with an outlier view), the rules
// that refuse too few views, the board checks, and the YAML writer read back by the project's
// reader. The rendered-image run is tests/sim/intrinsics_test.cc.
#include "calib/intrinsics.h"

#include <cmath>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "calib/calib_io.h"
#include "test_data.h"

namespace excaview::calib {
namespace {

KannalaBrandtModel Lens() {
  KannalaBrandtModel m;
  m.fx = 300.0;
  m.fy = 302.0;
  m.cx = 401.2;
  m.cy = 396.7;
  m.k = {-0.03, 0.012, -0.01, 0.002};
  m.width = 800;
  m.height = 800;
  m.DeriveMaxIncidence();
  return m;
}

const CheckerboardSpec kBoard{8, 5, 0.04};

// `count` views of the board centred up to 55 degrees off the axis at 0.3 - 0.5 m, tilted by up
// to 35 degrees about a random axis; the corners as the lens images them.
std::vector<IntrinsicsView> ExactViews(int count) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const KannalaBrandtModel lens = Lens();
  const std::vector<Eigen::Vector3d> object = CheckerboardObjectPoints(kBoard);
  const Eigen::Vector3d centre(0.5 * (kBoard.inner_cols - 1) * kBoard.square_m,
                               0.5 * (kBoard.inner_rows - 1) * kBoard.square_m, 0.0);
  std::vector<IntrinsicsView> views;
  while (static_cast<int>(views.size()) < count) {
    const double off_axis = 55.0 * M_PI / 180.0 * std::sqrt(unit(rng)), azimuth = 2.0 * M_PI * unit(rng);
    const Eigen::Vector3d direction(std::sin(off_axis) * std::cos(azimuth), std::sin(off_axis) * std::sin(azimuth),
                                    std::cos(off_axis));
    const Eigen::Vector3d axis = Eigen::Vector3d(unit(rng) - 0.5, unit(rng) - 0.5, 0.2 * (unit(rng) - 0.5)).normalized();
    const Eigen::Matrix3d r = Eigen::AngleAxisd(35.0 * M_PI / 180.0 * unit(rng), axis).toRotationMatrix();
    const Eigen::Isometry3d cam_from_board =
        Eigen::Translation3d((0.3 + 0.2 * unit(rng)) * direction - r * centre) * Eigen::Isometry3d(r);
    IntrinsicsView view;
    view.name = "view" + std::to_string(views.size());
    bool inside = true;
    for (const Eigen::Vector3d& p : object) {
      Eigen::Vector2d pixel;
      inside = inside && lens.ImgFromCam(cam_from_board * p, &pixel) && pixel.x() > 0 && pixel.y() > 0 &&
               pixel.x() < lens.width && pixel.y() < lens.height;
      view.corners.push_back(pixel);
    }
    if (inside) views.push_back(view);
  }
  return views;
}

TEST(Intrinsics, ExactCornersGiveTheTrueLens) {
  auto result = CalibrateFisheyeIntrinsics(kBoard, 800, 800, ExactViews(10));
  ASSERT_TRUE(result.ok()) << result.status();
  const KannalaBrandtModel truth = Lens();
  const KannalaBrandtModel& m = result->model;
  EXPECT_NEAR(m.fx, truth.fx, 1e-4);
  EXPECT_NEAR(m.fy, truth.fy, 1e-4);
  EXPECT_NEAR(m.cx, truth.cx, 1e-4);
  EXPECT_NEAR(m.cy, truth.cy, 1e-4);
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(m.k[i], truth.k[i], 1e-5) << "k" << i + 1;
  EXPECT_LT(result->rms_px, 1e-4);
  EXPECT_EQ(result->views_used, 10);
  EXPECT_EQ(result->corners, 400);
  EXPECT_EQ(result->rounds, 1);
  RecordProperty("fx_error_px", testing::Measured(std::abs(m.fx - truth.fx)));
  RecordProperty("rms_px", testing::Measured(result->rms_px));
}

TEST(Intrinsics, AViewWhoseCornersDoNotFitIsRejected) {
  std::vector<IntrinsicsView> views = ExactViews(8);
  // One row of one view moved by 6 px: a corner detection gone wrong.
  for (int c = 0; c < kBoard.inner_cols; ++c) views[3].corners[c].x() += 6.0;
  auto result = CalibrateFisheyeIntrinsics(kBoard, 800, 800, views);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_FALSE(result->views[3].used);
  EXPECT_EQ(result->views[3].rejected_in_round, 1);
  EXPECT_GT(result->views[3].rms_px, 1.0);
  EXPECT_TRUE(result->views[3].skipped.starts_with("outlier: rms ")) << result->views[3].skipped;
  EXPECT_EQ(result->views_used, 7);
  EXPECT_EQ(result->rounds, 2);
  EXPECT_LT(result->rms_px, 1e-3);
  EXPECT_NEAR(result->model.fx, Lens().fx, 1e-3);
}

TEST(Intrinsics, TooFewViewsIsAnErrorNamingTheSkippedOnes) {
  std::vector<IntrinsicsView> views = ExactViews(4);
  views.push_back({"blurred.png", {}});
  auto result = CalibrateFisheyeIntrinsics(kBoard, 800, 800, views);
  ASSERT_FALSE(result.ok());
  EXPECT_EQ(result.status().message(),
            "only 4 of the 5 views are usable, at least 5 are needed (blurred.png: no 8x5 checkerboard found)");
}

TEST(Intrinsics, RejectingOutliersBelowTheMinimumIsAnError) {
  std::vector<IntrinsicsView> views = ExactViews(5);
  for (int c = 0; c < kBoard.inner_cols; ++c) views[1].corners[c].y() += 6.0;
  auto result = CalibrateFisheyeIntrinsics(kBoard, 800, 800, views);
  ASSERT_FALSE(result.ok());
  EXPECT_EQ(result.status().message().find("rejecting the 1 views that fit worse than "), 0u) << result.status();
  EXPECT_NE(result.status().message().find("(view1: rms "), std::string::npos) << result.status();
  EXPECT_NE(result.status().message().find("would leave 4 views, at least 5 are needed"), std::string::npos)
      << result.status();
}

TEST(Intrinsics, BoardAndCornerCountsAreChecked) {
  EXPECT_EQ(ValidateCheckerboard({7, 7, 0.05}).message().substr(0, 60),
            "a square checkerboard (7x7 inner corners) can be found turne");
  EXPECT_EQ(ValidateCheckerboard({1, 6, 0.05}).message(), "a checkerboard needs at least 3x2 inner corners, got 1x6");
  EXPECT_EQ(ValidateCheckerboard({9, 6, 0.0}).message(), "the square side must be a positive number of metres, got 0");
  EXPECT_TRUE(ValidateCheckerboard({9, 6, 0.05}).ok());
  std::vector<IntrinsicsView> views = ExactViews(6);
  views[2].corners.pop_back();
  auto result = CalibrateFisheyeIntrinsics(kBoard, 800, 800, views);
  ASSERT_FALSE(result.ok());
  EXPECT_EQ(result.status().message(), "view2: 39 corners, the 8x5 board has 40");
}

TEST(Intrinsics, DetectionNeedsAn8BitImageAndFindsNothingOnABlankOne) {
  EXPECT_FALSE(DetectCheckerboard(cv::Mat(100, 100, CV_32FC1, cv::Scalar(0.5)), kBoard).ok());
  auto none = DetectCheckerboard(cv::Mat(200, 300, CV_8UC3, cv::Scalar(128, 128, 128)), kBoard);
  ASSERT_TRUE(none.ok()) << none.status();
  EXPECT_TRUE(none->empty());
}

TEST(Intrinsics, WrittenYamlReadsBackAsTheSameModel) {
  const std::filesystem::path dir = testing::ScratchDir();
  const KannalaBrandtModel lens = Lens();
  ASSERT_TRUE(WriteOpenCvFisheyeYaml(lens, dir / "lens.yaml").ok());
  auto read = ReadOpenCvFisheyeYaml(dir / "lens.yaml");
  ASSERT_TRUE(read.ok()) << read.status();
  EXPECT_EQ(read->fx, lens.fx);
  EXPECT_EQ(read->fy, lens.fy);
  EXPECT_DOUBLE_EQ(read->cx, lens.cx);  // - 0.5 on writing, + 0.5 on reading
  EXPECT_DOUBLE_EQ(read->cy, lens.cy);
  EXPECT_EQ(read->k, lens.k);
  EXPECT_EQ(read->width, 800);
  EXPECT_EQ(read->height, 800);
  EXPECT_DOUBLE_EQ(read->max_incidence_rad, lens.max_incidence_rad);
  EXPECT_NE(testing::ReadText(dir / "lens.yaml").find("dist_coeffs: !!opencv-matrix"), std::string::npos);

  const absl::Status to_folder = WriteOpenCvFisheyeYaml(lens, dir);
  EXPECT_EQ(to_folder.code(), absl::StatusCode::kPermissionDenied);
  EXPECT_EQ(to_folder.message(), "cannot write '" + dir.string() + "': it is a directory");
  EXPECT_EQ(WriteOpenCvFisheyeYaml(lens, dir / "missing" / "lens.yaml").code(), absl::StatusCode::kPermissionDenied);
  EXPECT_EQ(WriteOpenCvFisheyeYaml(KannalaBrandtModel{}, dir / "empty.yaml").code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace excaview::calib
