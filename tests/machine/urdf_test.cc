#include <cmath>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "scene/machine_model.h"
#include "test_util.h"

namespace excaview::scene {
namespace {

using ::testing::HasSubstr;
using testing::ScratchDir;
using testing::WriteFile;
using testing::Zx200Urdf;

const UrdfJoint* FindJoint(const UrdfRobot& robot, const std::string& name) {
  for (const UrdfJoint& joint : robot.joints) {
    if (joint.name == name) return &joint;
  }
  return nullptr;
}

const UrdfLink* FindLink(const UrdfRobot& robot, const std::string& name) {
  for (const UrdfLink& link : robot.links) {
    if (link.name == name) return &link;
  }
  return nullptr;
}

TEST(ReadUrdf, Zx200HasTheDocumentedChainAndLimits) {
  absl::StatusOr<UrdfRobot> robot = ReadUrdf(Zx200Urdf());
  ASSERT_TRUE(robot.ok()) << robot.status();
  EXPECT_EQ(robot->name, "zx200");
  EXPECT_EQ(robot->links.size(), 7u);
  ASSERT_EQ(robot->joints.size(), 6u);

  struct Expected {
    const char* name;
    JointType type;
    const char* parent;
    const char* child;
    Eigen::Vector3d axis;
    double lower, upper;
  };
  const Expected expected[] = {
      {"base_joint", JointType::kFixed, "base_link", "track_link", Eigen::Vector3d::UnitX(), 0, 0},
      {"swing_joint", JointType::kContinuous, "track_link", "body_link", Eigen::Vector3d::UnitZ(),
       0, 0},
      {"boom_joint", JointType::kRevolute, "body_link", "boom_link", Eigen::Vector3d::UnitY(),
       -1.137, -0.1},
      {"arm_joint", JointType::kRevolute, "boom_link", "arm_link", Eigen::Vector3d::UnitY(), 0.594,
       2.687},
      {"bucket_joint", JointType::kRevolute, "arm_link", "bucket_link", Eigen::Vector3d::UnitY(),
       -0.622, 2.372},
      {"bucket_end_joint", JointType::kRevolute, "bucket_link", "bucket_end_link",
       Eigen::Vector3d::UnitX(), -3.14, 3.14},
  };
  for (const Expected& e : expected) {
    SCOPED_TRACE(e.name);
    const UrdfJoint* joint = FindJoint(*robot, e.name);
    ASSERT_NE(joint, nullptr);
    EXPECT_EQ(joint->type, e.type);
    EXPECT_EQ(joint->parent, e.parent);
    EXPECT_EQ(joint->child, e.child);
    EXPECT_TRUE(joint->axis.isApprox(e.axis)) << joint->axis.transpose();
    EXPECT_DOUBLE_EQ(joint->lower, e.lower);
    EXPECT_DOUBLE_EQ(joint->upper, e.upper);
  }

  // Origins: the boom pivot sits 0.837 m above the swing joint and is pitched by 32.0357 deg.
  const UrdfJoint* boom = FindJoint(*robot, "boom_joint");
  EXPECT_TRUE(
      boom->parent_from_joint.translation().isApprox(Eigen::Vector3d(0.22767, -0.040187, 0.83669)));
  const Eigen::AngleAxisd boom_pitch(boom->parent_from_joint.linear());
  EXPECT_NEAR(boom_pitch.angle(), 32.0357 * M_PI / 180.0, 1e-8);
  EXPECT_TRUE(boom_pitch.axis().isApprox(Eigen::Vector3d::UnitY()));
  const UrdfJoint* bucket = FindJoint(*robot, "bucket_joint");
  // A negative pitch: rotation about -y.
  EXPECT_NEAR(Eigen::AngleAxisd(bucket->parent_from_joint.linear()).angle(), 9.20083 * M_PI / 180.0,
              1e-8);
  EXPECT_LT(Eigen::AngleAxisd(bucket->parent_from_joint.linear()).axis().y(), 0.0);

  // Mesh visuals: five links carry one each; base_link has none, the tip only a box.
  const UrdfLink* arm = FindLink(*robot, "arm_link");
  ASSERT_NE(arm, nullptr);
  ASSERT_EQ(arm->visuals.size(), 1u);
  EXPECT_EQ(arm->visuals[0].mesh_uri, "package://zx200_description/meshes/zx200-arm.dae");
  EXPECT_TRUE(arm->visuals[0].scale.isApprox(Eigen::Vector3d::Ones()));
  EXPECT_TRUE(FindLink(*robot, "base_link")->visuals.empty());
  EXPECT_TRUE(FindLink(*robot, "bucket_end_link")->visuals.empty());
}

// A minimal two-link robot with one joint; `joint_body` and `link_extra` are spliced in.
std::string TwoLinkUrdf(const std::string& joint, const std::string& extra = "") {
  return R"(<?xml version="1.0"?>
<robot name="test">
  <link name="a"/>
  <link name="b"/>
  )" + extra +
         "\n  " + joint + "\n</robot>\n";
}

absl::Status ReadText(const std::string& text) {
  const std::filesystem::path path = WriteFile(ScratchDir() / "robot.urdf", text);
  return ReadUrdf(path).status();
}

TEST(ReadUrdf, ParsesVisualOriginScaleAndNormalisesAxis) {
  const std::filesystem::path path = WriteFile(ScratchDir() / "robot.urdf", R"(<robot name="r">
  <link name="a">
    <visual>
      <origin xyz="1 2 3" rpy="0 0 1.5707963267948966"/>
      <geometry><mesh filename="meshes/a.stl" scale="0.001	0.001
        0.001"/></geometry>
    </visual>
    <visual><geometry><box size="1 1 1"/></geometry></visual>
  </link>
  <link name="b"/>
  <joint name="j" type="prismatic">
    <parent link="a"/><child link="b"/>
    <axis xyz="0 3 4"/>
    <limit lower="-0.5" upper="2" effort="1" velocity="1"/>
  </joint>
</robot>)");
  absl::StatusOr<UrdfRobot> robot = ReadUrdf(path);
  ASSERT_TRUE(robot.ok()) << robot.status();
  ASSERT_EQ(robot->links[0].visuals.size(), 1u);  // the box is not a mesh
  const UrdfVisual& visual = robot->links[0].visuals[0];
  EXPECT_EQ(visual.mesh_uri, "meshes/a.stl");
  EXPECT_TRUE(visual.scale.isApprox(Eigen::Vector3d::Constant(0.001)));
  EXPECT_TRUE(visual.link_from_visual.translation().isApprox(Eigen::Vector3d(1, 2, 3)));
  // yaw 90 deg: x goes to y.
  EXPECT_TRUE((visual.link_from_visual.linear() * Eigen::Vector3d::UnitX())
                  .isApprox(Eigen::Vector3d::UnitY()));
  const UrdfJoint& joint = robot->joints[0];
  EXPECT_EQ(joint.type, JointType::kPrismatic);
  EXPECT_TRUE(joint.axis.isApprox(Eigen::Vector3d(0, 0.6, 0.8)));
  EXPECT_DOUBLE_EQ(joint.lower, -0.5);
  EXPECT_DOUBLE_EQ(joint.upper, 2.0);
}

TEST(ReadUrdf, MissingFileIsNotFound) {
  absl::StatusOr<UrdfRobot> robot = ReadUrdf(ScratchDir() / "nope.urdf");
  EXPECT_EQ(robot.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(robot.status().message(), HasSubstr("nope.urdf"));
}

struct BadUrdf {
  std::string name;
  std::string text;
  std::string message;  // the error must contain this
};

class ReadUrdfErrors : public ::testing::TestWithParam<BadUrdf> {};

TEST_P(ReadUrdfErrors, NameTheFileAndTheProblem) {
  const absl::Status status = ReadText(GetParam().text);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << status;
  EXPECT_THAT(status.message(), HasSubstr("robot.urdf"));
  EXPECT_THAT(status.message(), HasSubstr(GetParam().message));
}

const std::string kRevolute =
    R"(<joint name="j" type="revolute"><parent link="a"/><child link="b"/>)";

INSTANTIATE_TEST_SUITE_P(
    Cases, ReadUrdfErrors,
    ::testing::Values(
        BadUrdf{"Garbage", "this is not xml <<<", "not readable as XML"},
        BadUrdf{"NotARobot", "<sdf><model/></sdf>", "is <sdf>, expected <robot>"},
        BadUrdf{"JointWithoutParent",
                TwoLinkUrdf(R"(<joint name="j" type="fixed"><child link="b"/></joint>)"),
                "joint 'j': has no <parent"},
        BadUrdf{"UnknownLink",
                TwoLinkUrdf(
                    R"(<joint name="j" type="fixed"><parent link="a"/><child link="c"/></joint>)"),
                "joint 'j': references unknown link 'c'"},
        BadUrdf{"RevoluteWithoutLimit", TwoLinkUrdf(kRevolute + "</joint>"),
                "joint 'j': a revolute or prismatic joint needs a <limit>"},
        BadUrdf{"MalformedLimit",
                TwoLinkUrdf(kRevolute + R"(<limit lower="-1x" upper="1"/></joint>)"),
                "'lower' is not a finite number: '-1x'"},
        BadUrdf{"NanLimit", TwoLinkUrdf(kRevolute + R"(<limit lower="nan" upper="1"/></joint>)"),
                "'lower' is not a finite number"},
        BadUrdf{"LimitsReversed",
                TwoLinkUrdf(kRevolute + R"(<limit lower="1" upper="-1"/></joint>)"),
                "lower 1 is above upper -1"},
        BadUrdf{
            "MalformedOrigin",
            TwoLinkUrdf(kRevolute + R"(<origin xyz="1 2"/><limit lower="0" upper="1"/></joint>)"),
            "'xyz' must be three finite numbers, got '1 2'"},
        BadUrdf{
            "ZeroAxis",
            TwoLinkUrdf(kRevolute + R"(<axis xyz="0 0 0"/><limit lower="0" upper="1"/></joint>)"),
            "joint 'j': <axis> is zero"},
        BadUrdf{
            "UnsupportedType",
            TwoLinkUrdf(
                R"(<joint name="j" type="floating"><parent link="a"/><child link="b"/></joint>)"),
            "type 'floating' is not supported"},
        BadUrdf{
            "TwoParents",
            TwoLinkUrdf(R"(<joint name="j" type="fixed"><parent link="a"/><child link="b"/></joint>
                   <joint name="k" type="fixed"><parent link="c"/><child link="b"/></joint>)",
                        R"(<link name="c"/>)"),
            "link 'b' is already the child of joint 'j'"},
        BadUrdf{"TwoRoots", TwoLinkUrdf(""), "more than one root link: a, b"},
        BadUrdf{
            "MeshWithoutFilename",
            R"(<robot name="r"><link name="a"><visual><geometry><mesh/></geometry></visual></link></robot>)",
            "link 'a' <visual> on line 1: <mesh> has no filename"}),
    [](const ::testing::TestParamInfo<BadUrdf>& case_info) { return case_info.param.name; });

TEST(ResolveMeshUri, PackageFileAndRelativePaths) {
  const std::filesystem::path dir = ScratchDir();
  WriteFile(dir / "share/pkg/meshes/a.dae", "x");
  WriteFile(dir / "robot/meshes/b.stl", "x");
  const std::filesystem::path urdf_dir = dir / "robot";
  const std::vector<std::filesystem::path> package_dirs = {dir / "empty", dir / "share"};

  absl::StatusOr<std::filesystem::path> a =
      ResolveMeshUri("package://pkg/meshes/a.dae", urdf_dir, package_dirs);
  ASSERT_TRUE(a.ok()) << a.status();
  EXPECT_EQ(*a, dir / "share/pkg/meshes/a.dae");

  absl::StatusOr<std::filesystem::path> b = ResolveMeshUri("meshes/b.stl", urdf_dir, package_dirs);
  ASSERT_TRUE(b.ok()) << b.status();
  EXPECT_EQ(*b, urdf_dir / "meshes/b.stl");

  const std::string absolute = (urdf_dir / "meshes/b.stl").string();
  absl::StatusOr<std::filesystem::path> c = ResolveMeshUri("file://" + absolute, dir, {});
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(*c, absolute);

  absl::StatusOr<std::filesystem::path> missing =
      ResolveMeshUri("package://other/meshes/a.dae", urdf_dir, package_dirs);
  EXPECT_EQ(missing.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(missing.status().message(), HasSubstr("'other'"));
  EXPECT_THAT(missing.status().message(), HasSubstr((dir / "share").string()));

  EXPECT_EQ(ResolveMeshUri("package://pkg", urdf_dir, package_dirs).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ResolveMeshUri("http://example.com/a.dae", urdf_dir, package_dirs).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ResolveMeshUri("meshes/none.stl", urdf_dir, package_dirs).status().code(),
            absl::StatusCode::kNotFound);
}

}  // namespace
}  // namespace excaview::scene
