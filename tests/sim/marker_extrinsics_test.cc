// excaview-calib extrinsics against the simulator's truth: ArUco markers on the ground around
// the simulated machine, seen by its four 1024 px fisheyes; the poses found from the markers
// must match the rig's true poses, and the rig they make must put the ground where the true
// rig does.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <random>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "calib/ground_markers.h"
#include "noisy_image.h"
#include "sim/calib_scene.h"
#include "sim/sim_rig.h"
#include "sim/simulator.h"

namespace excaview::sim {
namespace {

double AngleDeg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return Eigen::AngleAxisd(a.transpose() * b).angle() * 180.0 / M_PI;
}


class MarkerExtrinsicsTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const auto start = std::chrono::steady_clock::now();
    device_ = *scene::EmbreeDevice::Create();
    rig_ = std::make_unique<scene::Rig>(MakeSimulatedRig(EXCAVIEW_ASSETS_DIR, 1024));
    layout_ = std::make_unique<calib::MarkerLayout>(SimMarkerLayout());
    SiteSpec site = SiteSpec::Default();
    site.decals = LayoutDecals(*layout_);
    auto sim = Simulator::Create(*rig_, device_, site);
    ASSERT_TRUE(sim.ok()) << sim.status();
    auto images = (*sim)->RenderCameras(SimCalibrationPose());
    ASSERT_TRUE(images.ok()) << images.status();
    images_ = std::move(*images);
    render_s_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  }
  static void TearDownTestSuite() {
    images_.clear();
    layout_.reset();
    rig_.reset();
    device_.reset();
  }

  struct Solved {
    std::vector<calib::MarkerPoseResult> poses;
    std::vector<std::vector<calib::DetectedMarker>> used;  // per camera, the markers in its pose
  };
  static Solved SolveAll(const std::vector<cv::Mat>& images) {
    Solved solved;
    for (size_t c = 0; c < images.size(); ++c) {
      auto detected = calib::DetectArucoMarkers(images[c], layout_->dictionary);
      EXPECT_TRUE(detected.ok()) << detected.status();
      auto pose = calib::SolveMarkerPose(rig_->cameras[c].model, *detected, *layout_);
      EXPECT_TRUE(pose.ok()) << rig_->cameras[c].id << ": " << pose.status();
      if (!pose.ok()) return {};
      std::vector<calib::DetectedMarker> used;
      for (const calib::DetectedMarker& m : *detected) {
        if (std::count(pose->markers_used.begin(), pose->markers_used.end(), m.id)) used.push_back(m);
      }
      solved.poses.push_back(*pose);
      solved.used.push_back(used);
    }
    return solved;
  }

  // Worst rotation (deg) and position (m) error over the cameras.
  static std::pair<double, double> WorstError(const Solved& solved, const char* what) {
    double worst_deg = 0.0, worst_m = 0.0;
    for (size_t c = 0; c < solved.poses.size(); ++c) {
      const Eigen::Isometry3d& truth = rig_->cameras[c].upper_from_cam;
      const Eigen::Isometry3d& found = solved.poses[c].pose.world_from_cam;
      const double deg = AngleDeg(truth.linear(), found.linear());
      const double m = (truth.translation() - found.translation()).norm();
      std::printf("%s %-5s: %2zu markers (%zu dropped), %3d corners, rms %.3f px, max %.3f px, error %.4f deg %.2f cm\n",
                  what, rig_->cameras[c].id.c_str(), solved.poses[c].markers_used.size(),
                  solved.poses[c].markers_dropped.size(), solved.poses[c].corners,
                  solved.poses[c].pose.rms_px, solved.poses[c].pose.max_px, deg, 100 * m);
      worst_deg = std::max(worst_deg, deg);
      worst_m = std::max(worst_m, m);
    }
    return {worst_deg, worst_m};
  }

  static std::vector<calib::SeamError> Seams(const Solved& solved, const std::vector<Eigen::Isometry3d>& poses) {
    std::vector<calib::CameraOnGround> cams;
    for (size_t c = 0; c < solved.poses.size(); ++c) cams.push_back({&rig_->cameras[c].model, poses[c], solved.used[c]});
    return calib::SeamErrors(cams);
  }

  static inline std::shared_ptr<scene::EmbreeDevice> device_;
  static inline std::unique_ptr<scene::Rig> rig_;
  static inline std::unique_ptr<calib::MarkerLayout> layout_;
  static inline std::vector<cv::Mat> images_;
  static inline double render_s_ = 0.0;
};

TEST_F(MarkerExtrinsicsTest, CleanImagesGiveTheTruePoses) {
  std::printf("rendering the four 1024 px cameras: %.2f s\n", render_s_);
  const Solved solved = SolveAll(images_);
  ASSERT_EQ(solved.poses.size(), rig_->cameras.size());
  for (const calib::MarkerPoseResult& pose : solved.poses) {
    EXPECT_GE(pose.markers_used.size(), 5u);
    EXPECT_LE(pose.markers_dropped.size(), 1u);
    EXPECT_LT(pose.pose.rms_px, 0.4);
  }
  const auto [deg, m] = WorstError(solved, "clean");
  RecordProperty("worst_error_deg", std::to_string(deg));
  RecordProperty("worst_error_cm", std::to_string(100 * m));
  EXPECT_LT(deg, 0.1);
  EXPECT_LT(m, 0.01);
}

