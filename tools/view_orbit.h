// The interactive window's virtual camera: a viewpoint orbiting a target point on the ground,
// steered by the mouse, turned into the explicit pose of a ViewRequest.
//
// Frames follow REP-103 (x forward, y left, z up); the ground is z = 0. The pose is that of a
// body whose x axis is the viewing direction, rotation Rz(yaw) * Ry(pitch) * Rx(roll), as
// ViewPose (proto/excaview/v1/excaview.proto) spells it. An orbit never rolls, so the horizon
// stays level. Everything here is a pure function of its arguments: no gRPC, no window.
#pragma once

namespace excaview::tools {

// A body pose: position in metres, roll / pitch / yaw in radians (positive pitch looks down).
struct BodyPose {
  double x_m = 0.0, y_m = 0.0, z_m = 0.0;
  double roll_rad = 0.0, pitch_rad = 0.0, yaw_rad = 0.0;
};

enum class OrbitProjection { kPinhole, kOrthographic };

// Limits that keep an orbit a view the daemon renders and an operator can steer back from.
inline constexpr double kOrbitMinPitchRad = 0.035;      // 2 degrees below the horizon
inline constexpr double kOrbitMaxPitchRad = 1.5707963267948966;  // straight down
inline constexpr double kOrbitMinDistanceM = 1.0;
inline constexpr double kOrbitMaxDistanceM = 80.0;
inline constexpr double kOrbitMinMetresPerPixel = 0.002;
inline constexpr double kOrbitMaxMetresPerPixel = 0.5;

struct Orbit {
  OrbitProjection projection = OrbitProjection::kPinhole;
  // The point looked at, on the ground.
  double target_x_m = 0.0, target_y_m = 0.0;
  // Heading of the view (0 looks along +x, positive turns left) and its angle below the
  // horizon (pi/2 looks straight down, with the heading pointing up in the image).
  double yaw_rad = 0.0;
  double pitch_rad = 0.5;
  // Eye to target along the view. For an orthographic view it only places the image plane
  // (rays start there), so it must keep the eye inside the dome and above the machine.
  double distance_m = 15.0;
  double horizontal_fov_deg = 90.0;  // pinhole
  double metres_per_pixel = 0.02;    // orthographic
};

// The eye at distance_m from the target, opposite the viewing direction.
BodyPose PoseFromOrbit(const Orbit& orbit);

// The orbit that shows what `pose` shows: its heading and pitch (clamped into the limits), and
// as target the point where its view ray meets the ground. A view ray that misses the ground
// (level or upward) is taken at the smallest pitch instead. Roll is dropped.
Orbit OrbitFromPose(const BodyPose& pose, OrbitProjection projection, double horizontal_fov_deg,
                    double metres_per_pixel);

// Mouse steering, in window pixels. Each keeps the orbit within the limits above.
// Dragging right turns the view about the target's vertical (yaw grows); dragging down looks
// more steeply down (pitch grows).
void RotateOrbit(Orbit* orbit, double dx_px, double dy_px);
// Steps > 0 zoom in: the eye closer (pinhole) or fewer metres per pixel (orthographic), by a
// factor of 1.15 per step.
void ZoomOrbit(Orbit* orbit, double steps);
// Moves the target on the ground so that the ground under the cursor follows a drag of
// (dx, dy) pixels in a view `width_px` wide.
void PanOrbit(Orbit* orbit, double dx_px, double dy_px, int width_px);

}  // namespace excaview::tools
