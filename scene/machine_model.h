// The machine: a URDF kinematic tree with meshes loaded by assimp, posed by forward kinematics.
//
// Frames (REP-103: x forward, y left, z up, metres, radians):
// - `root`: the URDF root link's frame (base_link for the zx200).
// - `base`: on the ground plane under the swing axis. base_from_root is a translation that puts
//   the swing axis on x = y = 0 and the lowest point of the links that do not turn with the swing
//   (the undercarriage, at zero joint angles) on z = 0. The swing axis must be +z in `root`.
// - `upper`: `base` turned by the swing angle about z (BaseFromUpper). The cameras and the dome
//   are fixed in it: links after the swing joint have a swing-independent `upper_from_link`,
//   links before it (the crawler) turn by -swing.
// - each link's URDF frame; `upper_from_link` places it.
#pragma once

#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "absl/status/statusor.h"
#include "scene/mesh.h"

namespace excaview::scene {

enum class JointType { kFixed, kRevolute, kContinuous, kPrismatic };

struct UrdfJoint {
  std::string name;
  JointType type = JointType::kFixed;
  std::string parent;
  std::string child;
  Eigen::Isometry3d parent_from_joint = Eigen::Isometry3d::Identity();  // <origin>
  Eigen::Vector3d axis = Eigen::Vector3d::UnitX();                      // unit, in joint frame
  double lower = 0.0;  // limits (radians or metres); only for revolute / prismatic
  double upper = 0.0;
};

struct UrdfVisual {
  Eigen::Isometry3d link_from_visual = Eigen::Isometry3d::Identity();
  std::string mesh_uri;  // as written, e.g. package://zx200_description/meshes/zx200-arm.dae
  Eigen::Vector3d scale = Eigen::Vector3d::Ones();
};

struct UrdfLink {
  std::string name;
  std::vector<UrdfVisual> visuals;  // mesh visuals only; primitive shapes are ignored
};

struct UrdfRobot {
  std::string name;
  std::vector<UrdfLink> links;
  std::vector<UrdfJoint> joints;
};

// Parses a URDF file. Errors name the file and the element that is wrong.
absl::StatusOr<UrdfRobot> ReadUrdf(const std::filesystem::path& path);

// Resolves `package://NAME/rest` against `package_dirs` (each a folder that contains NAME/),
// `file://` and relative paths against the URDF's folder.
absl::StatusOr<std::filesystem::path> ResolveMeshUri(
    const std::string& uri, const std::filesystem::path& urdf_dir,
    const std::vector<std::filesystem::path>& package_dirs);

// Joint angles for the machine's actuated joints, by joint name (radians; metres if prismatic).
using JointAngles = std::map<std::string, double>;

struct MachineOptions {
  std::filesystem::path urdf;
  // Where package://NAME/ is looked up: folders that contain NAME/. After these, the folder
  // holding the URDF's own package is tried: the parent of the nearest ancestor of the URDF's
  // folder with a package.xml, or without one the ROS layout NAME/urdf/file.urdf (X for
  // X/zx200_description/urdf/zx200.urdf either way).
  std::vector<std::filesystem::path> package_dirs;
  std::string swing_joint = "swing_joint";
  // Occluder hulls are the visual meshes inflated by this much (metres): seed 000 removes a
  // region larger than the real arm so that its rim never leaks into the view.
  float occluder_margin_m = 0.10f;
  // A joint angle outside its limits by more than this (radians; metres for prismatic joints)
  // is an error; within it, it is clamped to the limit (sensor noise at the end stops).
  double limit_tolerance_rad = 0.02;
};

struct MachineLink {
  std::string name;
  // Both empty for links without mesh visuals (base_link, the bucket tip frame): they stay in
  // links() so that their frames can be posed (e.g. a bucket-follow view on the tip).
  TriangleMesh visual;    // in the link frame, all URDF visuals merged
  TriangleMesh occluder;  // visual inflated by the margin, in the link frame
  // True when the link is rigidly attached to `upper` (no joint between them but fixed ones):
  // its pose in `upper` never changes, so its occlusion can be computed once.
  bool fixed_in_upper = false;
};

class MachineModel {
 public:
  static absl::StatusOr<MachineModel> Load(const MachineOptions& options);
  // No machine at all (a rig without `machine`, e.g. cameras on a car): no links, no joints.
  // Validate accepts only empty angles, UpperFromLinks returns nothing, so the renderer draws
  // the dome alone and no camera is ever occluded.
  static MachineModel None() { return MachineModel(); }

  // Every URDF link, parents before children (the root first), with or without meshes.
  const std::vector<MachineLink>& links() const { return links_; }
  // Index into links() of the link with this name, or -1.
  int LinkIndex(const std::string& name) const;
  // Actuated joints in chain order (swing first), with their limits: the non-fixed joints that
  // move at least one mesh. Validate requires an angle for each.
  const std::vector<UrdfJoint>& actuated_joints() const { return actuated_; }
  // Non-fixed joints that move no mesh (the zx200's bucket_end_joint, which only turns the tip
  // frame about its own origin). An angle may be given; if not, Validate fills in 0 clamped
  // into the limits. Nothing drawn depends on it.
  const std::vector<UrdfJoint>& passive_joints() const { return passive_; }
  const std::string& swing_joint() const { return swing_joint_; }
  const std::string& robot_name() const { return robot_.name; }  // the URDF <robot name>

  // Checks every actuated joint has a finite angle within limits (+ tolerance) and returns the
  // angles clamped into the limits, passive joints filled in. Errors name the joint:
  // missing, not finite, unknown or fixed (InvalidArgument); beyond the tolerance
  // (OutOfRange). Continuous joints take any finite angle.
  absl::StatusOr<JointAngles> Validate(const JointAngles& angles) const;

  // Forward kinematics: `upper_from_link` for every entry of links(), same order. Requires
  // validated angles (call Validate first at input boundaries); a joint missing from `angles`
  // is taken at 0.
  std::vector<Eigen::Isometry3d> UpperFromLinks(const JointAngles& angles) const;
  // `base_from_upper` for a swing angle: the rotation about the swing axis.
  static Eigen::Isometry3d BaseFromUpper(double swing_rad);
  // The fixed transform from the URDF root link's frame to `base` (ground under swing axis).
  const Eigen::Isometry3d& base_from_root() const { return base_from_root_; }
  // A pose in the middle of every joint range, continuous joints (the swing) at 0: a sane
  // default that passes Validate.
  JointAngles NeutralPose() const;

 private:
  std::vector<MachineLink> links_;
  std::vector<UrdfJoint> actuated_;
  std::vector<UrdfJoint> passive_;
  std::string swing_joint_;
  UrdfRobot robot_;
  Eigen::Isometry3d base_from_root_ = Eigen::Isometry3d::Identity();
  MachineOptions options_;

  // The kinematic tree, per entry of links_: the joint that makes it a child (index into
  // robot_.joints, -1 for the root) and its parent (index into links_, -1 for the root).
  std::vector<int> parent_joint_;
  std::vector<int> parent_link_;
  // True for links in the swing joint's subtree (they turn with the upper structure).
  std::vector<bool> turns_with_swing_;
};

}  // namespace excaview::scene