TEST_F(MarkerExtrinsicsTest, NoisyJpegImagesStayClose) {
  std::vector<cv::Mat> noisy;
  for (size_t c = 0; c < images_.size(); ++c) noisy.push_back(NoisyJpeg(images_[c], 4.0, 85, 17 + c));
  const Solved solved = SolveAll(noisy);
  ASSERT_EQ(solved.poses.size(), rig_->cameras.size());
  const auto [deg, m] = WorstError(solved, "noisy");
  RecordProperty("worst_error_deg", std::to_string(deg));
  RecordProperty("worst_error_cm", std::to_string(100 * m));
  EXPECT_LT(deg, 0.3);
  EXPECT_LT(m, 0.03);
}

// Neighbouring cameras share markers; with the found poses their back-projections of a shared
// corner meet on the ground within a centimetre or two on average (a far corner seen at a
// grazing angle moves by centimetres for a tenth of a pixel), and a pose turned by half a degree
// shows as a seam error several times larger.
TEST_F(MarkerExtrinsicsTest, SeamErrorIsSmallAndSeesAWrongPose) {
  const Solved solved = SolveAll(images_);
  ASSERT_EQ(solved.poses.size(), rig_->cameras.size());
  std::vector<Eigen::Isometry3d> poses;
  for (const calib::MarkerPoseResult& p : solved.poses) poses.push_back(p.pose.world_from_cam);
  const std::vector<calib::SeamError> seams = Seams(solved, poses);
  ASSERT_GE(seams.size(), 4u);  // front-left, front-right, rear-left, rear-right at least
  double worst_mean = 0.0;
  for (const calib::SeamError& s : seams) {
    std::printf("seam %s-%s: %d corners, mean %.2f cm, max %.2f cm\n", rig_->cameras[s.camera_a].id.c_str(),
                rig_->cameras[s.camera_b].id.c_str(), s.corners, 100 * s.mean_m, 100 * s.max_m);
    worst_mean = std::max(worst_mean, s.mean_m);
    EXPECT_LT(s.max_m, 0.06);
  }
  EXPECT_LT(worst_mean, 0.02);
  RecordProperty("worst_seam_mean_cm", std::to_string(100 * worst_mean));

  std::vector<Eigen::Isometry3d> turned = poses;
  turned[0].linear() = Eigen::AngleAxisd(0.5 * M_PI / 180.0, Eigen::Vector3d::UnitZ()) * turned[0].linear();
  double turned_worst = 0.0;
  for (const calib::SeamError& s : Seams(solved, turned)) {
    if (s.camera_a == 0) turned_worst = std::max(turned_worst, s.mean_m);
  }
  EXPECT_GT(turned_worst, 3 * worst_mean);
}

// The rig made from the markers images the cloth's checker corners where the true rig does:
// every inner corner that both put inside the image lands within a pixel.
TEST_F(MarkerExtrinsicsTest, EstimatedRigPutsTheClothCornersWithinAPixel) {
  const Solved solved = SolveAll(images_);
  ASSERT_EQ(solved.poses.size(), rig_->cameras.size());
  const ClothSpec cloth = SiteSpec::Default().cloth;
  double worst_px = 0.0;
  int compared = 0;
  for (size_t c = 0; c < rig_->cameras.size(); ++c) {
    const calib::CameraModel& model = rig_->cameras[c].model;
    const Eigen::Isometry3d cam_from_true = rig_->cameras[c].upper_from_cam.inverse();
    const Eigen::Isometry3d cam_from_found = solved.poses[c].pose.world_from_cam.inverse();
    for (int i = 1; i < cloth.rows; ++i) {
      for (int j = 1; j < cloth.cols; ++j) {
        const Eigen::Vector3d corner(cloth.center.x() + (i - 0.5 * cloth.rows) * cloth.square_m,
                                     cloth.center.y() + (j - 0.5 * cloth.cols) * cloth.square_m, 0.0);
        Eigen::Vector2d truth, found;
        if (!model.ImgFromCam(cam_from_true * corner, &truth) || !model.InImage(truth)) continue;
        ASSERT_TRUE(model.ImgFromCam(cam_from_found * corner, &found));
        worst_px = std::max(worst_px, (truth - found).norm());
        ++compared;
      }
    }
  }
  std::printf("cloth corners: %d compared, worst %.3f px\n", compared, worst_px);
  RecordProperty("cloth_corner_worst_px", std::to_string(worst_px));
  EXPECT_GT(compared, 50);
  EXPECT_LT(worst_px, 1.0);
}

}  // namespace
}  // namespace excaview::sim
