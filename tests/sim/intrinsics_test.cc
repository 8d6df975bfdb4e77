// excaview-calib intrinsics against a known lens: checkerboard photographs rendered through a
// Kannala-Brandt fisheye (sim/checkerboard_render.h) at 15 board poses that cover the image out
// beyond 80 degrees off the axis, plus a view of a board of another size and a view rendered
// through another lens; the calibration must find the lens, skip the one and reject the other.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "calib/calib_io.h"
#include "calib/intrinsics.h"
#include "sim/checkerboard_render.h"

namespace excaview::sim {
namespace {

constexpr double kDeg = M_PI / 180.0;

// A 1024 px fisheye, about 186 degrees across the inscribed circle; the distortion of a real
// calibration of a car's surround-view fisheye (tests/data/svs_real_4cam/yaml/front.yaml).
calib::KannalaBrandtModel TrueLens() {
  calib::KannalaBrandtModel m;
  m.fx = 330.0;
  m.fy = 331.5;
  m.cx = 514.3;
  m.cy = 509.6;
  m.k = {-0.043735601598704078, 0.021692522970939803, -0.026388839028513571, 0.0084123126605702321};
  m.width = 1024;
  m.height = 1024;
  m.DeriveMaxIncidence();
  return m;
}

const CheckerboardTarget kBoard{9, 6, 0.06, 1};
const calib::CheckerboardSpec kSpec{9, 6, 0.06};

struct Pose {
  double off_axis_deg, azimuth_deg, distance_m, tilt_deg, roll_deg;
  Eigen::Isometry3d CamFromBoard(const CheckerboardTarget& board) const {
    return CheckerboardPoseInView(board, off_axis_deg * kDeg, azimuth_deg * kDeg, distance_m, tilt_deg * kDeg,
                                  roll_deg * kDeg);
  }
};

// The centre, a ring at 35 degrees, a ring at 60 - 61 degrees whose far corners lie beyond 80
// degrees off the axis (the inscribed circle is at 92), some tilted by up to 40 degrees.
const Pose kPoses[] = {
    {0, 0, 0.7, 0, 0},       {12, 45, 0.55, 35, 10},  {35, 0, 0.6, 20, 0},    {35, 90, 0.6, 25, 20},
    {35, 180, 0.6, 20, -15}, {35, 270, 0.6, 30, 5},   {61, 45, 0.6, 25, 30},  {61, 135, 0.6, 25, -20},
    {61, 225, 0.6, 25, 10},  {61, 315, 0.6, 25, 0},   {60, 0, 0.65, 30, 0},   {60, 180, 0.65, 30, 90},
    {25, 200, 0.8, 40, 0},   {61, 90, 0.65, 30, 0},   {61, 270, 0.65, 30, 90},
};
constexpr int kGoodViews = static_cast<int>(std::size(kPoses));

// The bad views: a 7x5 board (not the 9x6 asked for), and the 9x6 board through a lens with 10 %
// more focal length, the centre 12 px off and k1 larger by 0.2, as if a photograph of another
// camera had slipped in.
calib::KannalaBrandtModel OtherLens() {
  calib::KannalaBrandtModel m = TrueLens();
  m.fx *= 1.1;
  m.cx += 12.0;
  m.k[0] += 0.2;
  return m;
}

class IntrinsicsSim : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const auto start = std::chrono::steady_clock::now();
    images_ = new std::vector<cv::Mat>;
    names_ = new std::vector<std::string>;
    for (int i = 0; i < kGoodViews; ++i) {
      names_->push_back("view" + std::to_string(i) + ".png");
      images_->push_back(RenderCheckerboard(TrueLens(), kBoard, kPoses[i].CamFromBoard(kBoard)));
    }
    const CheckerboardTarget other_board{7, 5, 0.06, 1};
    names_->push_back("other_board.png");
    images_->push_back(RenderCheckerboard(TrueLens(), other_board, Pose{30, 135, 0.6, 15, 0}.CamFromBoard(other_board)));
    names_->push_back("other_lens.png");
    images_->push_back(RenderCheckerboard(OtherLens(), kBoard, Pose{55, 300, 0.55, 15, 10}.CamFromBoard(kBoard)));
    std::printf("rendered %zu views of 1024 x 1024 in %.2f s\n", images_->size(),
                std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  }
  static void TearDownTestSuite() {
    delete images_;
    delete names_;
  }

  static std::vector<calib::IntrinsicsView> Detect() {
    std::vector<calib::IntrinsicsView> views;
    for (size_t i = 0; i < images_->size(); ++i) {
      auto corners = calib::DetectCheckerboard((*images_)[i], kSpec);
      EXPECT_TRUE(corners.ok()) << corners.status();
      views.push_back({(*names_)[i], corners.ok() ? *corners : std::vector<Eigen::Vector2d>{}});
    }
    return views;
  }

