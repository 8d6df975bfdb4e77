// The window's orbit camera: poses with a known answer, round trips pose -> orbit -> pose over
// a sweep, the limits, and pans checked by projecting ground points through the resulting pose.
#include "tools/view_orbit.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

namespace excaview::tools {
namespace {

constexpr double kDeg = M_PI / 180.0;

struct Pixel {
  double u, v;
};

// Where a ground point lands in a pinhole view `width` x `height` with this body pose (x
// forward, y left, z up; image u right, v down), as the daemon's renderer projects it.
Pixel Project(const BodyPose& pose, double fov_deg, int width, int height, double gx, double gy) {
  const double cr = std::cos(pose.roll_rad), sr = std::sin(pose.roll_rad);
  const double cp = std::cos(pose.pitch_rad), sp = std::sin(pose.pitch_rad);
  const double cy = std::cos(pose.yaw_rad), sy = std::sin(pose.yaw_rad);
  // R = Rz(yaw) Ry(pitch) Rx(roll); body = R^T (p - eye).
  const double r[3][3] = {{cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr},
                          {sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr},
                          {-sp, cp * sr, cp * cr}};
  const double d[3] = {gx - pose.x_m, gy - pose.y_m, -pose.z_m};
  double b[3];
  for (int i = 0; i < 3; ++i) b[i] = r[0][i] * d[0] + r[1][i] * d[1] + r[2][i] * d[2];
  const double f = 0.5 * width / std::tan(0.5 * fov_deg * kDeg);
  return {0.5 * width - f * b[1] / b[0], 0.5 * height - f * b[2] / b[0]};
}

TEST(ViewOrbit, PoseLooksAtTheTargetFromTheDistance) {
  Orbit o;
  o.target_x_m = 2.0;
  o.target_y_m = 3.0;
  o.yaw_rad = 0.0;
  o.pitch_rad = 45.0 * kDeg;
  o.distance_m = 10.0;
  const BodyPose p = PoseFromOrbit(o);
  EXPECT_NEAR(p.x_m, 2.0 - 10.0 / std::sqrt(2.0), 1e-12);
  EXPECT_NEAR(p.y_m, 3.0, 1e-12);
  EXPECT_NEAR(p.z_m, 10.0 / std::sqrt(2.0), 1e-12);
  EXPECT_EQ(p.roll_rad, 0.0);
  EXPECT_NEAR(p.pitch_rad, 45.0 * kDeg, 1e-15);
  EXPECT_EQ(p.yaw_rad, 0.0);
  // The target is at the image centre.
  const Pixel c = Project(p, 90.0, 1280, 720, 2.0, 3.0);
  EXPECT_NEAR(c.u, 640.0, 1e-9);
  EXPECT_NEAR(c.v, 360.0, 1e-9);
}

TEST(ViewOrbit, RoundTripsOverASweep) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> target(-20.0, 20.0), yaw(-M_PI + 1e-6, M_PI - 1e-6),
      pitch(kOrbitMinPitchRad, kOrbitMaxPitchRad), distance(kOrbitMinDistanceM, kOrbitMaxDistanceM);
  for (int i = 0; i < 500; ++i) {
    Orbit o;
    o.projection = i % 2 ? OrbitProjection::kOrthographic : OrbitProjection::kPinhole;
    o.target_x_m = target(rng);
    o.target_y_m = target(rng);
    o.yaw_rad = yaw(rng);
    o.pitch_rad = pitch(rng);
    o.distance_m = distance(rng);
    o.horizontal_fov_deg = 70.0;
    o.metres_per_pixel = 0.03;
    const Orbit back = OrbitFromPose(PoseFromOrbit(o), o.projection, o.horizontal_fov_deg, o.metres_per_pixel);
    SCOPED_TRACE(i);
    EXPECT_EQ(back.projection, o.projection);
    EXPECT_NEAR(back.target_x_m, o.target_x_m, 1e-9);
    EXPECT_NEAR(back.target_y_m, o.target_y_m, 1e-9);
    EXPECT_NEAR(back.yaw_rad, o.yaw_rad, 1e-12);
    EXPECT_NEAR(back.pitch_rad, o.pitch_rad, 1e-12);
    EXPECT_NEAR(back.distance_m, o.distance_m, 1e-9);
    EXPECT_EQ(back.horizontal_fov_deg, 70.0);
    EXPECT_EQ(back.metres_per_pixel, 0.03);
  }
}

TEST(ViewOrbit, StartsFromThePresetsTheDaemonReports) {
  // Bird's-eye: 12 m above the swing axis, straight down, forward up in the image.
  const Orbit bird = OrbitFromPose({0, 0, 12, 0, M_PI / 2, 0}, OrbitProjection::kOrthographic, 0.0, 0.02);
  EXPECT_NEAR(bird.target_x_m, 0.0, 1e-12);
  EXPECT_NEAR(bird.target_y_m, 0.0, 1e-12);
  EXPECT_NEAR(bird.distance_m, 12.0, 1e-12);
  EXPECT_EQ(bird.metres_per_pixel, 0.02);
  const BodyPose again = PoseFromOrbit(bird);
  EXPECT_NEAR(again.x_m, 0.0, 1e-12);
  EXPECT_NEAR(again.z_m, 12.0, 1e-12);
  // Rear: from (-13, 0, 7) looking at (3, 0, 0).
  const double pitch = std::atan2(7.0, 16.0);
  const Orbit rear = OrbitFromPose({-13, 0, 7, 0, pitch, 0}, OrbitProjection::kPinhole, 80.0, 0.0);
  EXPECT_NEAR(rear.target_x_m, 3.0, 1e-9);
  EXPECT_NEAR(rear.target_y_m, 0.0, 1e-12);
  EXPECT_NEAR(rear.distance_m, std::hypot(16.0, 7.0), 1e-9);
  EXPECT_EQ(rear.horizontal_fov_deg, 80.0);
}

TEST(ViewOrbit, ALevelOrUpwardPoseGetsATargetAhead) {
  const Orbit level = OrbitFromPose({1, 2, 3, 0.2, -0.3, 1.0}, OrbitProjection::kPinhole, 90.0, 0.0);
  EXPECT_EQ(level.pitch_rad, kOrbitMinPitchRad);
  EXPECT_EQ(level.distance_m, kOrbitMaxDistanceM);  // 3 m / sin(2 deg) is past the limit
  EXPECT_EQ(level.yaw_rad, 1.0);
  const BodyPose p = PoseFromOrbit(level);
  EXPECT_EQ(p.roll_rad, 0.0);  // an orbit keeps the horizon level
  const Orbit underground = OrbitFromPose({0, 0, -1, 0, 0.5, 0}, OrbitProjection::kPinhole, 90.0, 0.0);
  EXPECT_EQ(underground.distance_m, Orbit{}.distance_m);
  EXPECT_GT(underground.target_x_m, 0.0);
}

TEST(ViewOrbit, RotateTurnsAboutTheTargetWithinTheLimits) {
  Orbit o;
  o.target_x_m = 4.0;
  o.target_y_m = -1.0;
  o.yaw_rad = 3.0;
  o.pitch_rad = 0.5;
  RotateOrbit(&o, 100.0, 20.0);
  EXPECT_NEAR(o.yaw_rad, 3.5 - 2.0 * M_PI, 1e-12);  // wrapped into (-pi, pi]
  EXPECT_NEAR(o.pitch_rad, 0.6, 1e-12);
  EXPECT_EQ(o.target_x_m, 4.0);
  EXPECT_EQ(o.target_y_m, -1.0);
  RotateOrbit(&o, 0.0, 1e6);
  EXPECT_EQ(o.pitch_rad, kOrbitMaxPitchRad);
  RotateOrbit(&o, 0.0, -1e6);
  EXPECT_EQ(o.pitch_rad, kOrbitMinPitchRad);
  // The target stays at the image centre whatever the angles.
  const Pixel c = Project(PoseFromOrbit(o), 90.0, 640, 360, 4.0, -1.0);
  EXPECT_NEAR(c.u, 320.0, 1e-6);
  EXPECT_NEAR(c.v, 180.0, 1e-6);
}

TEST(ViewOrbit, ZoomChangesDistanceOrScaleWithinTheLimits) {
  Orbit pin;
  pin.distance_m = 20.0;
  ZoomOrbit(&pin, 2.0);
  EXPECT_NEAR(pin.distance_m, 20.0 / (1.15 * 1.15), 1e-12);
  EXPECT_EQ(pin.metres_per_pixel, Orbit{}.metres_per_pixel);
  ZoomOrbit(&pin, -2.0);
  EXPECT_NEAR(pin.distance_m, 20.0, 1e-12);
  ZoomOrbit(&pin, 100.0);
  EXPECT_EQ(pin.distance_m, kOrbitMinDistanceM);
  ZoomOrbit(&pin, -100.0);
  EXPECT_EQ(pin.distance_m, kOrbitMaxDistanceM);

  Orbit ortho;
  ortho.projection = OrbitProjection::kOrthographic;
  ortho.distance_m = 12.0;
  ortho.metres_per_pixel = 0.02;
  ZoomOrbit(&ortho, 1.0);
  EXPECT_NEAR(ortho.metres_per_pixel, 0.02 / 1.15, 1e-15);
  EXPECT_EQ(ortho.distance_m, 12.0);  // the image plane stays where it was
  ZoomOrbit(&ortho, -100.0);
  EXPECT_EQ(ortho.metres_per_pixel, kOrbitMaxMetresPerPixel);
}

TEST(ViewOrbit, PanKeepsTheGroundUnderTheCursor) {
  // Straight down through a pinhole the ground is parallel to the image: exact in both axes.
  for (double yaw : {0.0, 0.7, -2.5}) {
    Orbit o;
    o.target_x_m = 1.0;
    o.target_y_m = 2.0;
    o.yaw_rad = yaw;
    o.pitch_rad = kOrbitMaxPitchRad;
    o.distance_m = 15.0;
    o.horizontal_fov_deg = 80.0;
    PanOrbit(&o, 37.0, -21.0, 1280);
    const Pixel moved = Project(PoseFromOrbit(o), 80.0, 1280, 720, 1.0, 2.0);
    SCOPED_TRACE(yaw);
    EXPECT_NEAR(moved.u, 640.0 + 37.0, 1e-6);
    EXPECT_NEAR(moved.v, 360.0 - 21.0, 1e-6);
  }
  // Tilted, a sideways drag at the target is exact; a vertical one is the first-order answer.
  Orbit tilted;
  tilted.pitch_rad = 40.0 * kDeg;
  tilted.distance_m = 20.0;
  tilted.yaw_rad = 0.3;
  PanOrbit(&tilted, 25.0, 0.0, 1280);
  Pixel moved = Project(PoseFromOrbit(tilted), 90.0, 1280, 720, 0.0, 0.0);
  EXPECT_NEAR(moved.u, 640.0 + 25.0, 1e-6);
  EXPECT_NEAR(moved.v, 360.0, 1e-6);
  tilted = Orbit{};
  tilted.pitch_rad = 40.0 * kDeg;
  tilted.distance_m = 20.0;
  PanOrbit(&tilted, 0.0, 10.0, 1280);
  moved = Project(PoseFromOrbit(tilted), 90.0, 1280, 720, 0.0, 0.0);
  EXPECT_NEAR(moved.u, 640.0, 1e-6);
  EXPECT_NEAR(moved.v, 370.0, 0.5);

  // Orthographic straight down: metres per pixel, image right is the heading turned right.
  Orbit bird;
  bird.projection = OrbitProjection::kOrthographic;
  bird.pitch_rad = kOrbitMaxPitchRad;
  bird.metres_per_pixel = 0.02;
  PanOrbit(&bird, 100.0, 50.0, 1280);
  // Dragging right shows what lies left (+y); dragging down shows what lies ahead (+x).
  EXPECT_NEAR(bird.target_y_m, 2.0, 1e-12);
  EXPECT_NEAR(bird.target_x_m, 1.0, 1e-12);
}

}  // namespace
}  // namespace excaview::tools
