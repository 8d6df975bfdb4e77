#include <cmath>
#include <numbers>
#include <random>

#include <gtest/gtest.h>

#include "calib/rigid.h"

namespace excaview::calib {
namespace {

constexpr double kPi = std::numbers::pi;

TEST(RigidTest, RpyFromRotationInvertsRotationFromRpy) {
  std::mt19937 rng(42);
  std::uniform_real_distribution<double> angle(-kPi, kPi);
  std::uniform_real_distribution<double> pitch(-0.5 * kPi + 1e-3, 0.5 * kPi - 1e-3);
  for (int i = 0; i < 10000; ++i) {
    const Eigen::Vector3d rpy(angle(rng), pitch(rng), angle(rng));
    const Eigen::Vector3d back = RpyFromRotation(RotationFromRpy(rpy.x(), rpy.y(), rpy.z()));
    ASSERT_NEAR((back - rpy).norm(), 0.0, 1e-9) << rpy.transpose();
  }
}

TEST(RigidTest, RotationFromRpyMatchesUrdfOrder) {
  // Fixed-axis roll about x, then pitch about y, then yaw about z.
  const Eigen::Matrix3d r = RotationFromRpy(0.3, 0.0, 0.0) * Eigen::Matrix3d::Identity();
  EXPECT_NEAR((RotationFromRpy(0.0, 0.0, 0.5) * RotationFromRpy(0.0, 0.4, 0.0) * r -
               RotationFromRpy(0.3, 0.4, 0.5))
                  .norm(),
              0.0, 1e-15);
  EXPECT_NEAR((RotationFromRpy(0.0, 0.0, kPi / 2) * Eigen::Vector3d::UnitX() -
               Eigen::Vector3d::UnitY())
                  .norm(),
              0.0, 1e-15);
}

TEST(RigidTest, RpyFromRotationReproducesAnyRotation) {
  // Including gimbal lock, where roll and yaw are not separable but the rotation must survive.
  std::mt19937 rng(1);
  std::normal_distribution<double> normal;
  for (int i = 0; i < 2000; ++i) {
    const Eigen::Matrix3d r =
        Eigen::Quaterniond(normal(rng), normal(rng), normal(rng), normal(rng)).normalized()
            .toRotationMatrix();
    const Eigen::Vector3d rpy = RpyFromRotation(r);
    ASSERT_NEAR((RotationFromRpy(rpy.x(), rpy.y(), rpy.z()) - r).norm(), 0.0, 1e-12);
  }
  for (double p : {kPi / 2, -kPi / 2}) {
    const Eigen::Matrix3d r = RotationFromRpy(0.7, p, -1.1);
    const Eigen::Vector3d rpy = RpyFromRotation(r);
    EXPECT_NEAR(rpy.y(), p, 1e-12);
    EXPECT_NEAR((RotationFromRpy(rpy.x(), rpy.y(), rpy.z()) - r).norm(), 0.0, 1e-12);
  }
}

TEST(RigidTest, IsometryFromXyzRpyMapsChildToParent) {
  const Eigen::Isometry3d parent_from_child =
      IsometryFromXyzRpy({1.0, 2.0, 3.0}, {0.0, 0.0, kPi / 2});
  EXPECT_NEAR((parent_from_child * Eigen::Vector3d::UnitX() - Eigen::Vector3d(1.0, 3.0, 3.0))
                  .norm(),
              0.0, 1e-15);
}

}  // namespace
}  // namespace excaview::calib
