#include "scene/machine_model.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <set>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace excaview::scene {
namespace {

// How far the swing axis may lean from the root's z axis. The upper frame is defined by a
// rotation about base z, so a leaning axis would make the crawler wobble in `upper`.
constexpr double kSwingAxisTolerance = 1e-4;  // radians

Eigen::Isometry3d JointMotion(const UrdfJoint& joint, double value) {
  Eigen::Isometry3d motion = Eigen::Isometry3d::Identity();
  switch (joint.type) {
    case JointType::kRevolute:
    case JointType::kContinuous:
      motion.linear() = Eigen::AngleAxisd(value, joint.axis).toRotationMatrix();
      break;
    case JointType::kPrismatic:
      motion.translation() = value * joint.axis;
      break;
    case JointType::kFixed:
      break;
  }
  return motion;
}

// The angle a passive joint takes when none is given: 0 where the limits allow it.
double PassiveDefault(const UrdfJoint& joint) {
  if (joint.type == JointType::kContinuous) return 0.0;
  return std::clamp(0.0, joint.lower, joint.upper);
}

std::vector<std::filesystem::path> PackageDirs(const MachineOptions& options) {
  std::vector<std::filesystem::path> dirs = options.package_dirs;
  const std::filesystem::path urdf_dir = std::filesystem::absolute(options.urdf).parent_path();
  for (std::filesystem::path dir = urdf_dir;; dir = dir.parent_path()) {
    if (std::filesystem::is_regular_file(dir / "package.xml")) {
      dirs.push_back(dir.parent_path());
      return dirs;
    }
    if (dir == dir.parent_path()) break;
  }
  dirs.push_back(urdf_dir.parent_path().parent_path());
  return dirs;
}

std::string JointNames(const std::vector<UrdfJoint>& joints) {
  return absl::StrJoin(joints, ", ", [](std::string* out, const UrdfJoint& joint) {
    absl::StrAppend(out, joint.name);
  });
}

}  // namespace

