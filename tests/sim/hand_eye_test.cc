// excaview-calib hand-eye against the simulator's truth: a marker board lying on the ground in
// front of the machine, seen by the arm RGB-D sensor's colour image at 14 arm poses; the sensor's
// mounting on the arm and the board's pose in the base frame found from the images and the joint
// angles must match the rig's and the scene's.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <vector>

#include <unistd.h>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "calib/aruco_detect.h"
#include "calib/hand_eye.h"
#include "scene/image_io.h"
#include "scene/rgbd_sensor.h"
#include "scene/rig.h"
#include "noisy_image.h"
#include "sim/calib_scene.h"
#include "sim/sim_rig.h"
#include "sim/simulator.h"

namespace excaview::sim {
namespace {

double AngleDeg(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  return Eigen::AngleAxisd(a.linear().transpose() * b.linear()).angle() * 180.0 / M_PI;
}
double DistanceCm(const Eigen::Isometry3d& a, const Eigen::Isometry3d& b) {
  return 100.0 * (a.translation() - b.translation()).norm();
}


// Boom and arm only, at one swing angle: every relative rotation of the arm link is about the
// same horizontal axis.
std::vector<scene::JointAngles> OneAxisPoses() {
  std::vector<scene::JointAngles> poses;
  for (const auto& [boom, arm] : {std::pair{-1.1, 2.65}, {-0.95, 2.4}, {-0.8, 2.55}, {-0.65, 2.4}, {-0.55, 2.25},
                                  {-0.45, 2.4}, {-0.3, 2.25}}) {
    poses.push_back({{"swing_joint", 0.0}, {"boom_joint", boom}, {"arm_joint", arm}, {"bucket_joint", 0.3}});
  }
  return poses;
}

class HandEyeSimTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const auto start = std::chrono::steady_clock::now();
    device_ = *scene::EmbreeDevice::Create();
    rig_ = std::make_unique<scene::Rig>(MakeSimulatedRig(EXCAVIEW_ASSETS_DIR, 512));
    ASSERT_TRUE(rig_->rgbd.has_value());
    board_ = std::make_unique<calib::MarkerBoard>(SimHandEyeBoard());
    SiteSpec site = SiteSpec::Default();
    site.decals = BoardDecals(*board_, SimHandEyeBoardPose(), 0.1);
    auto sim = Simulator::Create(*rig_, device_, site);
    ASSERT_TRUE(sim.ok()) << sim.status();
    sim_ = std::move(*sim);
    good_ = SimHandEyePoses();
    one_axis_ = OneAxisPoses();
    for (const auto& [poses, images] : {std::pair{&good_, &good_images_}, {&one_axis_, &one_axis_images_}}) {
      for (const scene::JointAngles& angles : *poses) {
        auto frame = sim_->RenderRgbd(*rig_->rgbd, angles, DepthNoiseModel::Exact());
        ASSERT_TRUE(frame.ok()) << frame.status();
        images->push_back(frame->rgb);
      }
    }
    setup_s_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    std::printf("simulator and %zu RGB-D frames (640 x 480): %.2f s\n", good_images_.size() + one_axis_images_.size(),
                setup_s_);
  }
  static void TearDownTestSuite() {
    good_images_.clear();
    one_axis_images_.clear();
    sim_.reset();
    board_.reset();
    rig_.reset();
    device_.reset();
  }

  static Eigen::Isometry3d BaseFromLink(const scene::JointAngles& angles) {
    const scene::MachineModel& machine = sim_->machine();
    auto valid = machine.Validate(angles);
    EXPECT_TRUE(valid.ok()) << valid.status();
    const int link = machine.LinkIndex(rig_->rgbd->link);
    EXPECT_GE(link, 0);
    return scene::MachineModel::BaseFromUpper(valid->at(machine.swing_joint())) * machine.UpperFromLinks(*valid)[link];
  }

  // Views as the CLI makes them: markers detected in each image, their corners paired with the
  // board's.
  static std::vector<calib::HandEyeView> Views(const std::vector<cv::Mat>& images,
                                               const std::vector<scene::JointAngles>& poses) {
    std::vector<calib::HandEyeView> views;
    for (size_t i = 0; i < images.size(); ++i) {
      calib::HandEyeView view;
      view.name = "pose " + std::to_string(i);
      view.base_from_link = BaseFromLink(poses[i]);
      auto detected = calib::DetectArucoMarkers(images[i], board_->dictionary);
      EXPECT_TRUE(detected.ok()) << detected.status();
      calib::AddBoardCorners(*board_, *detected, &view);
      views.push_back(std::move(view));
    }
    return views;
  }

