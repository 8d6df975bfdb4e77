// The calibration tool chain on real photographs: docs/examples/svs_real_4cam.
//
// Four fisheyes on a car (tests/data/svs_real_4cam/yaml: OpenCV fisheye intrinsics and, per
// camera, a homography from its undistorted image to a 1 cm/px bird's-eye canvas). From the
// homographies come ground points with their raw fisheye pixels, from those SolveCameraPose
// gives each camera's pose, and the poses make the example's rig. With
// EXCAVIEW_WRITE_EXAMPLES=1 the test writes the point files and rig.yaml and skips the
// comparison; otherwise it checks that the shipped ones match.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "calib/calib_io.h"
#include "calib/dlt.h"
#include "calib/ground_pose.h"
#include "calib/rigid.h"
#include "scene/image_io.h"
#include "scene/renderer.h"
#include "scene/rig.h"

namespace excaview::scene {
namespace {

namespace fs = std::filesystem;

const char* const kCameraIds[] = {"front", "back", "left", "right"};

fs::path RepoDir() { return fs::path(EXCAVIEW_ASSETS_DIR).parent_path(); }
fs::path YamlDir() { return fs::path(EXCAVIEW_TEST_DATA_DIR) / "svs_real_4cam/yaml"; }
fs::path ExampleDir() { return RepoDir() / "docs/examples/svs_real_4cam"; }
bool WriteExamples() {
  const char* v = std::getenv("EXCAVIEW_WRITE_EXAMPLES");
  return v != nullptr && std::string(v) != "" && std::string(v) != "0";
}

// ---------------------------------------------------------------------------------------------
// The data set's conventions.
//
// Each camera's homography maps its undistorted image to its own canvas; the undistorted image
// is cv::fisheye's with rotation I and the new camera matrix K' = K with fx, fy scaled by
// scale_xy and cx, cy shifted by shift_xy (OpenCV pixels: the first pixel's centre at 0, as
// cv::warpPerspective and cv::remap count). The front canvas is the 1200 x 1600 bird's-eye
// image itself (rows 0..549); the back canvas is turned by 180 degrees, the left one by 90
// degrees clockwise (a 1600 x 500 strip whose columns run from the car's back to its front
// after turning), the right one by 90 degrees counter-clockwise. In the bird's-eye image the
// car's front is up, 1 px = 1 cm, and the car's centre is the corner between pixels 599/600
// and 799/800, i.e. (599.5, 799.5) in OpenCV pixels.
struct SvsCamera {
  std::string id;
  calib::KannalaBrandtModel model;
  cv::Matx33d new_camera;            // K' of the undistorted image
  cv::Matx33d canvas_from_undistorted;
  cv::Size canvas;                   // of its own canvas
};

SvsCamera ReadSvsCamera(const std::string& id) {
  SvsCamera cam;
  cam.id = id;
  const fs::path path = YamlDir() / (id + ".yaml");
  auto model = calib::ReadOpenCvFisheyeYaml(path);
  EXPECT_TRUE(model.ok()) << model.status();
  if (model.ok()) cam.model = *model;
  cv::FileStorage storage(path.string(), cv::FileStorage::READ);
  cv::Mat k, h, scale, shift;
  storage["camera_matrix"] >> k;
  storage["project_matrix"] >> h;
  storage["scale_xy"] >> scale;
  storage["shift_xy"] >> shift;
  EXPECT_FALSE(k.empty() || h.empty() || scale.empty() || shift.empty()) << path;
  k.convertTo(k, CV_64F);
  h.convertTo(h, CV_64F);
  scale.convertTo(scale, CV_64F);
  shift.convertTo(shift, CV_64F);
  cam.new_camera = cv::Matx33d(k);
  cam.new_camera(0, 0) *= scale.at<double>(0);
  cam.new_camera(1, 1) *= scale.at<double>(1);
  cam.new_camera(0, 2) += shift.at<double>(0);
  cam.new_camera(1, 2) += shift.at<double>(1);
  cam.canvas_from_undistorted = cv::Matx33d(h);
  cam.canvas = (id == "front" || id == "back") ? cv::Size(1200, 550) : cv::Size(1600, 500);
  return cam;
}

// A camera's own canvas -> the bird's-eye image, OpenCV pixels.
Eigen::Vector2d BirdseyeFromCanvas(const std::string& id, const Eigen::Vector2d& c) {
  if (id == "back") return {1199.0 - c.x(), 1599.0 - c.y()};
  if (id == "left") return {c.y(), 1599.0 - c.x()};
  if (id == "right") return {1199.0 - c.y(), c.x()};
  return c;
}

// The bird's-eye image (OpenCV pixels) -> the ground frame (x forward, y left, z up, metres,
// origin on the ground under the car's centre).
Eigen::Vector3d GroundFromBirdseye(const Eigen::Vector2d& b) {
  return {(799.5 - b.y()) * 0.01, (599.5 - b.x()) * 0.01, 0.0};
}

// Ground points on a `step` px grid of the camera's canvas, where the canvas shows its
// undistorted image, with their raw fisheye pixels (project convention).
std::vector<calib::PointPair> GroundPairs(const SvsCamera& cam, int step) {
  std::vector<calib::PointPair> pairs;
  const cv::Matx33d undistorted_from_canvas = cam.canvas_from_undistorted.inv();
  const cv::Matx33d normalised_from_undistorted = cam.new_camera.inv();
  // Every undistorted pixel is a ray in front of the camera, imaged by cv::fisheye whatever
  // field of view the file's image rectangle implies.
  calib::KannalaBrandtModel half_space = cam.model;
  half_space.max_incidence_rad = M_PI / 2;
  // A homography does not tell ground from sky: the undistorted image's sky maps onto the
  // canvas as well, with the opposite sign of the homogeneous coordinate. The ground side is
  // the one of the clicked reference points (the middle of the four in each canvas).
  const cv::Vec2d reference = cam.id == "left" ? cv::Vec2d(860, 380) : cam.id == "right" ? cv::Vec2d(740, 380) : cv::Vec2d(600, 380);
  const double ground_sign = (undistorted_from_canvas * cv::Vec3d(reference[0], reference[1], 1.0))[2] > 0 ? 1.0 : -1.0;
  for (int y = step / 2; y < cam.canvas.height; y += step) {
    for (int x = step / 2; x < cam.canvas.width; x += step) {
      const cv::Vec3d u = undistorted_from_canvas * cv::Vec3d(x, y, 1.0);
      if (!(u[2] * ground_sign > 0.0)) continue;
      const double ux = u[0] / u[2], uy = u[1] / u[2];
      // Only where the canvas has image: the undistorted frame is as large as the raw one.
      if (ux < 0.0 || uy < 0.0 || ux > cam.model.width - 1 || uy > cam.model.height - 1) continue;
      const cv::Vec3d n = normalised_from_undistorted * cv::Vec3d(ux, uy, 1.0);
      Eigen::Vector2d pixel;
      if (!half_space.ImgFromCam(Eigen::Vector3d(n[0], n[1], n[2]), &pixel)) continue;
      if (pixel.x() < 1.0 || pixel.y() < 1.0 || pixel.x() > cam.model.width - 1 || pixel.y() > cam.model.height - 1) continue;
      calib::PointPair pair;
      pair.world = GroundFromBirdseye(BirdseyeFromCanvas(cam.id, Eigen::Vector2d(x, y)));
      pair.pixel = pixel;
      pairs.push_back(pair);
    }
  }
  return pairs;
}

std::string PairsCsv(const SvsCamera& cam, const std::vector<calib::PointPair>& pairs) {
  std::string text = "# " + cam.id +
                     ": ground points (upper frame = ground under the car's centre, metres) and "
                     "their raw fisheye pixels,\n# from the data set's homography; written by "
                     "tests/scene/svs_real_4cam_test.cc\nX,Y,Z,u,v\n";
  char line[128];
  for (const calib::PointPair& p : pairs) {
    std::snprintf(line, sizeof(line), "%.3f,%.3f,0,%.4f,%.4f\n", p.world.x(), p.world.y(), p.pixel.x(), p.pixel.y());
    text += line;
  }
  return text;
}

// The fisheyes' image circles are cut off by the sensor's top and bottom, and their rim (the
// lens housing, the car's body) is not ground: only rays within this angle are used.
constexpr double kMaxIncidenceDeg = 80.0;
// Ground grid for the poses and the files: every 20 cm of the canvases.
constexpr int kGridStepPx = 20;

struct SolvedCamera {
  SvsCamera svs;
  std::vector<calib::PointPair> pairs;
  calib::CameraPoseResult pose;
};

std::vector<SolvedCamera> SolveAll() {
  std::vector<SolvedCamera> out;
  for (const char* id : kCameraIds) {
    SolvedCamera c;
    c.svs = ReadSvsCamera(id);
    c.pairs = GroundPairs(c.svs, kGridStepPx);
    std::vector<Eigen::Vector3d> world;
    std::vector<Eigen::Vector2d> pixels;
    for (const auto& p : c.pairs) {
      world.push_back(p.world);
      pixels.push_back(p.pixel);
    }
    auto pose = calib::SolveCameraPose(c.svs.model, world, pixels);
    EXPECT_TRUE(pose.ok()) << id << ": " << pose.status();
    if (pose.ok()) c.pose = *pose;
    out.push_back(std::move(c));
  }
  return out;
}

Rig ExampleRig(const std::vector<SolvedCamera>& solved) {
  Rig rig;
  rig.path = ExampleDir() / "rig.yaml";
  rig.dome.ground_radius_m = 5.0;
  rig.dome.radius_m = 8.0;
  rig.dome.target_vertices = 100000;
  for (const SolvedCamera& c : solved) {
    RigCamera cam;
    cam.id = c.svs.id;
    cam.model_kind = "opencv_fisheye";
    cam.model_file = YamlDir() / (c.svs.id + ".yaml");
    calib::KannalaBrandtModel model = c.svs.model;
    model.max_incidence_rad = kMaxIncidenceDeg * M_PI / 180.0;
    cam.model = model;
    cam.upper_from_cam = c.pose.world_from_cam;
    rig.cameras.push_back(std::move(cam));
  }
  return rig;
}

TEST(SvsReal4Cam, PosesFromTheHomographiesPutTheCamerasAroundTheCar) {
  const std::vector<SolvedCamera> solved = SolveAll();
  ASSERT_EQ(solved.size(), 4u);
  for (const SolvedCamera& c : solved) {
    const Eigen::Isometry3d& ground_from_cam = c.pose.world_from_cam;
    const Eigen::Vector3d centre = ground_from_cam.translation();
    const Eigen::Vector3d axis = ground_from_cam.linear().col(2);  // optical axis in ground
    const Eigen::Vector3d right = ground_from_cam.linear().col(0);
    const Eigen::Vector3d rpy = calib::RpyFromRotation(ground_from_cam.linear()) * 180.0 / M_PI;
    std::printf("%-5s %4zu points, rms %.3f px (max %.3f), xyz [%.3f, %.3f, %.3f] m, rpy [%.2f, %.2f, %.2f] deg\n",
                c.svs.id.c_str(), c.pairs.size(), c.pose.rms_px, c.pose.max_px, centre.x(), centre.y(),
                centre.z(), rpy.x(), rpy.y(), rpy.z());
    ::testing::Test::RecordProperty(c.svs.id + "_rms_px", std::to_string(c.pose.rms_px));
    SCOPED_TRACE(c.svs.id);
    EXPECT_GT(c.pairs.size(), 300u);
    // The homography and the intrinsics agree with one rigid pose to about 3 px; a wrong
    // canvas turn or pixel convention gives tens of pixels.
    EXPECT_LT(c.pose.rms_px, 4.0);
    // On the car's body, 0.3 to 1.5 m up, looking out and down (the image's right on the
    // camera's right), not in the bird's-eye image's car rectangle's interior.
    EXPECT_GT(centre.z(), 0.3);
    EXPECT_LT(centre.z(), 1.5);
    EXPECT_LT(axis.z(), -0.1);
    EXPECT_LT(std::abs(right.z()), 0.2);
    Eigen::Vector3d outward = Eigen::Vector3d::UnitX();
    if (c.svs.id == "back") outward = -Eigen::Vector3d::UnitX();
    if (c.svs.id == "left") outward = Eigen::Vector3d::UnitY();
    if (c.svs.id == "right") outward = -Eigen::Vector3d::UnitY();
    EXPECT_GT(axis.head<2>().normalized().dot(outward.head<2>()), 0.95) << axis.transpose();
    // The car is 2 m x 5 m: the camera sits at its edge on the facing side.
    const double along = centre.dot(outward);
    const double half_extent = std::abs(outward.x()) > 0.5 ? 2.5 : 1.0;
    EXPECT_GT(along, half_extent - 0.6) << centre.transpose();
    EXPECT_LT(along, half_extent + 0.4) << centre.transpose();
  }

  const Rig rig = ExampleRig(solved);
  if (WriteExamples()) {
    fs::create_directories(ExampleDir() / "points");
    for (const SolvedCamera& c : solved) {
      std::ofstream(ExampleDir() / "points" / (c.svs.id + ".csv")) << PairsCsv(c.svs, c.pairs);
    }
    ASSERT_TRUE(WriteRig(rig, rig.path).ok());
    // Read back now, the files would be compared with themselves.
    GTEST_SKIP() << "wrote " << rig.path << " and points/*.csv; without EXCAVIEW_WRITE_EXAMPLES the test "
                 << "checks them against what it computes";
  }
  // The shipped files are what this test computes (regenerate: EXCAVIEW_WRITE_EXAMPLES=1).
  auto shipped = ReadRig(ExampleDir() / "rig.yaml");
  ASSERT_TRUE(shipped.ok()) << shipped.status();
  EXPECT_FALSE(shipped->has_machine());
  ASSERT_EQ(shipped->cameras.size(), rig.cameras.size());
  for (size_t i = 0; i < rig.cameras.size(); ++i) {
    const RigCamera& a = shipped->cameras[i];
    const RigCamera& b = rig.cameras[i];
    EXPECT_EQ(a.id, b.id);
    EXPECT_EQ(a.model_file, b.model_file.lexically_normal());
    EXPECT_NEAR(a.model.MaxIncidenceRad(), b.model.MaxIncidenceRad(), 1e-9);
    EXPECT_LT((a.upper_from_cam.translation() - b.upper_from_cam.translation()).norm(), 1e-6) << a.id;
    EXPECT_LT(Eigen::AngleAxisd(a.upper_from_cam.linear().transpose() * b.upper_from_cam.linear()).angle(), 1e-6) << a.id;
  }
  for (const SolvedCamera& c : solved) {
    auto pairs = calib::ReadPointPairsCsv(ExampleDir() / "points" / (c.svs.id + ".csv"));
    ASSERT_TRUE(pairs.ok()) << pairs.status();
    EXPECT_EQ(pairs->size(), c.pairs.size()) << c.svs.id;
  }
}

}  // namespace
}  // namespace excaview::scene
