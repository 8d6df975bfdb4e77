// Rays through the pixel centres of a view, in the upper frame and in floats.
//
// Every drawing path (the dome traced or rasterised, the machine, the depth mesh) builds its
// rays here, so that a pixel asks the same question of every surface and their distances can
// be compared: a direction is a unit vector (pinhole: from the eye; orthographic: the view's
// z axis from a point on its image plane), so distances along it are metres.
#pragma once

#include <Eigen/Geometry>

#include "scene/virtual_camera.h"

namespace excaview::scene {

struct PixelRays {
  PixelRays(const VirtualCamera& view, const Eigen::Isometry3d& upper_from_view)
      : width(view.width), height(view.height), pinhole(view.projection == Projection::kPinhole),
        focal(pinhole ? static_cast<float>(view.FocalPx()) : 0.0f), mpp(static_cast<float>(view.metres_per_pixel)),
        cx(0.5f * view.width), cy(0.5f * view.height), rot(upper_from_view.linear().cast<float>()),
        trans(upper_from_view.translation().cast<float>()) {}

  // The ray of continuous pixel position (px, py); pixel (x, y)'s centre is (x + 0.5, y + 0.5).
  void RayAt(float px, float py, Eigen::Vector3f* origin, Eigen::Vector3f* dir) const {
    const float u = px - cx, v = py - cy;
    if (pinhole) {
      *origin = trans;
      *dir = (rot * Eigen::Vector3f(u, v, focal)).normalized();
    } else {
      *origin = rot * Eigen::Vector3f(u * mpp, v * mpp, 0.0f) + trans;
      *dir = rot.col(2);
    }
  }
  void Ray(int x, int y, Eigen::Vector3f* origin, Eigen::Vector3f* dir) const {
    RayAt(static_cast<float>(x) + 0.5f, static_cast<float>(y) + 0.5f, origin, dir);
  }
  // How wide one pixel is, in metres, across a ray at distance t (a pinhole's on its axis;
  // off the axis a pixel is slightly narrower): what a surface there is sampled at.
  float Footprint(float t) const { return pinhole ? t / focal : mpp; }

  int width, height;
  bool pinhole;
  float focal, mpp, cx, cy;
  Eigen::Matrix3f rot;
  Eigen::Vector3f trans;
};

}  // namespace excaview::scene