  static std::vector<cv::Mat>* images_;
  static std::vector<std::string>* names_;
};
std::vector<cv::Mat>* IntrinsicsSim::images_ = nullptr;
std::vector<std::string>* IntrinsicsSim::names_ = nullptr;

// The largest distance between the lens's projection of a ray and the recovered model's, over
// rays through a grid of pixels out to `max_incidence_rad` of the true lens.
double WorstReprojectionPx(const calib::KannalaBrandtModel& truth, const calib::KannalaBrandtModel& found,
                           double max_incidence_rad) {
  calib::KannalaBrandtModel wide = found;
  wide.max_incidence_rad = M_PI;
  double worst = 0.0;
  for (int v = 0; v <= truth.height; v += 8) {
    for (int u = 0; u <= truth.width; u += 8) {
      const Eigen::Vector3d ray = truth.CamFromImg({u + 0.0, v + 0.0});
      if (std::atan2(ray.head<2>().norm(), ray.z()) > max_incidence_rad) continue;
      Eigen::Vector2d pixel;
      if (!wide.ImgFromCam(ray, &pixel)) return INFINITY;
      worst = std::max(worst, (pixel - Eigen::Vector2d(u, v)).norm());
    }
  }
  return worst;
}

TEST_F(IntrinsicsSim, RenderedCornersLieWhereTheLensProjectsThem) {
  // The renderer and the detector together: every detected corner of every good view within
  // 0.15 px of the true lens's projection of the board corner (in either of the two orders a
  // 9x6 board can be found in).
  const std::vector<calib::IntrinsicsView> views = Detect();
  const std::vector<Eigen::Vector3d> corners = CheckerboardCornersOnBoard(kBoard);
  double worst = 0.0;
  for (int i = 0; i < kGoodViews; ++i) {
    ASSERT_EQ(views[i].corners.size(), corners.size()) << views[i].name;
    std::vector<Eigen::Vector2d> truth;
    for (const Eigen::Vector3d& p : corners) {
      Eigen::Vector2d pixel;
      ASSERT_TRUE(TrueLens().ImgFromCam(kPoses[i].CamFromBoard(kBoard) * p, &pixel));
      truth.push_back(pixel);
    }
    double forward = 0.0, backward = 0.0;
    for (size_t k = 0; k < truth.size(); ++k) {
      forward = std::max(forward, (views[i].corners[k] - truth[k]).norm());
      backward = std::max(backward, (views[i].corners[k] - truth[truth.size() - 1 - k]).norm());
    }
    worst = std::max(worst, std::min(forward, backward));
  }
  std::printf("detected corners: worst %.3f px from the true projection\n", worst);
  RecordProperty("worst_corner_px", std::to_string(worst));
  EXPECT_LT(worst, 0.15);
}

TEST_F(IntrinsicsSim, FindsTheLensSkipsTheOtherBoardAndRejectsTheOtherLens) {
  const auto start = std::chrono::steady_clock::now();
  const std::vector<calib::IntrinsicsView> views = Detect();
  auto result = calib::CalibrateFisheyeIntrinsics(kSpec, 1024, 1024, views);
  ASSERT_TRUE(result.ok()) << result.status();
  std::printf("detection and calibration: %.2f s\n",
              std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  const calib::KannalaBrandtModel truth = TrueLens();
  const calib::KannalaBrandtModel& m = result->model;
  const double fx_pct = 100.0 * std::abs(m.fx / truth.fx - 1.0), fy_pct = 100.0 * std::abs(m.fy / truth.fy - 1.0);
  const double cx_px = std::abs(m.cx - truth.cx), cy_px = std::abs(m.cy - truth.cy);
  // Out to the widest corner seen (85 degrees) and over the whole inscribed circle (93 degrees,
  // an extrapolation of the polynomial beyond the data).
  const double seen_px = WorstReprojectionPx(truth, m, 85.0 * kDeg);
  const double circle_px = WorstReprojectionPx(truth, m, truth.max_incidence_rad);
  std::printf("fx %.3f %%, fy %.3f %%, cx %.3f px, cy %.3f px; reprojection to 85 deg %.3f px, to %.1f deg %.3f px; "
              "rms %.3f px, %d calibrations\n",
              fx_pct, fy_pct, cx_px, cy_px, seen_px, truth.max_incidence_rad / kDeg, circle_px, result->rms_px,
              result->rounds);
  RecordProperty("fx_error_percent", std::to_string(fx_pct));
  RecordProperty("fy_error_percent", std::to_string(fy_pct));
  RecordProperty("cx_error_px", std::to_string(cx_px));
  RecordProperty("cy_error_px", std::to_string(cy_px));
  RecordProperty("reprojection_in_circle_px", std::to_string(circle_px));
  EXPECT_LT(fx_pct, 0.5);
  EXPECT_LT(fy_pct, 0.5);
  EXPECT_LT(cx_px, 1.0);
  EXPECT_LT(cy_px, 1.0);
  EXPECT_LT(seen_px, 0.2);
  EXPECT_LT(circle_px, 0.2);

  ASSERT_EQ(result->views.size(), views.size());
  EXPECT_EQ(result->views_used, kGoodViews);
  for (int i = 0; i < kGoodViews; ++i) {
    EXPECT_TRUE(result->views[i].used) << result->views[i].name << ": " << result->views[i].skipped;
    EXPECT_LT(result->views[i].rms_px, 0.15) << result->views[i].name;
  }
  const calib::IntrinsicsViewResult& other_board = result->views[kGoodViews];
  EXPECT_FALSE(other_board.used);
  EXPECT_EQ(other_board.skipped, "no 9x6 checkerboard found");
  const calib::IntrinsicsViewResult& other_lens = result->views[kGoodViews + 1];
  std::printf("other lens: rms %.2f px, %s\n", other_lens.rms_px, other_lens.skipped.c_str());
  RecordProperty("other_lens_rms_px", std::to_string(other_lens.rms_px));
  EXPECT_FALSE(other_lens.used);
  EXPECT_EQ(other_lens.rejected_in_round, 1);
  EXPECT_GT(other_lens.rms_px, 5.0);
  EXPECT_TRUE(other_lens.skipped.starts_with("outlier: rms ")) << other_lens.skipped;
  EXPECT_EQ(result->rounds, 2);
  const auto warned = [&](const std::string& text) {
    return std::any_of(result->warnings.begin(), result->warnings.end(),
                       [&](const std::string& w) { return w.find(text) != std::string::npos; });
  };
  EXPECT_TRUE(warned("other_board.png: no 9x6 checkerboard found, skipped"));
  EXPECT_TRUE(warned("other_lens.png: outlier: rms "));
}

TEST_F(IntrinsicsSim, ProgramWritesAFileThatReadsBackAsTheLens) {
  // excaview-calib intrinsics end to end on the images written to disk (a folder), its YAML read
  // by the reader the rigs use.
  const std::filesystem::path dir = std::filesystem::path(::testing::TempDir()) / "excaview_intrinsics_sim";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir / "images");
  for (size_t i = 0; i < images_->size(); ++i) ASSERT_TRUE(cv::imwrite((dir / "images" / (*names_)[i]).string(), (*images_)[i]));
  const std::filesystem::path program = EXCAVIEW_CALIB_PROGRAM;
  if (!std::filesystem::exists(program)) GTEST_SKIP() << program << " is not built";
  const std::string command = program.string() + " intrinsics --images " + (dir / "images").string() +
                              " --board 9x6 --square 0.06 --size 1024x1024 -o " + (dir / "lens.yaml").string() + " > " +
                              (dir / "report.json").string() + " 2> " + (dir / "progress.txt").string();
  const auto start = std::chrono::steady_clock::now();
  ASSERT_EQ(std::system(command.c_str()), 0) << command;
  std::printf("excaview-calib intrinsics, %zu images: %.2f s\n", images_->size(),
              std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  auto read = calib::ReadOpenCvFisheyeYaml(dir / "lens.yaml");
  ASSERT_TRUE(read.ok()) << read.status();
  const calib::KannalaBrandtModel truth = TrueLens();
  EXPECT_EQ(read->width, 1024);
  EXPECT_EQ(read->height, 1024);
  EXPECT_LT(std::abs(read->fx / truth.fx - 1.0), 0.005);
  EXPECT_LT(std::abs(read->fy / truth.fy - 1.0), 0.005);
  EXPECT_LT(std::abs(read->cx - truth.cx), 1.0);
  EXPECT_LT(std::abs(read->cy - truth.cy), 1.0);
  EXPECT_LT(WorstReprojectionPx(truth, *read, truth.max_incidence_rad), 0.2);
  std::ifstream progress(dir / "progress.txt");
  const std::string text((std::istreambuf_iterator<char>(progress)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("other_board.png: no 9x6 checkerboard found, skipped"), std::string::npos) << text;
  EXPECT_NE(text.find("other_lens.png: rejected, outlier: rms"), std::string::npos) << text;
  EXPECT_NE(text.find("15 of 17 views"), std::string::npos) << text;
}

}  // namespace
}  // namespace excaview::sim
