// Rigid transforms named by their frames.
//
// A transform is an Eigen::Isometry3d whose name says which way it maps: `cam_from_upper` maps
// a point in the upper frame to the camera frame, and transforms compose as
// `c_from_a = c_from_b * b_from_a`. This header only adds the constructors the project needs.
#pragma once

#include <Eigen/Geometry>

namespace excaview::calib {

// Roll, pitch, yaw (radians) as URDF and ROS define them: R = Rz(yaw) * Ry(pitch) * Rx(roll).
inline Eigen::Matrix3d RotationFromRpy(double roll, double pitch, double yaw) {
  return (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
          Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(roll, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

inline Eigen::Isometry3d IsometryFromXyzRpy(const Eigen::Vector3d& xyz, const Eigen::Vector3d& rpy) {
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.linear() = RotationFromRpy(rpy.x(), rpy.y(), rpy.z());
  t.translation() = xyz;
  return t;
}

// Inverse of RotationFromRpy (roll, pitch, yaw), for writing poses back to files.
Eigen::Vector3d RpyFromRotation(const Eigen::Matrix3d& rotation);

}  // namespace excaview::calib
