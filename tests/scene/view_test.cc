#include <gtest/gtest.h>

#include "scene/renderer.h"
#include "scene/virtual_camera.h"

namespace excaview::scene {
namespace {

// Projects a parent-frame point into the view's pixel coordinates (pinhole).
Eigen::Vector2d Project(const VirtualCamera& cam, const Eigen::Vector3d& p_parent) {
  const Eigen::Vector3d p = cam.parent_from_view.inverse() * p_parent;
  return {cam.FocalPx() * p.x() / p.z() + 0.5 * cam.width, cam.FocalPx() * p.y() / p.z() + 0.5 * cam.height};
}

TEST(VirtualCamera, LookAtPutsTargetInTheCentreAndUpUp) {
  VirtualCamera cam;
  cam.parent_from_view = LookAt({-10, 2, 5}, {3, -1, 0});
  const Eigen::Vector2d c = Project(cam, {3, -1, 0});
  EXPECT_NEAR(c.x(), 640.0, 1e-9);
  EXPECT_NEAR(c.y(), 360.0, 1e-9);
  // A point above the target appears higher in the image (smaller row).
  EXPECT_LT(Project(cam, {3, -1, 1}).y(), 360.0);
  EXPECT_NEAR(cam.parent_from_view.linear().determinant(), 1.0, 1e-12);
}

TEST(VirtualCamera, PoseWithZeroAnglesLooksAlongX) {
  VirtualCamera cam;
  cam.parent_from_view = OpticalFromBodyPose({1, 2, 3}, {0, 0, 0});
  const Eigen::Vector2d c = Project(cam, {11, 2, 3});
  EXPECT_NEAR(c.x(), 640.0, 1e-9);
  EXPECT_NEAR(c.y(), 360.0, 1e-9);
  EXPECT_GT(Project(cam, {11, 1, 3}).x(), 640.0);   // -y (right of the body) is image right
  // Yaw +90 degrees looks along +y.
  cam.parent_from_view = OpticalFromBodyPose({0, 0, 0}, {0, 0, M_PI / 2});
  EXPECT_NEAR(Project(cam, {0, 10, 0}).x(), 640.0, 1e-9);
}

TEST(VirtualCamera, BirdseyeShowsForwardUpAndLeftLeft) {
  auto cam = ViewPreset("birdseye", 800, 600, 0.02);
  ASSERT_TRUE(cam.ok());
  ASSERT_EQ(cam->projection, Projection::kOrthographic);
  // Ray through the top-centre pixel hits the ground ahead of the machine (+x), the left-centre
  // pixel the ground to its left (+y).
  Eigen::Vector3d o, d;
  cam->RayInView(400, 0.5, &o, &d);
  Eigen::Vector3d origin = cam->parent_from_view * o, dir = cam->parent_from_view.linear() * d;
  EXPECT_NEAR(dir.z(), -1.0, 1e-12);
  EXPECT_NEAR(origin.x(), 300 * 0.02 - 0.01, 1e-9);
  cam->RayInView(0.5, 300, &o, &d);
  origin = cam->parent_from_view * o;
  EXPECT_NEAR(origin.y(), 400 * 0.02 - 0.01, 1e-9);
}

TEST(VirtualCamera, PresetsAreValidAndUnknownNamesAreErrors) {
  for (const std::string& name : ViewPresetNames()) {
    auto cam = ViewPreset(name, 1280, 720);
    ASSERT_TRUE(cam.ok()) << name << ": " << cam.status();
    EXPECT_TRUE(cam->Validate().ok());
  }
  auto bad = ViewPreset("sideways", 640, 480);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("sideways"), std::string::npos);
  EXPECT_FALSE(ViewPreset("rear", 5000, 10).ok());
  EXPECT_FALSE(ViewPreset("birdseye", 100, 100, -1.0).ok());
}

TEST(Blend, AlphaFollowsSeedEquation6) {
  const float th = 0.2f;
  EXPECT_FLOAT_EQ(BlendAlpha(0.0f, th), 0.5f);   // equal angles: half and half
  EXPECT_FLOAT_EQ(BlendAlpha(th, th), 1.0f);     // at theta_th only the better camera
  EXPECT_FLOAT_EQ(BlendAlpha(2 * th, th), 1.0f);
  EXPECT_NEAR(BlendAlpha(th / 3, th), 0.5f * (1.0f + std::sin(M_PI / 6)), 1e-6);
  float last = 0.0f;
  for (int i = 0; i <= 100; ++i) {
    const float a = BlendAlpha(th * i / 100.0f, th);
    EXPECT_GE(a, last);
    last = a;
  }
}

TEST(SampleBilinear, InterpolatesBetweenPixelCentres) {
  cv::Mat img(2, 2, CV_8UC3);
  img.at<cv::Vec3b>(0, 0) = {0, 0, 0};
  img.at<cv::Vec3b>(0, 1) = {100, 50, 10};
  img.at<cv::Vec3b>(1, 0) = {0, 0, 0};
  img.at<cv::Vec3b>(1, 1) = {100, 50, 10};
  EXPECT_NEAR(SampleBilinear(img, 0.5f, 0.5f).x(), 0.0f, 1e-4);   // centre of pixel (0, 0)
  EXPECT_NEAR(SampleBilinear(img, 1.5f, 0.5f).x(), 100.0f, 1e-4);
  EXPECT_NEAR(SampleBilinear(img, 1.0f, 1.0f).y(), 25.0f, 1e-4);  // halfway
}

}  // namespace
}  // namespace excaview::scene
