// The machine's texture as views sample it: at the level that matches a pixel's footprint, so
// a far surface shows the mean of its fine detail instead of an aliased pick of it, and a near
// one keeps every texel.
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "scene/renderer.h"
#include "scene/rig.h"

namespace excaview::scene {
namespace {

namespace fs = std::filesystem;

class MachineTextureTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("excaview_machine_texture_test_" + std::to_string(::getpid()));
    fs::create_directories(dir_);
    // A 0.8 x 0.8 m plate 1 m above the ground, over the swing axis, textured with a checker of
    // one-texel squares: 512 texels across, 1.6 mm each.
    cv::Mat checker(512, 512, CV_8UC3);
    for (int y = 0; y < checker.rows; ++y)
      for (int x = 0; x < checker.cols; ++x) checker.at<cv::Vec3b>(y, x) = ((x + y) & 1) ? cv::Vec3b(255, 255, 255) : cv::Vec3b(0, 0, 0);
    ASSERT_TRUE(cv::imwrite((dir_ / "checker.png").string(), checker));
    Write("plate.mtl", "newmtl plate\nKd 1 1 1\nmap_Kd checker.png\n");
    Write("plate.obj", R"(mtllib plate.mtl
v -0.4 -0.4 1
v 0.4 -0.4 1
v 0.4 0.4 1
v -0.4 0.4 1
vt 0 0
vt 1 0
vt 1 1
vt 0 1
usemtl plate
f 1/1 2/2 3/3
f 1/1 3/3 4/4
)");
    Write("robot.urdf", R"(<robot name="plate">
  <link name="ground"/>
  <link name="top"><visual><geometry><mesh filename="plate.obj"/></geometry></visual></link>
  <joint name="swing_joint" type="continuous"><parent link="ground"/><child link="top"/><axis xyz="0 0 1"/></joint>
</robot>)");
    // One pinhole beside the plate, looking down: the dome needs a camera.
    Write("rig.yaml", R"(machine: {urdf: robot.urdf}
dome: {ground_radius_m: 5, radius_m: 8, target_vertices: 20000}
cameras:
  - id: down
    model: pinhole
    pinhole: {fx: 50, fy: 50, cx: 50, cy: 50, width: 100, height: 100}
    upper_from_cam: {xyz: [2, 0, 2], rpy_deg: [180, 0, -90]}
)");
  }
  void TearDown() override { fs::remove_all(dir_); }
  void Write(const std::string& name, const std::string& text) { std::ofstream(dir_ / name) << text; }
  fs::path dir_;
};

TEST_F(MachineTextureTest, FarViewsAverageTheTextureNearViewsKeepItsTexels) {
  auto rig = ReadRig(dir_ / "rig.yaml");
  ASSERT_TRUE(rig.ok()) << rig.status();
  auto device = EmbreeDevice::Create(1);
  ASSERT_TRUE(device.ok()) << device.status();
  RendererOptions renderer_options;
  renderer_options.dome_texture = true;
  auto renderer = Renderer::Create(*rig, *device, renderer_options);
  ASSERT_TRUE(renderer.ok()) << renderer.status();
  auto frame = (*renderer)->PrepareFrame({{"swing_joint", 0.0}}, {cv::Mat(100, 100, CV_8UC3, cv::Scalar(0, 0, 0))});
  ASSERT_TRUE(frame.ok()) << frame.status();

  // Straight down onto the plate, whose shading is then one constant (headlight and sun):
  // the texture's grey mean comes out at about 0.98 * 127.5.
  for (DomeSampling dome : {DomeSampling::kCameras, DomeSampling::kTexture}) {
    SCOPED_TRACE(dome == DomeSampling::kCameras ? "machine traced" : "machine rasterised");
    RenderOptions options;
    options.dome = dome;
    // 1 cm per pixel: six texels per pixel. Sampling the full-size texture would give each
    // pixel whatever black or white texels its centre lands between.
    auto far = ViewPreset("birdseye", 60, 60, 0.01);
    ASSERT_TRUE(far.ok());
    cv::Mat rgb;
    (*renderer)->Render(**frame, *far, options, &rgb);
    cv::Scalar mean, stddev;
    cv::meanStdDev(rgb(cv::Rect(5, 5, 50, 50)), mean, stddev);
    EXPECT_NEAR(mean[0], 125.0, 4.0);
    EXPECT_LT(stddev[0], 3.0);

    // 0.4 mm per pixel: four pixels per texel, and the squares stay black and white.
    auto near = ViewPreset("birdseye", 60, 60, 0.0004);
    ASSERT_TRUE(near.ok());
    (*renderer)->Render(**frame, *near, options, &rgb);
    double lo = 255, hi = 0;
    cv::minMaxLoc(rgb.reshape(1), &lo, &hi);
    EXPECT_LT(lo, 20.0);
    EXPECT_GT(hi, 230.0);
    cv::meanStdDev(rgb, mean, stddev);
    EXPECT_GT(stddev[0], 35.0);  // a bilinear checker magnified: 255 / 6
  }
}

}  // namespace
}  // namespace excaview::scene
