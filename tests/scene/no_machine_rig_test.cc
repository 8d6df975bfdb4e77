// A rig without `machine`: read, written back, and rendered as the dome alone.
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "scene/renderer.h"
#include "scene/rig.h"

namespace excaview::scene {
namespace {

namespace fs = std::filesystem;

class NoMachineRigTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("excaview_no_machine_test_" + std::to_string(::getpid()));
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path Write(const std::string& name, const std::string& text) {
    std::ofstream(dir_ / name) << text;
    return dir_ / name;
  }
  fs::path dir_;
};

// One pinhole 2 m up looking straight down (x right = upper -y, y down = upper -x), 100 x 100
// px with f = 50: it sees the ground within 2 m of its foot.
constexpr char kRig[] = R"(dome: {ground_radius_m: 5, radius_m: 8, target_vertices: 20000}
cameras:
  - id: down
    model: pinhole
    pinhole: {fx: 50, fy: 50, cx: 50, cy: 50, width: 100, height: 100}
    upper_from_cam: {xyz: [0, 0, 2], rpy_deg: [180, 0, -90]}
)";

TEST_F(NoMachineRigTest, ReadsAndWritesBackWithoutMachine) {
  auto rig = ReadRig(Write("rig.yaml", kRig));
  ASSERT_TRUE(rig.ok()) << rig.status();
  EXPECT_FALSE(rig->has_machine());
  ASSERT_TRUE(WriteRig(*rig, dir_ / "copy.yaml").ok());
  std::ifstream in(dir_ / "copy.yaml");
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_EQ(text.find("machine"), std::string::npos) << text;
  auto copy = ReadRig(dir_ / "copy.yaml");
  ASSERT_TRUE(copy.ok()) << copy.status();
  EXPECT_FALSE(copy->has_machine());
  EXPECT_TRUE(copy->cameras[0].upper_from_cam.isApprox(rig->cameras[0].upper_from_cam, 1e-9));
}

TEST_F(NoMachineRigTest, AnRgbdSensorNeedsAMachine) {
  const std::string text = std::string(kRig) +
                           "rgbd:\n  arm_from_sensor: {xyz: [0, 0, 0], rpy_deg: [0, 0, 0]}\n"
                           "  pinhole: {fx: 100, fy: 100, cx: 50, cy: 50, width: 100, height: 100}\n";
  auto rig = ReadRig(Write("rgbd.yaml", text));
  ASSERT_FALSE(rig.ok());
  EXPECT_NE(rig.status().message().find("rgbd.yaml:8: an rgbd sensor sits on a machine link"), std::string::npos)
      << rig.status();
}

TEST_F(NoMachineRigTest, RendersTheDomeAloneWithNothingOccluded) {
  auto rig = ReadRig(Write("rig.yaml", kRig));
  ASSERT_TRUE(rig.ok()) << rig.status();
  auto device = EmbreeDevice::Create(1);
  ASSERT_TRUE(device.ok()) << device.status();
  auto renderer = Renderer::Create(*rig, *device);
  ASSERT_TRUE(renderer.ok()) << renderer.status();
  EXPECT_TRUE((*renderer)->machine().links().empty());

  // Joint angles mean nothing without a machine.
  EXPECT_FALSE((*renderer)->PrepareFrame({{"swing_joint", 0.0}}, {cv::Mat(100, 100, CV_8UC3, cv::Scalar(0, 0, 0))}).ok());

  // The camera image: left half red, right half blue (image right = upper -y).
  cv::Mat image(100, 100, CV_8UC3, cv::Scalar(200, 0, 0));
  image.colRange(50, 100).setTo(cv::Scalar(0, 0, 200));
  auto frame = (*renderer)->PrepareFrame({}, {image});
  ASSERT_TRUE(frame.ok()) << frame.status();
  // Every dome vertex the camera images keeps it: no machine hides anything.
  size_t seen = 0;
  for (size_t v = 0; v < (*frame)->vertex_mask.size(); ++v) {
    EXPECT_EQ((*frame)->vertex_mask[v], (*renderer)->dome_camera_map().fov_mask[v]) << "vertex " << v;
    seen += (*frame)->vertex_mask[v] != 0;
  }
  EXPECT_GT(seen, 100u);

  // A bird's-eye view of the 2 x 2 m under the camera, 2 cm per pixel: red left of the
  // forward axis, blue right of it, away from the seam and the edges of the view.
  auto view = ViewPreset("birdseye", 60, 60, 0.02);
  ASSERT_TRUE(view.ok());
  for (RenderOptions options : {RenderOptions{}, RenderOptions{RenderMode::kConventional, ArmStyle::kSolid}}) {
    cv::Mat rgb;
    (*renderer)->Render(**frame, *view, options, &rgb);
    ASSERT_EQ(rgb.size(), cv::Size(60, 60));
    for (int y = 10; y < 50; ++y) {
      for (int x = 10; x < 50; ++x) {
        if (x >= 27 && x < 33) continue;
        const cv::Vec3b want = x < 30 ? cv::Vec3b(200, 0, 0) : cv::Vec3b(0, 0, 200);
        const cv::Vec3b got = rgb.at<cv::Vec3b>(y, x);
        ASSERT_LE(cv::norm(cv::Vec3i(got) - cv::Vec3i(want)), 3.0) << "pixel " << x << "," << y;
      }
    }
  }
}

}  // namespace
}  // namespace excaview::scene
