// Hand-eye calibration on synthetic corners (exact and noisy), the motion check, and the board
// and poses file readers with their errors. The simulator run is tests/sim/hand_eye_test.cc.
#include "calib/hand_eye.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include <gtest/gtest.h>

#include "calib/rigid.h"

namespace excaview::calib {
namespace {

constexpr double kDeg = M_PI / 180.0;

double AngleDeg(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  return Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle() / kDeg;
}

class HandEyeFiles : public ::testing::Test {
 protected:
  std::filesystem::path Write(const std::string& name, const std::string& text) {
    const std::filesystem::path dir = std::filesystem::temp_directory_path() / "excaview_hand_eye_test";
    std::filesystem::create_directories(dir);
    std::ofstream(dir / name, std::ios::binary) << text;
    return dir / name;
  }
};

// A sensor 2 - 4 m above a board on the ground, looking down, on a link whose pose varies in
// swing (about z) and pitch (about y), as an excavator's arm does.
struct Scene {
  PinholeModel k{457.0, 457.0, 320.0, 240.0, 640, 480};
  Eigen::Isometry3d link_from_sensor = IsometryFromXyzRpy({1.0, 0.45, 0.7}, Eigen::Vector3d(-25, -17, -90) * kDeg);
  Eigen::Isometry3d base_from_board = IsometryFromXyzRpy({4.2, 2.0, 0.0}, Eigen::Vector3d(0, 0, 20) * kDeg);
  MarkerBoard board = MakeGridBoard(*ArucoDictionaryFromName("DICT_4X4_50"), 4, 3, 0.4, 0.1, 20);

  // The link pose that puts the sensor at `eye` looking at the board's centre, turned by `roll`
  // about its optical axis.
  Eigen::Isometry3d BaseFromLink(const Eigen::Vector3d& eye, double roll) const {
    const Eigen::Vector3d target = base_from_board.translation();
    const Eigen::Vector3d z = (target - eye).normalized();
    const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ()).normalized();
    Eigen::Matrix3d r;
    r << x, z.cross(x), z;
    Eigen::Isometry3d base_from_sensor = Eigen::Isometry3d::Identity();
    base_from_sensor.linear() = r * Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    base_from_sensor.translation() = eye;
    return base_from_sensor * link_from_sensor.inverse();
  }

  HandEyeView View(const Eigen::Isometry3d& base_from_link, double noise_px, std::mt19937* rng) const {
    HandEyeView v;
    v.name = "view";
    v.base_from_link = base_from_link;
    const Eigen::Isometry3d sensor_from_board = link_from_sensor.inverse() * base_from_link.inverse() * base_from_board;
    std::normal_distribution<double> noise(0.0, noise_px);
    for (const GroundMarker& m : board.markers) {
      for (const Eigen::Vector3d& corner : MarkerCornersInBase(m)) {
        Eigen::Vector2d pixel;
        EXPECT_TRUE(k.ImgFromCam(sensor_from_board * corner, &pixel));
        if (noise_px > 0.0) pixel += Eigen::Vector2d(noise(*rng), noise(*rng));
        v.board_points.push_back(corner);
        v.pixels.push_back(pixel);
      }
      v.marker_ids.push_back(m.id);
    }
    return v;
  }