  static inline std::shared_ptr<scene::EmbreeDevice> device_;
  static inline std::unique_ptr<scene::Rig> rig_;
  static inline std::unique_ptr<calib::MarkerBoard> board_;
  static inline std::unique_ptr<Simulator> sim_;
  static inline std::vector<scene::JointAngles> good_, one_axis_;
  static inline std::vector<cv::Mat> good_images_, one_axis_images_;
  static inline double setup_s_ = 0.0;
};

TEST_F(HandEyeSimTest, RecoversTheSensorMountingAndTheBoardPose) {
  const std::vector<calib::HandEyeView> views = Views(good_images_, good_);
  // The bucket hides part of the board in the last five poses.
  for (size_t i = 0; i < views.size(); ++i) {
    if (i < 9) {
      EXPECT_EQ(views[i].pixels.size(), 48u) << views[i].name << ": every corner of the board";
    }
    EXPECT_GE(views[i].pixels.size(), 28u) << views[i].name;
  }
  auto result = calib::SolveHandEye(rig_->rgbd->intrinsics, views);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_TRUE(result->warnings.empty()) << result->warnings.front();
  EXPECT_EQ(result->views_used, 14);
  const Eigen::Isometry3d& truth_x = rig_->rgbd->link_from_sensor;
  const Eigen::Isometry3d truth_z = SimHandEyeBoardPose();
  const double x_deg = AngleDeg(result->link_from_sensor, truth_x), x_cm = DistanceCm(result->link_from_sensor, truth_x);
  const double z_deg = AngleDeg(result->base_from_board, truth_z), z_cm = DistanceCm(result->base_from_board, truth_z);
  std::printf("start (%s): arm_from_sensor %.3f deg %.2f cm, base_from_board %.3f deg %.2f cm, rms %.3f px\n",
              result->start_method.c_str(), AngleDeg(result->start_link_from_sensor, truth_x),
              DistanceCm(result->start_link_from_sensor, truth_x), AngleDeg(result->start_base_from_board, truth_z),
              DistanceCm(result->start_base_from_board, truth_z), result->start_rms_px);
  std::printf("refined: arm_from_sensor %.3f deg %.2f cm, base_from_board %.3f deg %.2f cm, rms %.3f px, max %.3f px, "
              "motion axes spread %.1f deg\n",
              x_deg, x_cm, z_deg, z_cm, result->rms_px, result->max_px, result->motion_axis_spread_deg);
  EXPECT_LT(x_deg, 0.3);
  EXPECT_LT(x_cm, 1.0);
  EXPECT_LT(z_deg, 0.3);
  EXPECT_LT(z_cm, 1.0);
  EXPECT_LT(result->rms_px, 0.8);
  EXPECT_LE(result->rms_px, result->start_rms_px) << "the refinement must not lose what the start had";
  EXPECT_GT(result->motion_axis_spread_deg, 10.0);
  for (const calib::HandEyeViewResult& v : result->views) {
    EXPECT_TRUE(v.used) << v.name;
    EXPECT_LT(v.rms_px, 1.0) << v.name;
  }
}

TEST_F(HandEyeSimTest, NoisyJpegImagesStayClose) {
  std::vector<cv::Mat> noisy;
  for (size_t i = 0; i < good_images_.size(); ++i) noisy.push_back(NoisyJpeg(good_images_[i], 4.0, 85, 100 + i));
  auto result = calib::SolveHandEye(rig_->rgbd->intrinsics, Views(noisy, good_));
  ASSERT_TRUE(result.ok()) << result.status();
  const double x_deg = AngleDeg(result->link_from_sensor, rig_->rgbd->link_from_sensor);
  const double x_cm = DistanceCm(result->link_from_sensor, rig_->rgbd->link_from_sensor);
  const double z_deg = AngleDeg(result->base_from_board, SimHandEyeBoardPose());
  const double z_cm = DistanceCm(result->base_from_board, SimHandEyeBoardPose());
  std::printf("noise sigma 4 + JPEG 85: arm_from_sensor %.3f deg %.2f cm, base_from_board %.3f deg %.2f cm, rms %.3f px\n",
              x_deg, x_cm, z_deg, z_cm, result->rms_px);
  EXPECT_LT(x_deg, 0.3);
  EXPECT_LT(x_cm, 1.0);
  EXPECT_LT(z_deg, 0.3);
  EXPECT_LT(z_cm, 1.0);
}

