// The rig file's optional `rgbd` section: read, validated with file and line, written back.
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "calib/calib_io.h"
#include "rig_file_fixture.h"
#include "calib/rigid.h"
#include "scene/rig.h"

namespace excaview::scene {
namespace {

namespace fs = std::filesystem;

constexpr char kRigWithoutRgbd[] = R"(machine:
  urdf: zx200/urdf/zx200.urdf
cameras:
  - id: front
    model: ocam
    file: cams/a.txt
    upper_from_cam: {xyz: [1.5, 0.5, 2.5], rpy_deg: [-130, 0, -90]}
)";

constexpr char kRgbd[] = R"(rgbd:
  id: stick
  link: arm_link
  arm_from_sensor: {xyz: [1.0, 0.45, 0.7], rpy_deg: [-25, -17, -90]}
  pinhole: {fx: 457, fy: 458, cx: 320.5, cy: 239.5, width: 640, height: 480}
  rate_hz: 30
  depth_range_m: [0.4, 8]
  mesh: {step: 4, jump_abs_m: 0.08, jump_rel_per_px: 0.02, max_joint_skew_ms: 25, keep_ms: 500}
)";

using RgbdRigTest = RigFileTest;

TEST_F(RgbdRigTest, SectionIsOptional) {
  auto rig = ReadRig(Write("plain.yaml", kRigWithoutRgbd));
  ASSERT_TRUE(rig.ok()) << rig.status();
  EXPECT_FALSE(rig->rgbd.has_value());
  ASSERT_TRUE(WriteRig(*rig, dir_ / "copy.yaml").ok());
  std::ifstream in(dir_ / "copy.yaml");
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_EQ(text.find("rgbd"), std::string::npos);
}

TEST_F(RgbdRigTest, ReadsEveryFieldAndWritesItBack) {
  auto rig = ReadRig(Write("rig.yaml", std::string(kRigWithoutRgbd) + kRgbd));
  ASSERT_TRUE(rig.ok()) << rig.status();
  ASSERT_TRUE(rig->rgbd.has_value());
  const RgbdSensor& s = *rig->rgbd;
  EXPECT_EQ(s.id, "stick");
  EXPECT_EQ(s.link, "arm_link");
  EXPECT_NEAR((s.link_from_sensor.translation() - Eigen::Vector3d(1.0, 0.45, 0.7)).norm(), 0.0, 1e-12);
  // rpy as URDF: the optical axis of rpy (-25, -17, -90) deg.
  const Eigen::Matrix3d rot = calib::RotationFromRpy(-25 * M_PI / 180, -17 * M_PI / 180, -90 * M_PI / 180);
  EXPECT_TRUE(s.link_from_sensor.linear().isApprox(rot, 1e-12));
  EXPECT_DOUBLE_EQ(s.intrinsics.fx, 457.0);
  EXPECT_DOUBLE_EQ(s.intrinsics.fy, 458.0);
  EXPECT_DOUBLE_EQ(s.intrinsics.cx, 320.5);
  EXPECT_DOUBLE_EQ(s.intrinsics.cy, 239.5);
  EXPECT_EQ(s.intrinsics.width, 640);
  EXPECT_EQ(s.intrinsics.height, 480);
  EXPECT_DOUBLE_EQ(s.rate_hz, 30.0);
  EXPECT_DOUBLE_EQ(s.min_depth_m, 0.4);
  EXPECT_DOUBLE_EQ(s.max_depth_m, 8.0);
  EXPECT_EQ(s.mesh.step, 4);
  EXPECT_DOUBLE_EQ(s.mesh.jump_abs_m, 0.08);
  EXPECT_DOUBLE_EQ(s.mesh.jump_rel_per_px, 0.02);
  EXPECT_NEAR(s.mesh.max_joint_skew_s, 0.025, 1e-15);
  EXPECT_NEAR(s.mesh.keep_s, 0.5, 1e-15);

  ASSERT_TRUE(WriteRig(*rig, dir_ / "copy.yaml").ok());
  auto copy = ReadRig(dir_ / "copy.yaml");
  ASSERT_TRUE(copy.ok()) << copy.status();
  ASSERT_TRUE(copy->rgbd.has_value());
  const RgbdSensor& c = *copy->rgbd;
  EXPECT_EQ(c.id, s.id);
  EXPECT_EQ(c.link, s.link);
  EXPECT_TRUE(c.link_from_sensor.isApprox(s.link_from_sensor, 1e-9));
  EXPECT_EQ(c.intrinsics.fx, s.intrinsics.fx);
  EXPECT_EQ(c.intrinsics.fy, s.intrinsics.fy);
  EXPECT_EQ(c.intrinsics.cx, s.intrinsics.cx);
  EXPECT_EQ(c.intrinsics.cy, s.intrinsics.cy);
  EXPECT_EQ(c.intrinsics.width, s.intrinsics.width);
  EXPECT_EQ(c.intrinsics.height, s.intrinsics.height);
  EXPECT_EQ(c.rate_hz, s.rate_hz);
  EXPECT_EQ(c.min_depth_m, s.min_depth_m);
  EXPECT_EQ(c.max_depth_m, s.max_depth_m);
  EXPECT_EQ(c.mesh.step, s.mesh.step);
  EXPECT_EQ(c.mesh.jump_abs_m, s.mesh.jump_abs_m);
  EXPECT_EQ(c.mesh.jump_rel_per_px, s.mesh.jump_rel_per_px);
  EXPECT_NEAR(c.mesh.max_joint_skew_s, s.mesh.max_joint_skew_s, 1e-12);
  EXPECT_NEAR(c.mesh.keep_s, s.mesh.keep_s, 1e-12);
}