absl::StatusOr<MachineModel> MachineModel::Load(const MachineOptions& options) {
  const std::string file = options.urdf.string();
  if (!std::isfinite(options.occluder_margin_m) || options.occluder_margin_m < 0.0f) {
    return absl::InvalidArgumentError(
        absl::StrCat("occluder margin must be finite and >= 0, got ", options.occluder_margin_m));
  }
  if (!std::isfinite(options.limit_tolerance_rad) || options.limit_tolerance_rad < 0.0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "joint limit tolerance must be finite and >= 0, got ", options.limit_tolerance_rad));
  }
  absl::StatusOr<UrdfRobot> robot = ReadUrdf(options.urdf);
  if (!robot.ok()) return robot.status();

  MachineModel model;
  model.options_ = options;
  model.robot_ = *std::move(robot);
  model.swing_joint_ = options.swing_joint;
  const std::vector<UrdfLink>& urdf_links = model.robot_.links;
  const std::vector<UrdfJoint>& joints = model.robot_.joints;

  // Tree order, parents first. ReadUrdf has checked that the joints form one tree.
  std::map<std::string, int> urdf_link_index;
  for (size_t i = 0; i < urdf_links.size(); ++i)
    urdf_link_index[urdf_links[i].name] = static_cast<int>(i);
  std::multimap<int, int> child_joints;  // urdf link -> joints, in file order
  std::set<int> children;
  for (size_t j = 0; j < joints.size(); ++j) {
    child_joints.emplace(urdf_link_index.at(joints[j].parent), static_cast<int>(j));
    children.insert(urdf_link_index.at(joints[j].child));
  }
  int root = 0;
  while (children.count(root)) ++root;
  std::vector<int> order;  // urdf link indices
  std::vector<int> parent_joint;
  std::vector<int> parent_position;  // position in `order`
  std::function<void(int, int, int)> visit = [&](int link, int joint, int parent) {
    const int position = static_cast<int>(order.size());
    order.push_back(link);
    parent_joint.push_back(joint);
    parent_position.push_back(parent);
    auto [begin, end] = child_joints.equal_range(link);
    for (auto it = begin; it != end; ++it) {
      visit(urdf_link_index.at(joints[it->second].child), it->second, position);
    }
  };
  visit(root, -1, -1);
  model.parent_joint_ = parent_joint;
  model.parent_link_ = parent_position;
  const size_t num_links = order.size();

  // The swing joint and the links that turn with it.
  int swing = -1;
  for (size_t j = 0; j < joints.size(); ++j) {
    if (joints[j].name == options.swing_joint) swing = static_cast<int>(j);
  }
  if (swing < 0) {
    return absl::InvalidArgumentError(absl::StrCat(file, ": no swing joint '", options.swing_joint,
                                                   "' (joints: ", JointNames(joints), ")"));
  }
  if (joints[swing].type != JointType::kContinuous && joints[swing].type != JointType::kRevolute) {
    return absl::InvalidArgumentError(absl::StrCat(file, ": swing joint '", options.swing_joint,
                                                   "' must be revolute or continuous"));
  }
  model.turns_with_swing_.assign(num_links, false);
  for (size_t i = 0; i < num_links; ++i) {
    model.turns_with_swing_[i] =
        parent_joint[i] == swing ||
        (parent_position[i] >= 0 && model.turns_with_swing_[parent_position[i]]);
  }

  // Link frames at zero angles, for the swing axis and the ground.
  std::vector<Eigen::Isometry3d> root_from_link(num_links, Eigen::Isometry3d::Identity());
  for (size_t i = 1; i < num_links; ++i) {
    root_from_link[i] =
        root_from_link[parent_position[i]] * joints[parent_joint[i]].parent_from_joint;
  }
  int swing_parent = 0;
  while (order[swing_parent] != urdf_link_index.at(joints[swing].parent)) ++swing_parent;
  const Eigen::Isometry3d root_from_swing =
      root_from_link[swing_parent] * joints[swing].parent_from_joint;
  const Eigen::Vector3d swing_axis_in_root = root_from_swing.linear() * joints[swing].axis;
  if (swing_axis_in_root.z() < std::cos(kSwingAxisTolerance)) {
    return absl::InvalidArgumentError(
        absl::StrCat(file, ": swing joint '", options.swing_joint, "' turns about (",
                     swing_axis_in_root.x(), ", ", swing_axis_in_root.y(), ", ",
                     swing_axis_in_root.z(), ") in the root link's frame; it must turn about +z"));
  }

  // Meshes, merged per link in the link frame. A file used by several visuals is read once, and
  // the texture cache makes every link share one image.
  const std::vector<std::filesystem::path> package_dirs = PackageDirs(options);
  const std::filesystem::path urdf_dir = std::filesystem::absolute(options.urdf).parent_path();
  TextureCache textures;
  std::map<std::filesystem::path, TriangleMesh> mesh_files;
  model.links_.resize(num_links);
  for (size_t i = 0; i < num_links; ++i) {
    const UrdfLink& urdf_link = urdf_links[order[i]];
    MachineLink& link = model.links_[i];
    link.name = urdf_link.name;
    for (const UrdfVisual& visual : urdf_link.visuals) {
      const std::string where = absl::StrCat(file, ": link '", link.name, "': ");
      absl::StatusOr<std::filesystem::path> mesh_path =
          ResolveMeshUri(visual.mesh_uri, urdf_dir, package_dirs);
      if (!mesh_path.ok()) {
        return absl::Status(mesh_path.status().code(),
                            where + std::string(mesh_path.status().message()));
      }
      auto cached = mesh_files.find(*mesh_path);
      if (cached == mesh_files.end()) {
        absl::StatusOr<TriangleMesh> mesh = ReadMeshFile(*mesh_path, &textures);
        if (!mesh.ok())
          return absl::Status(mesh.status().code(), where + std::string(mesh.status().message()));
        cached = mesh_files.emplace(*mesh_path, *std::move(mesh)).first;
      }
      const Eigen::Affine3d link_from_mesh = visual.link_from_visual * Eigen::Scaling(visual.scale);
      if (absl::Status status =
              AppendMesh(cached->second, link_from_mesh.cast<float>(), &link.visual);
          !status.ok()) {
        return absl::InvalidArgumentError(where + std::string(status.message()));
      }
    }
    if (!link.visual.empty()) link.occluder = InflateMesh(link.visual, options.occluder_margin_m);
    link.fixed_in_upper =
        parent_joint[i] == swing ||
        (parent_position[i] >= 0 && model.links_[parent_position[i]].fixed_in_upper &&
         joints[parent_joint[i]].type == JointType::kFixed);
  }

  // The ground is under the undercarriage. A model without undercarriage meshes keeps the
  // root's origin on the ground, as ROS's base_link / base_footprint convention has it.
  double ground_z_in_root = std::numeric_limits<double>::infinity();
  for (size_t i = 0; i < num_links; ++i) {
    if (model.turns_with_swing_[i]) continue;
    for (const Eigen::Vector3f& p : model.links_[i].visual.positions) {
      ground_z_in_root = std::min(ground_z_in_root, (root_from_link[i] * p.cast<double>()).z());
    }
  }
  if (!std::isfinite(ground_z_in_root)) ground_z_in_root = 0.0;
  model.base_from_root_ = Eigen::Isometry3d::Identity();
  model.base_from_root_.translation() = Eigen::Vector3d(
      -root_from_swing.translation().x(), -root_from_swing.translation().y(), -ground_z_in_root);

  // Actuated joints: the swing first, then tree order; joints that move no mesh are passive.
  std::vector<bool> subtree_has_mesh(num_links, false);
  for (size_t i = num_links; i-- > 0;) {
    subtree_has_mesh[i] = subtree_has_mesh[i] || !model.links_[i].visual.empty();
    if (parent_position[i] >= 0 && subtree_has_mesh[i]) subtree_has_mesh[parent_position[i]] = true;
  }
  model.actuated_.push_back(joints[swing]);
  for (size_t i = 0; i < num_links; ++i) {
    if (parent_joint[i] < 0 || parent_joint[i] == swing) continue;
    const UrdfJoint& joint = joints[parent_joint[i]];
    if (joint.type == JointType::kFixed) continue;
    (subtree_has_mesh[i] ? model.actuated_ : model.passive_).push_back(joint);
  }
  return model;
}

