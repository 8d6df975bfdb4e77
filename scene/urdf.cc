// URDF reading: the subset the render server needs (links with mesh visuals, the joint tree).
#include <cmath>
#include <map>
#include <set>
#include <string>
#include <vector>

#include <tinyxml2.h>

#include "absl/status/status.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "calib/rigid.h"
#include "scene/machine_model.h"

namespace excaview::scene {
namespace {

using tinyxml2::XMLElement;

// Every error of one file starts with the file name and the element it is about.
class UrdfErrors {
 public:
  explicit UrdfErrors(const std::filesystem::path& path) : file_(path.string()) {}
  absl::Status Invalid(const std::string& where, const std::string& what) const {
    return absl::InvalidArgumentError(absl::StrCat(file_, ": ", where, ": ", what));
  }

 private:
  std::string file_;
};

absl::StatusOr<double> ParseNumber(const UrdfErrors& errors, const std::string& where,
                                   const char* attribute, const char* text) {
  double value = 0.0;
  if (!absl::SimpleAtod(text, &value) || !std::isfinite(value)) {
    return errors.Invalid(
        where, absl::StrCat("attribute '", attribute, "' is not a finite number: '", text, "'"));
  }
  return value;
}

// "x y z" with any whitespace between.
absl::StatusOr<Eigen::Vector3d> ParseVector3(const UrdfErrors& errors, const std::string& where,
                                             const char* attribute, const char* text) {
  const std::vector<absl::string_view> parts =
      absl::StrSplit(text, absl::ByAnyChar(" \t\r\n"), absl::SkipEmpty());
  Eigen::Vector3d out;
  bool ok = parts.size() == 3;
  for (size_t i = 0; ok && i < 3; ++i) {
    ok = absl::SimpleAtod(parts[i], &out[static_cast<int>(i)]) &&
         std::isfinite(out[static_cast<int>(i)]);
  }
  if (!ok) {
    return errors.Invalid(where, absl::StrCat("attribute '", attribute,
                                              "' must be three finite numbers, got '", text, "'"));
  }
  return out;
}

// Optional attribute with a default, as URDF defines most of them.
absl::StatusOr<Eigen::Vector3d> OptionalVector3(const UrdfErrors& errors, const std::string& where,
                                                const XMLElement* element, const char* attribute,
                                                const Eigen::Vector3d& fallback) {
  const char* text = element == nullptr ? nullptr : element->Attribute(attribute);
  if (text == nullptr) return fallback;
  return ParseVector3(errors, where, attribute, text);
}

// <origin xyz=".." rpy=".."/>, both optional (zero), rpy as URDF: R = Rz(y) Ry(p) Rx(r).
absl::StatusOr<Eigen::Isometry3d> ParseOrigin(const UrdfErrors& errors, const std::string& where,
                                              const XMLElement* parent) {
  const XMLElement* origin = parent->FirstChildElement("origin");
  if (origin == nullptr) return Eigen::Isometry3d::Identity();
  const std::string at = absl::StrCat(where, " <origin>");
  absl::StatusOr<Eigen::Vector3d> xyz =
      OptionalVector3(errors, at, origin, "xyz", Eigen::Vector3d::Zero());
  if (!xyz.ok()) return xyz.status();
  absl::StatusOr<Eigen::Vector3d> rpy =
      OptionalVector3(errors, at, origin, "rpy", Eigen::Vector3d::Zero());
  if (!rpy.ok()) return rpy.status();
  return calib::IsometryFromXyzRpy(*xyz, *rpy);
}

absl::StatusOr<UrdfLink> ParseLink(const UrdfErrors& errors, const XMLElement* element) {
  UrdfLink link;
  const char* name = element->Attribute("name");
  if (name == nullptr || *name == '\0') {
    return errors.Invalid(absl::StrCat("<link> on line ", element->GetLineNum()), "has no name");
  }
  link.name = name;
  const std::string where = absl::StrCat("link '", link.name, "'");
  for (const XMLElement* visual = element->FirstChildElement("visual"); visual != nullptr;
       visual = visual->NextSiblingElement("visual")) {
    const std::string at = absl::StrCat(where, " <visual> on line ", visual->GetLineNum());
    const XMLElement* geometry = visual->FirstChildElement("geometry");
    if (geometry == nullptr) return errors.Invalid(at, "has no <geometry>");
    const XMLElement* mesh = geometry->FirstChildElement("mesh");
    if (mesh == nullptr) continue;  // boxes, cylinders, spheres: markers, not machine surface
    UrdfVisual out;
    const char* filename = mesh->Attribute("filename");
    if (filename == nullptr || *filename == '\0')
      return errors.Invalid(at, "<mesh> has no filename");
    out.mesh_uri = filename;
    absl::StatusOr<Eigen::Isometry3d> origin = ParseOrigin(errors, at, visual);
    if (!origin.ok()) return origin.status();
    out.link_from_visual = *origin;
    absl::StatusOr<Eigen::Vector3d> scale = OptionalVector3(errors, absl::StrCat(at, " <mesh>"),
                                                            mesh, "scale", Eigen::Vector3d::Ones());
    if (!scale.ok()) return scale.status();
    if (scale->cwiseAbs().minCoeff() == 0.0) {
      return errors.Invalid(at, "<mesh> scale has a zero component");
    }
    out.scale = *scale;
    link.visuals.push_back(std::move(out));
  }
  return link;
}

absl::StatusOr<UrdfJoint> ParseJoint(const UrdfErrors& errors, const XMLElement* element) {
  UrdfJoint joint;
  const char* name = element->Attribute("name");
  if (name == nullptr || *name == '\0') {
    return errors.Invalid(absl::StrCat("<joint> on line ", element->GetLineNum()), "has no name");
  }
  joint.name = name;
  const std::string where = absl::StrCat("joint '", joint.name, "'");

  static const std::map<std::string, JointType> kTypes = {{"fixed", JointType::kFixed},
                                                          {"revolute", JointType::kRevolute},
                                                          {"continuous", JointType::kContinuous},
                                                          {"prismatic", JointType::kPrismatic}};
  const char* type = element->Attribute("type");
  if (type == nullptr) return errors.Invalid(where, "has no type");
  auto it = kTypes.find(type);
  if (it == kTypes.end()) {
    return errors.Invalid(where, absl::StrCat("type '", type,
                                              "' is not supported (fixed, revolute, continuous, "
                                              "prismatic)"));
  }
  joint.type = it->second;

  for (auto [tag, target] : {std::pair<const char*, std::string*>{"parent", &joint.parent},
                             std::pair<const char*, std::string*>{"child", &joint.child}}) {
    const XMLElement* link = element->FirstChildElement(tag);
    const char* link_name = link == nullptr ? nullptr : link->Attribute("link");
    if (link_name == nullptr || *link_name == '\0') {
      return errors.Invalid(where, absl::StrCat("has no <", tag, " link=\"...\"/>"));
    }
    *target = link_name;
  }

  absl::StatusOr<Eigen::Isometry3d> origin = ParseOrigin(errors, where, element);
  if (!origin.ok()) return origin.status();
  joint.parent_from_joint = *origin;

  if (joint.type == JointType::kFixed) return joint;

  absl::StatusOr<Eigen::Vector3d> axis =
      OptionalVector3(errors, absl::StrCat(where, " <axis>"), element->FirstChildElement("axis"),
                      "xyz", Eigen::Vector3d::UnitX());
  if (!axis.ok()) return axis.status();
  if (axis->norm() < 1e-9) return errors.Invalid(where, "<axis> is zero");
  joint.axis = axis->normalized();

  if (joint.type == JointType::kContinuous) return joint;  // a <limit> only bounds effort here
  const XMLElement* limit = element->FirstChildElement("limit");
  if (limit == nullptr) {
    return errors.Invalid(where, "a revolute or prismatic joint needs a <limit>");
  }
  const std::string at = absl::StrCat(where, " <limit>");
  // URDF: missing lower/upper default to 0.
  for (auto [attribute, target] : {std::pair<const char*, double*>{"lower", &joint.lower},
                                   std::pair<const char*, double*>{"upper", &joint.upper}}) {
    const char* text = limit->Attribute(attribute);
    if (text == nullptr) continue;
    absl::StatusOr<double> value = ParseNumber(errors, at, attribute, text);
    if (!value.ok()) return value.status();
    *target = *value;
  }
  if (joint.lower > joint.upper) {
    return errors.Invalid(at, absl::StrCat("lower ", joint.lower, " is above upper ", joint.upper));
  }
  return joint;
}

// A URDF is a tree: every link but one (the root) is the child of exactly one joint, and every
// link is reachable from the root.
absl::Status CheckTree(const UrdfErrors& errors, const UrdfRobot& robot) {
  std::set<std::string> links;
  for (const UrdfLink& link : robot.links) {
    if (!links.insert(link.name).second) {
      return errors.Invalid(absl::StrCat("link '", link.name, "'"), "defined twice");
    }
  }
  std::set<std::string> joint_names;
  std::map<std::string, std::string> parent_joint;  // child link -> joint
  std::multimap<std::string, std::string> children;
  for (const UrdfJoint& joint : robot.joints) {
    const std::string where = absl::StrCat("joint '", joint.name, "'");
    if (!joint_names.insert(joint.name).second) return errors.Invalid(where, "defined twice");
    for (const std::string* link : {&joint.parent, &joint.child}) {
      if (!links.count(*link)) {
        return errors.Invalid(where, absl::StrCat("references unknown link '", *link, "'"));
      }
    }
    if (joint.parent == joint.child) return errors.Invalid(where, "connects a link to itself");
    auto [it, inserted] = parent_joint.emplace(joint.child, joint.name);
    if (!inserted) {
      return errors.Invalid(where,
                            absl::StrCat("link '", joint.child, "' is already the child of joint '",
                                         it->second, "'"));
    }
    children.emplace(joint.parent, joint.child);
  }
  std::vector<std::string> roots;
  for (const UrdfLink& link : robot.links) {
    if (!parent_joint.count(link.name)) roots.push_back(link.name);
  }
  if (roots.size() != 1) {
    return errors.Invalid(
        "<robot>", roots.empty()
                       ? std::string("the joints form a cycle (no root link)")
                       : absl::StrCat("more than one root link: ", absl::StrJoin(roots, ", ")));
  }
  std::set<std::string> reached;
  std::vector<std::string> stack = {roots.front()};
  while (!stack.empty()) {
    const std::string link = stack.back();
    stack.pop_back();
    reached.insert(link);
    auto [begin, end] = children.equal_range(link);
    for (auto it = begin; it != end; ++it) stack.push_back(it->second);
  }
  if (reached.size() != links.size()) {
    return errors.Invalid("<robot>",
                          "the joints form a cycle: some links are not reachable from the "
                          "root link '" +
                              roots.front() + "'");
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<UrdfRobot> ReadUrdf(const std::filesystem::path& path) {
  const UrdfErrors errors(path);
  if (!std::filesystem::is_regular_file(path)) {
    return absl::NotFoundError(absl::StrCat("URDF file not found: ", path.string()));
  }
  tinyxml2::XMLDocument document;
  if (document.LoadFile(path.string().c_str()) != tinyxml2::XML_SUCCESS) {
    return absl::InvalidArgumentError(
        absl::StrCat(path.string(), ": not readable as XML: ", document.ErrorStr()));
  }
  const XMLElement* root = document.RootElement();
  if (root == nullptr || std::string(root->Name()) != "robot") {
    return errors.Invalid("root element", absl::StrCat("is <", root == nullptr ? "" : root->Name(),
                                                       ">, expected <robot>"));
  }
  UrdfRobot robot;
  if (const char* name = root->Attribute("name")) robot.name = name;
  for (const XMLElement* element = root->FirstChildElement("link"); element != nullptr;
       element = element->NextSiblingElement("link")) {
    absl::StatusOr<UrdfLink> link = ParseLink(errors, element);
    if (!link.ok()) return link.status();
    robot.links.push_back(*std::move(link));
  }
  for (const XMLElement* element = root->FirstChildElement("joint"); element != nullptr;
       element = element->NextSiblingElement("joint")) {
    absl::StatusOr<UrdfJoint> joint = ParseJoint(errors, element);
    if (!joint.ok()) return joint.status();
    robot.joints.push_back(*std::move(joint));
  }
  if (robot.links.empty()) return errors.Invalid("<robot>", "has no <link>");
  if (absl::Status status = CheckTree(errors, robot); !status.ok()) return status;
  return robot;
}

absl::StatusOr<std::filesystem::path> ResolveMeshUri(
    const std::string& uri, const std::filesystem::path& urdf_dir,
    const std::vector<std::filesystem::path>& package_dirs) {
  constexpr absl::string_view kPackage = "package://";
  constexpr absl::string_view kFile = "file://";
  absl::string_view rest = uri;
  if (absl::ConsumePrefix(&rest, kPackage)) {
    const size_t slash = rest.find('/');
    if (slash == absl::string_view::npos || slash == 0 || slash + 1 == rest.size()) {
      return absl::InvalidArgumentError(
          absl::StrCat("mesh URI '", uri, "': expected package://NAME/path"));
    }
    const std::string package(rest.substr(0, slash));
    const std::filesystem::path relative(std::string(rest.substr(slash + 1)));
    std::vector<std::string> searched;
    for (const std::filesystem::path& dir : package_dirs) {
      const std::filesystem::path candidate = dir / package / relative;
      if (std::filesystem::is_regular_file(candidate)) return candidate;
      searched.push_back(dir.string());
    }
    return absl::NotFoundError(absl::StrCat(
        "mesh URI '", uri, "': no package folder '", package, "' holding '", relative.string(),
        "' in the package dirs [", absl::StrJoin(searched, ", "), "]"));
  }
  std::filesystem::path file;
  if (absl::ConsumePrefix(&rest, kFile)) {
    file = std::string(rest);
  } else if (absl::StrContains(uri, "://")) {
    return absl::InvalidArgumentError(absl::StrCat(
        "mesh URI '", uri, "': only package://, file:// and plain paths are supported"));
  } else {
    file = uri;
  }
  if (file.is_relative()) file = urdf_dir / file;
  if (!std::filesystem::is_regular_file(file)) {
    return absl::NotFoundError(
        absl::StrCat("mesh URI '", uri, "': file not found: ", file.string()));
  }
  return file;
}

}  // namespace excaview::scene