TEST_F(HandEyeSimTest, BoomAndArmAloneAreOneAxisMotion) {
  const std::vector<calib::HandEyeView> views = Views(one_axis_images_, one_axis_);
  // OpenCV's solvers need rotations about two axes; without a guess there is no start.
  auto without_guess = calib::SolveHandEye(rig_->rgbd->intrinsics, views);
  ASSERT_FALSE(without_guess.ok());
  EXPECT_NE(without_guess.status().message().find("found no start"), std::string::npos) << without_guess.status();
  // The rig's mounting off by 2 degrees and 5 cm, as a drawing gives it.
  calib::HandEyeOptions options;
  Eigen::Isometry3d guess = rig_->rgbd->link_from_sensor;
  guess.linear() = Eigen::AngleAxisd(2.0 * M_PI / 180.0, Eigen::Vector3d(1, 1, 0).normalized()) * guess.linear();
  guess.translation() += Eigen::Vector3d(0.03, -0.03, 0.0283);
  options.link_from_sensor_guess = guess;
  auto result = calib::SolveHandEye(rig_->rgbd->intrinsics, views, options);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->views_used, 7);
  ASSERT_EQ(result->warnings.size(), 1u);
  EXPECT_NE(result->warnings[0].find("degenerate motion: every relative rotation of the link is about one axis"),
            std::string::npos)
      << result->warnings[0];
  EXPECT_EQ(result->start_method, "guess");
  EXPECT_LT(result->motion_axis_spread_deg, 1e-3);
  // What such motion determines: boom and arm turn about parallel axes through different
  // pivots, so the sensor's rotation and its position across the axis are fixed by the images;
  // sliding the sensor and the board together along the axis changes no pixel, so the position
  // along it is whatever the refinement drifted to (measured: 7.5 cm off where the guess was
  // 3.0 cm), and nothing is asserted about it.
  const Eigen::Isometry3d& truth = rig_->rgbd->link_from_sensor;
  const Eigen::Vector3d axis_in_link =
      Eigen::AngleAxisd(views.front().base_from_link.linear().transpose() * views.back().base_from_link.linear()).axis();
  const Eigen::Vector3d error_cm = 100.0 * (result->link_from_sensor.translation() - truth.translation());
  const Eigen::Vector3d guess_error_cm = 100.0 * (guess.translation() - truth.translation());
  const double across_cm = (error_cm - error_cm.dot(axis_in_link) * axis_in_link).norm();
  const double guess_across_cm = (guess_error_cm - guess_error_cm.dot(axis_in_link) * axis_in_link).norm();
  std::printf("one-axis motion: arm_from_sensor %.3f deg from the truth, %.2f cm across the motion axis (the guess "
              "%.2f), %.2f cm along it (the guess %.2f); rms %.3f px (start %.3f)\n",
              AngleDeg(result->link_from_sensor, truth), across_cm, guess_across_cm, error_cm.dot(axis_in_link),
              guess_error_cm.dot(axis_in_link), result->rms_px, result->start_rms_px);
  // Measured: 0.04 deg from a 2 degree guess (as with motion about every axis).
  EXPECT_LT(AngleDeg(result->link_from_sensor, truth), 0.3);
  // Measured: 0.97 cm from the guess's 4.1 cm (about twice the 0.54 cm of motion about every
  // axis: seven poses about one axis constrain it less).
  EXPECT_LT(across_cm, 2.0);
  // Measured: 0.57 px from the guess's 3.7 px; the detector's corners on exact images. Alone it
  // would not do: with the sensor's position held at the guess the rest fits to 0.66 px.
  EXPECT_LT(result->rms_px, 0.8);
}