TEST_F(RgbdRigTest, OptionalFieldsTakeTheDefaults) {
  auto rig = ReadRig(Write("min.yaml", std::string(kRigWithoutRgbd) + R"(rgbd:
  arm_from_sensor: {xyz: [1, 0, 0], rpy_deg: [0, 0, 0]}
  pinhole: {fx: 457, fy: 457, cx: 320, cy: 240, width: 640, height: 480}
)"));
  ASSERT_TRUE(rig.ok()) << rig.status();
  const RgbdSensor defaults;
  EXPECT_EQ(rig->rgbd->link, "arm_link");
  EXPECT_EQ(rig->rgbd->rate_hz, 15.0);
  EXPECT_EQ(rig->rgbd->min_depth_m, defaults.min_depth_m);
  EXPECT_EQ(rig->rgbd->max_depth_m, defaults.max_depth_m);
  EXPECT_EQ(rig->rgbd->mesh.step, defaults.mesh.step);
  EXPECT_EQ(rig->rgbd->mesh.keep_s, defaults.mesh.keep_s);
}

void ExpectError(const absl::StatusOr<Rig>& rig, const std::string& needle) {
  ASSERT_FALSE(rig.ok()) << "expected an error containing '" << needle << "'";
  EXPECT_NE(rig.status().message().find(needle), std::string::npos) << rig.status().message();
}

TEST_F(RgbdRigTest, BadSectionsAreErrorsWithFileAndLine) {
  const std::string base = kRigWithoutRgbd;  // 7 lines: the section starts on line 8
  const std::string good = kRgbd;
  auto with = [&](const std::string& name, const std::string& from, const std::string& to) {
    std::string text = good;
    text.replace(text.find(from), from.size(), to);
    return ReadRig(Write(name, base + text));
  };
  ExpectError(with("key.yaml", "rate_hz", "rate_hertz"), "key.yaml:13: unknown key 'rate_hertz' in rgbd");
  ExpectError(with("meshkey.yaml", "keep_ms", "keep_for_ms"), "meshkey.yaml:15: unknown key 'keep_for_ms' in rgbd.mesh");
  ExpectError(with("pose.yaml", "arm_from_sensor", "upper_from_sensor"), "unknown key 'upper_from_sensor'");
  ExpectError(ReadRig(Write("nopose.yaml", base + "rgbd:\n  pinhole: {fx: 1, fy: 1, cx: 0, cy: 0, width: 2, height: 2}\n")),
              "nopose.yaml:9: rgbd has no arm_from_sensor");
  ExpectError(with("nopin.yaml", "  pinhole: {fx: 457, fy: 458, cx: 320.5, cy: 239.5, width: 640, height: 480}\n", ""),
              "needs 'pinhole: {fx, fy, cx, cy, width, height}'");
  ExpectError(with("fx.yaml", "fx: 457", "fx: -457"), "fx.yaml:12: pinhole needs positive");
  ExpectError(with("range.yaml", "[0.4, 8]", "[8, 0.4]"), "range.yaml:9: RGB-D sensor 'stick': depth range [8, 0.4] m");
  ExpectError(with("range3.yaml", "[0.4, 8]", "[0.4, 8, 9]"), "range3.yaml:14: 'depth_range_m' needs 2 numbers");
  ExpectError(with("far.yaml", "[0.4, 8]", "[0.4, 70]"), "<= 65.535");
  ExpectError(with("step.yaml", "step: 4", "step: 0"), "mesh step 0");
  ExpectError(with("xyz.yaml", "[1.0, 0.45, 0.7]", "[1.0, 0.45]"), "needs 3 numbers");
  ExpectError(with("type.yaml", "rate_hz: 30", "rate_hz: fast"), "type.yaml:13: 'rate_hz' in rgbd has the wrong type");
}

}  // namespace
}  // namespace excaview::scene
