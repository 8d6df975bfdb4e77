#include "tools/view_orbit.h"

#include <algorithm>
#include <cmath>

namespace excaview::tools {
namespace {

constexpr double kRadPerPx = 0.005;  // a 630 px drag turns the view half way round
constexpr double kZoomPerStep = 1.15;
// Below this, a vertical pixel covers so much ground near the horizon that a pan would jump.
constexpr double kMinPanSinPitch = 0.25;

double Clamp(double v, double lo, double hi) { return std::min(std::max(v, lo), hi); }

// The viewing direction of a body with this heading and pitch: Rz(yaw) * Ry(pitch) * x.
void Forward(double yaw, double pitch, double* fx, double* fy, double* fz) {
  *fx = std::cos(pitch) * std::cos(yaw);
  *fy = std::cos(pitch) * std::sin(yaw);
  *fz = -std::sin(pitch);
}

}  // namespace

BodyPose PoseFromOrbit(const Orbit& orbit) {
  double fx, fy, fz;
  Forward(orbit.yaw_rad, orbit.pitch_rad, &fx, &fy, &fz);
  BodyPose pose;
  pose.x_m = orbit.target_x_m - orbit.distance_m * fx;
  pose.y_m = orbit.target_y_m - orbit.distance_m * fy;
  pose.z_m = -orbit.distance_m * fz;
  pose.pitch_rad = orbit.pitch_rad;
  pose.yaw_rad = orbit.yaw_rad;
  return pose;
}

Orbit OrbitFromPose(const BodyPose& pose, OrbitProjection projection, double horizontal_fov_deg,
                    double metres_per_pixel) {
  Orbit orbit;
  orbit.projection = projection;
  orbit.horizontal_fov_deg = horizontal_fov_deg;
  orbit.metres_per_pixel = Clamp(metres_per_pixel, kOrbitMinMetresPerPixel, kOrbitMaxMetresPerPixel);
  orbit.yaw_rad = pose.yaw_rad;
  orbit.pitch_rad = Clamp(pose.pitch_rad, kOrbitMinPitchRad, kOrbitMaxPitchRad);
  // Along the (clamped) view ray to the ground; an eye at or below the ground keeps the
  // default distance so that the orbit still has a target ahead of it.
  const double height = pose.z_m;
  const double distance = height > 0.0 ? height / std::sin(orbit.pitch_rad) : orbit.distance_m;
  orbit.distance_m = Clamp(distance, kOrbitMinDistanceM, kOrbitMaxDistanceM);
  double fx, fy, fz;
  Forward(orbit.yaw_rad, orbit.pitch_rad, &fx, &fy, &fz);
  orbit.target_x_m = pose.x_m + orbit.distance_m * fx;
  orbit.target_y_m = pose.y_m + orbit.distance_m * fy;
  return orbit;
}

void RotateOrbit(Orbit* orbit, double dx_px, double dy_px) {
  orbit->yaw_rad = std::remainder(orbit->yaw_rad + dx_px * kRadPerPx, 2.0 * M_PI);
  orbit->pitch_rad = Clamp(orbit->pitch_rad + dy_px * kRadPerPx, kOrbitMinPitchRad, kOrbitMaxPitchRad);
}

void ZoomOrbit(Orbit* orbit, double steps) {
  const double factor = std::pow(kZoomPerStep, -steps);
  if (orbit->projection == OrbitProjection::kPinhole) {
    orbit->distance_m = Clamp(orbit->distance_m * factor, kOrbitMinDistanceM, kOrbitMaxDistanceM);
  } else {
    orbit->metres_per_pixel = Clamp(orbit->metres_per_pixel * factor, kOrbitMinMetresPerPixel, kOrbitMaxMetresPerPixel);
  }
}

void PanOrbit(Orbit* orbit, double dx_px, double dy_px, int width_px) {
  // Ground metres per image pixel at the target, across the view.
  const double across = orbit->projection == OrbitProjection::kPinhole
                            ? 2.0 * orbit->distance_m * std::tan(0.5 * orbit->horizontal_fov_deg * M_PI / 180.0) /
                                  std::max(width_px, 1)
                            : orbit->metres_per_pixel;
  // Up the image, the same pixel covers more ground the flatter the view looks.
  const double along = across / std::max(std::sin(orbit->pitch_rad), kMinPanSinPitch);
  const double c = std::cos(orbit->yaw_rad), s = std::sin(orbit->yaw_rad);
  // Image right on the ground is the heading turned right: (sin, -cos).
  orbit->target_x_m += -dx_px * across * s + dy_px * along * c;
  orbit->target_y_m += dx_px * across * c + dy_px * along * s;
}

}  // namespace excaview::tools