TEST_F(HandEyeSimTest, FewPosesWarnAndTooFewAreAnError) {
  std::vector<calib::HandEyeView> views = Views(good_images_, good_);
  // Poses 0, 3, 8, 13: swing, boom and arm all vary, but only four of them.
  std::vector<calib::HandEyeView> four = {views[0], views[3], views[8], views[13]};
  auto result = calib::SolveHandEye(rig_->rgbd->intrinsics, four);
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_EQ(result->warnings.size(), 1u);
  EXPECT_NE(result->warnings[0].find("only 4 usable poses"), std::string::npos) << result->warnings[0];
  EXPECT_LT(AngleDeg(result->link_from_sensor, rig_->rgbd->link_from_sensor), 1.0);

  // A view with a single marker is skipped with a warning; an image without the board too.
  four[1].board_points.resize(4);
  four[1].pixels.resize(4);
  four[2].board_points.clear();
  four[2].pixels.clear();
  four[2].unusable = "no DICT_4X4_50 marker of the board in the image";
  auto two = calib::SolveHandEye(rig_->rgbd->intrinsics, four);
  ASSERT_FALSE(two.ok());
  EXPECT_EQ(two.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(two.status().message().find("only 2 of the 4 views are usable, at least 3 are needed"), std::string::npos)
      << two.status();
  EXPECT_NE(two.status().message().find("pose 3: 4 board corners, at least 8 are needed"), std::string::npos)
      << two.status();
  EXPECT_NE(two.status().message().find("pose 8: no DICT_4X4_50 marker of the board in the image"), std::string::npos)
      << two.status();

  four.push_back(views[6]);
  auto three = calib::SolveHandEye(rig_->rgbd->intrinsics, four);
  ASSERT_TRUE(three.ok()) << three.status();
  EXPECT_EQ(three->views_used, 3);
  EXPECT_FALSE(three->views[1].used);
  EXPECT_EQ(three->views[1].skipped, "4 board corners, at least 8 are needed");
  ASSERT_EQ(three->warnings.size(), 3u);
  EXPECT_EQ(three->warnings[0], "pose 3: skipped: 4 board corners, at least 8 are needed");
}

// The program end to end: images and a poses file on disk, the shipped 512 px simulated rig;
// the rig it writes must hold the true mounting. The program is the build's excaview-calib.
TEST_F(HandEyeSimTest, CommandLineWritesTheCalibratedRig) {
  const std::filesystem::path program = EXCAVIEW_CALIB_PROGRAM;
  if (!std::filesystem::exists(program)) GTEST_SKIP() << program << " is not built";
  const std::filesystem::path dir = std::filesystem::temp_directory_path() /
                                    ("hand_eye_cli_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir / "images");
  std::ofstream poses(dir / "poses.csv");
  poses << "# simulated arm poses\nimage,swing_joint,boom_joint_deg,arm_joint,bucket_joint\n";
  for (size_t i = 0; i < good_.size(); ++i) {
    const std::string name = "images/" + std::to_string(i) + ".png";
    ASSERT_TRUE(scene::WriteImage(dir / name, good_images_[i]).ok());
    char row[256];
    std::snprintf(row, sizeof row, "%s,%.17g,%.17g,%.17g,%.17g\n", name.c_str(), good_[i].at("swing_joint"),
                  good_[i].at("boom_joint") * 180.0 / M_PI, good_[i].at("arm_joint"), good_[i].at("bucket_joint"));
    poses << row;
  }
  poses.close();
  std::ofstream(dir / "board.yaml")
      << "dictionary: DICT_4X4_50\ngrid: {markers_x: 4, markers_y: 3, marker_size_m: 0.4, separation_m: 0.1, "
         "first_id: 20}\n";
  // The shipped rig with its mounting off by 3 degrees and 10 cm: the rig's value is one of the
  // starts, and must not be what makes the answer right.
  auto rig = scene::ReadRig(EXCAVIEW_ASSETS_DIR "/sim_rig/rig_512.yaml");
  ASSERT_TRUE(rig.ok()) << rig.status();
  rig->rgbd->link_from_sensor.linear() =
      Eigen::AngleAxisd(3.0 * M_PI / 180.0, Eigen::Vector3d(0, 1, 1).normalized()) * rig->rgbd->link_from_sensor.linear();
  rig->rgbd->link_from_sensor.translation() += Eigen::Vector3d(0.06, 0.06, -0.05);
  ASSERT_TRUE(scene::WriteRig(*rig, dir / "rig.yaml").ok());
  const std::string command = program.string() + " hand-eye --rig " + (dir / "rig.yaml").string() +
                              " --poses " + (dir / "poses.csv").string() + " --board " + (dir / "board.yaml").string() +
                              " -o " + (dir / "out.yaml").string() + " > " + (dir / "report.json").string() + " 2> " +
                              (dir / "progress.txt").string();
  const auto start = std::chrono::steady_clock::now();
  ASSERT_EQ(std::system(command.c_str()), 0) << command;
  std::printf("excaview-calib hand-eye, 14 images: %.2f s\n",
              std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  std::stringstream report;
  report << std::ifstream(dir / "report.json").rdbuf();
  EXPECT_NE(report.str().find("\"warnings\": []}"), std::string::npos) << report.str();
  EXPECT_EQ(report.str().find("\"method\": \"guess\""), std::string::npos) << report.str();
  if (std::getenv("EXCAVIEW_PRINT_REPORT")) std::printf("%s", report.str().c_str());
  EXPECT_NE(report.str().find("\"base_from_board\": {\"xyz\": [4.2"), std::string::npos) << report.str();
  auto out = scene::ReadRig(dir / "out.yaml");
  ASSERT_TRUE(out.ok()) << out.status();
  ASSERT_TRUE(out->rgbd.has_value());
  EXPECT_LT(AngleDeg(out->rgbd->link_from_sensor, rig_->rgbd->link_from_sensor), 0.3);
  EXPECT_LT(DistanceCm(out->rgbd->link_from_sensor, rig_->rgbd->link_from_sensor), 1.0);
  EXPECT_EQ(out->cameras.size(), rig_->cameras.size());
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace excaview::sim