  std::vector<HandEyeView> Views(int n, double noise_px, bool one_axis) const {
    std::mt19937 rng(7);
    std::vector<HandEyeView> views;
    for (int i = 0; i < n; ++i) {
      // One axis: the sensor moves in the vertical plane through the board, its roll fixed, so
      // every link rotation is about the horizontal normal of that plane.
      const double t = static_cast<double>(i) / std::max(1, n - 1);
      const double azimuth = one_axis ? 0.0 : -0.6 + 1.2 * t;
      const double distance = 2.5 + 1.5 * std::fmod(0.37 * i, 1.0);
      const double elevation = (40.0 + 35.0 * t) * kDeg;
      const Eigen::Vector3d eye = base_from_board.translation() +
                                  distance * Eigen::Vector3d(-std::cos(elevation) * std::cos(azimuth),
                                                             -std::cos(elevation) * std::sin(azimuth),
                                                             std::sin(elevation));
      views.push_back(View(BaseFromLink(eye, one_axis ? 0.0 : 0.3 * std::sin(2.0 * i)), noise_px, &rng));
      views.back().name = "view " + std::to_string(i);
    }
    return views;
  }
};

TEST(HandEyeSolve, ExactCornersGiveTheTruth) {
  const Scene scene;
  auto result = SolveHandEye(scene.k, scene.Views(10, 0.0, false));
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_TRUE(result->warnings.empty()) << result->warnings.front();
  EXPECT_LT(AngleDeg(result->link_from_sensor, scene.link_from_sensor), 1e-6);
  EXPECT_LT((result->link_from_sensor.translation() - scene.link_from_sensor.translation()).norm(), 1e-6);
  EXPECT_LT(AngleDeg(result->base_from_board, scene.base_from_board), 1e-6);
  EXPECT_LT((result->base_from_board.translation() - scene.base_from_board.translation()).norm(), 1e-6);
  EXPECT_LT(result->rms_px, 1e-6);
  EXPECT_EQ(result->corners, 10 * 48);
  // OpenCV's start is exact on exact data as well.
  EXPECT_LT(AngleDeg(result->start_link_from_sensor, scene.link_from_sensor), 1e-4);
}

TEST(HandEyeSolve, NoisyCornersStayWithinTheirNoise) {
  const Scene scene;
  auto result = SolveHandEye(scene.k, scene.Views(12, 0.5, false));
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_LT(AngleDeg(result->link_from_sensor, scene.link_from_sensor), 0.1);
  EXPECT_LT((result->link_from_sensor.translation() - scene.link_from_sensor.translation()).norm(), 0.01);
  EXPECT_LT(AngleDeg(result->base_from_board, scene.base_from_board), 0.1);
  EXPECT_LT((result->base_from_board.translation() - scene.base_from_board.translation()).norm(), 0.01);
  // Gaussian noise of 0.5 px per coordinate: rms distance near 0.5 sqrt(2).
  EXPECT_NEAR(result->rms_px, 0.5 * std::sqrt(2.0), 0.08);
  // The joint refinement beats the linear start, which splits rotation and translation.
  EXPECT_LT(result->rms_px, result->start_rms_px);
}

TEST(HandEyeSolve, AMisplacedMarkerIsDropped) {
  const Scene scene;
  std::vector<HandEyeView> views = scene.Views(10, 0.0, false);
  for (int k = 0; k < 4; ++k) views[4].pixels[8 + k] += Eigen::Vector2d(6.0, -4.0);  // marker 22
  auto result = SolveHandEye(scene.k, views);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->views[4].dropped, std::vector<int>{22});
  EXPECT_EQ(result->views[4].corners, 44);
  EXPECT_LT(result->rms_px, 1e-6);
  EXPECT_LT(AngleDeg(result->link_from_sensor, scene.link_from_sensor), 1e-6);
}

TEST(HandEyeSolve, OneAxisMotionWarns) {
  const Scene scene;
  const std::vector<HandEyeView> views = scene.Views(8, 0.0, true);
  std::vector<Eigen::Isometry3d> links;
  for (const HandEyeView& v : views) links.push_back(v.base_from_link);
  EXPECT_LT(RelativeRotationAxisSpreadDeg(links, 2.0), 1e-6);
  HandEyeOptions options;
  options.link_from_sensor_guess = scene.link_from_sensor;
  auto result = SolveHandEye(scene.k, views, options);
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_EQ(result->warnings.size(), 1u);
  EXPECT_NE(result->warnings[0].find("degenerate motion"), std::string::npos);
  // The spread of the good set is large.
  links.clear();
  for (const HandEyeView& v : scene.Views(8, 0.0, false)) links.push_back(v.base_from_link);
  EXPECT_GT(RelativeRotationAxisSpreadDeg(links, 2.0), 20.0);
  // No motion at all: fewer than two turning pairs.
  EXPECT_EQ(RelativeRotationAxisSpreadDeg({links[0], links[0], links[0]}, 2.0), -1.0);
}

TEST(HandEyeSolve, TooFewViewsAndCorners) {
  const Scene scene;
  std::vector<HandEyeView> views = scene.Views(4, 0.0, false);
  views[0].pixels.resize(4);
  views[0].board_points.resize(4);
  views[0].marker_ids.resize(1);
  views[1].unusable = "no marker found";
  views[1].pixels.clear();
  views[1].board_points.clear();
  auto result = SolveHandEye(scene.k, views);
  ASSERT_FALSE(result.ok());
  EXPECT_EQ(result.status().message(),
            "only 2 of the 4 views are usable, at least 3 are needed (view 0: 4 board corners, at least 8 are "
            "needed; view 1: no marker found)");
  views[2].pixels.pop_back();
  auto mismatch = SolveHandEye(scene.k, views);
  EXPECT_NE(mismatch.status().message().find("view 2: 48 board points but 47 pixels"), std::string::npos)
      << mismatch.status();
}

TEST_F(HandEyeFiles, GridBoard) {
  auto board = ReadMarkerBoard(Write(
      "grid.yaml", "dictionary: DICT_4X4_50\ngrid: {markers_x: 3, markers_y: 2, marker_size_m: 0.2, separation_m: 0.05, "
                   "first_id: 4}\n"));
  ASSERT_TRUE(board.ok()) << board.status();
  ASSERT_EQ(board->markers.size(), 6u);
  // Row by row from the top-left as printed; origin at the grid's centre, y up.
  EXPECT_EQ(board->markers[0].id, 4);
  EXPECT_NEAR(board->markers[0].center.x(), -0.25, 1e-12);
  EXPECT_NEAR(board->markers[0].center.y(), 0.125, 1e-12);
  EXPECT_EQ(board->markers[5].id, 9);
  EXPECT_NEAR(board->markers[5].center.x(), 0.25, 1e-12);
  EXPECT_NEAR(board->markers[5].center.y(), -0.125, 1e-12);
  // The top-left corner of the top-left marker.
  EXPECT_NEAR(MarkerCornersInBase(board->markers[0])[0].x(), -0.35, 1e-12);
  EXPECT_NEAR(MarkerCornersInBase(board->markers[0])[0].y(), 0.225, 1e-12);
}