int MachineModel::LinkIndex(const std::string& name) const {
  for (size_t i = 0; i < links_.size(); ++i) {
    if (links_[i].name == name) return static_cast<int>(i);
  }
  return -1;
}

absl::StatusOr<JointAngles> MachineModel::Validate(const JointAngles& angles) const {
  auto known = [this](const std::string& name) {
    for (const auto* joints : {&actuated_, &passive_}) {
      for (const UrdfJoint& joint : *joints) {
        if (joint.name == name) return true;
      }
    }
    return false;
  };
  for (const auto& [name, value] : angles) {
    if (known(name)) continue;
    for (const UrdfJoint& joint : robot_.joints) {
      if (joint.name == name) {
        return absl::InvalidArgumentError(
            absl::StrCat("joint '", name, "' is fixed and takes no angle"));
      }
    }
    return absl::InvalidArgumentError(
        absl::StrCat("unknown joint '", name, "' (actuated joints: ", JointNames(actuated_), ")"));
  }

  JointAngles out;
  for (const auto* joints : {&actuated_, &passive_}) {
    const bool passive = joints == &passive_;
    for (const UrdfJoint& joint : *joints) {
      auto it = angles.find(joint.name);
      if (it == angles.end()) {
        if (!passive) {
          return absl::InvalidArgumentError(
              absl::StrCat("no angle for actuated joint '", joint.name, "'"));
        }
        out[joint.name] = PassiveDefault(joint);
        continue;
      }
      const double value = it->second;
      if (!std::isfinite(value)) {
        return absl::InvalidArgumentError(
            absl::StrCat("joint '", joint.name, "': angle ", value, " is not finite"));
      }
      if (joint.type == JointType::kContinuous) {
        out[joint.name] = value;
        continue;
      }
      const double tolerance = options_.limit_tolerance_rad;
      if (value < joint.lower - tolerance || value > joint.upper + tolerance) {
        return absl::OutOfRangeError(absl::StrCat("joint '", joint.name, "': angle ", value,
                                                  " is outside its limits [", joint.lower, ", ",
                                                  joint.upper, "] by more than ", tolerance));
      }
      out[joint.name] = std::clamp(value, joint.lower, joint.upper);
    }
  }
  return out;
}

std::vector<Eigen::Isometry3d> MachineModel::UpperFromLinks(const JointAngles& angles) const {
  auto angle_of = [&angles](const std::string& name) {
    auto it = angles.find(name);
    return it == angles.end() ? 0.0 : it->second;
  };
  // One pass with the swing held at 0 gives base_from_link at swing 0, which is upper_from_link
  // for the links that turn with the swing (the swing axis is base z). The others do not depend
  // on the swing in `base`, and `upper` sees them turned by -swing.
  std::vector<Eigen::Isometry3d> frames(links_.size());
  for (size_t i = 0; i < links_.size(); ++i) {
    if (parent_joint_[i] < 0) {
      frames[i] = base_from_root_;
      continue;
    }
    const UrdfJoint& joint = robot_.joints[parent_joint_[i]];
    const double value = joint.name == swing_joint_ ? 0.0 : angle_of(joint.name);
    frames[i] = frames[parent_link_[i]] * joint.parent_from_joint * JointMotion(joint, value);
  }
  const Eigen::Isometry3d upper_from_base = BaseFromUpper(angle_of(swing_joint_)).inverse();
  for (size_t i = 0; i < links_.size(); ++i) {
    if (!turns_with_swing_[i]) frames[i] = upper_from_base * frames[i];
  }
  return frames;
}

Eigen::Isometry3d MachineModel::BaseFromUpper(double swing_rad) {
  Eigen::Isometry3d base_from_upper = Eigen::Isometry3d::Identity();
  base_from_upper.linear() =
      Eigen::AngleAxisd(swing_rad, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  return base_from_upper;
}

JointAngles MachineModel::NeutralPose() const {
  JointAngles pose;
  for (const UrdfJoint& joint : actuated_) {
    pose[joint.name] =
        joint.type == JointType::kContinuous ? 0.0 : 0.5 * (joint.lower + joint.upper);
  }
  for (const UrdfJoint& joint : passive_) pose[joint.name] = PassiveDefault(joint);
  return pose;
}

}  // namespace excaview::scene