TEST_F(HandEyeFiles, LayoutBoardAndBoardErrors) {
  auto layout = ReadMarkerBoard(Write(
      "layout.yaml", "dictionary: DICT_4X4_50\nsize_m: 0.3\nmarkers:\n  - {id: 3, center: [0, 0], yaw_deg: 0}\n"));
  ASSERT_TRUE(layout.ok()) << layout.status();
  EXPECT_EQ(layout->markers.size(), 1u);

  const auto error = [&](const std::string& text) {
    auto board = ReadMarkerBoard(Write("bad.yaml", text));
    EXPECT_FALSE(board.ok());
    return std::string(board.status().message());
  };
  const std::string grid = "{markers_x: 8, markers_y: 7, marker_size_m: 0.2, separation_m: 0.05}";
  EXPECT_NE(error("dictionary: DICT_4X4_50\ngrid: " + grid + "\n").find(":2: the grid's ids 0 to 55 are not all in "
                                                                        "DICT_4X4_50 (ids 0 to 49)"),
            std::string::npos);
  EXPECT_NE(error("dictionary: DICT_4X4_50\ngrid: {markers_x: 2, markers_y: 2, marker_size_m: -1, separation_m: 0}\n")
                .find("'marker_size_m' must be a positive number"),
            std::string::npos);
  EXPECT_NE(error("dictionary: DICT_4X4_50\ngrid: {markers_x: 2, markers_y: 2, marker_size: 1, separation_m: 0}\n")
                .find("unknown key 'marker_size' in the grid"),
            std::string::npos);
  EXPECT_NE(error("dictionary: DICT_9X9\ngrid: " + grid + "\n").find("unknown ArUco dictionary 'DICT_9X9'"),
            std::string::npos);
  EXPECT_NE(error("grid: " + grid + "\n").find("missing 'dictionary' in the board"), std::string::npos);
  auto missing = ReadMarkerBoard("/nonexistent/board.yaml");
  EXPECT_EQ(missing.status().message(), "cannot open '/nonexistent/board.yaml'");
}

TEST_F(HandEyeFiles, PosesCsv) {
  const std::filesystem::path path = Write(
      "poses.csv", "\xEF\xBB\xBF# arm poses\r\nimage, swing_joint, boom_joint_deg\r\n\r\na.png,0.5,-30\r\n/abs/b.png,0,0\n");
  auto poses = ReadArmPosesCsv(path);
  ASSERT_TRUE(poses.ok()) << poses.status();
  ASSERT_EQ(poses->size(), 2u);
  EXPECT_EQ((*poses)[0].image, path.parent_path() / "a.png");
  EXPECT_EQ((*poses)[0].line, 4);
  EXPECT_DOUBLE_EQ((*poses)[0].joints.at("swing_joint"), 0.5);
  EXPECT_NEAR((*poses)[0].joints.at("boom_joint"), -30.0 * kDeg, 1e-15);
  EXPECT_EQ((*poses)[1].image, std::filesystem::path("/abs/b.png"));

  const auto error = [&](const std::string& text) {
    const std::filesystem::path bad = Write("bad.csv", text);
    auto read = ReadArmPosesCsv(bad);
    EXPECT_FALSE(read.ok());
    std::string message(read.status().message());
    return message.substr(std::min(message.size(), bad.string().size()));
  };
  EXPECT_EQ(error("file,swing_joint\n"), ":1: expected the header 'image,JOINT,...' (e.g. "
                                        "'image,swing_joint,boom_joint,arm_joint,bucket_joint'), found "
                                        "'file,swing_joint'");
  EXPECT_EQ(error("image,a,a_deg\n"), ":1: joint 'a' appears twice");
  EXPECT_EQ(error("image,a,b\nx.png,1\n"), ":2: expected 3 comma-separated fields (the image and 2 joint angles), "
                                           "found 2");
  EXPECT_EQ(error("image,a\nx.png,nan\n"), ":2: column a: 'nan' is not a finite number");
  EXPECT_EQ(error("image,a\n,1\n"), ":2: the image is empty");
  EXPECT_EQ(error("image,a\n"), ": no poses after the header");
  EXPECT_EQ(ReadArmPosesCsv("/nonexistent/poses.csv").status().message(), "cannot open '/nonexistent/poses.csv'");
}

}  // namespace
}  // namespace excaview::calib
