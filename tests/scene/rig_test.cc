#include "scene/rig.h"

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "calib/calib_io.h"
#include "rig_file_fixture.h"
#include "scene/virtual_camera.h"

namespace excaview::scene {
namespace {

namespace fs = std::filesystem;


constexpr char kGoodRig[] = R"(machine:
  urdf: zx200/urdf/zx200.urdf
  package_dirs: [.]
  occluder_margin_m: 0.2
dome: {ground_radius_m: 10, radius_m: 14, target_vertices: 20000}
blend: {theta_th_deg: 8}
cameras:
  - id: front
    model: ocam
    file: cams/a.txt
    max_incidence_deg: 90
    upper_from_cam: {xyz: [1.5, 0.5, 2.5], rpy_deg: [-130, 0, -90]}
  - id: virtual
    model: pinhole
    pinhole: {fx: 300, fy: 300, cx: 320, cy: 240, width: 640, height: 480}
    upper_from_cam: {xyz: [0, 0, 5], rpy_deg: [180, 0, 0]}
)";

TEST_F(RigFileTest, ReadsEveryFieldAndWritesItBack) {
  auto rig = ReadRig(Write("rig.yaml", kGoodRig));
  ASSERT_TRUE(rig.ok()) << rig.status();
  EXPECT_EQ(rig->machine.urdf, (dir_ / "zx200/urdf/zx200.urdf").lexically_normal());
  EXPECT_FLOAT_EQ(rig->machine.occluder_margin_m, 0.2f);
  EXPECT_DOUBLE_EQ(rig->dome.radius_m, 14.0);
  EXPECT_EQ(rig->dome.target_vertices, 20000);
  EXPECT_NEAR(rig->blend.theta_th_rad, 8.0 * M_PI / 180.0, 1e-12);
  ASSERT_EQ(rig->cameras.size(), 2u);
  EXPECT_EQ(rig->FindCamera("virtual"), 1);
  EXPECT_NEAR(rig->cameras[0].model.MaxIncidenceRad(), M_PI / 2, 1e-12);
  EXPECT_EQ(rig->cameras[0].model.width(), 256);
  EXPECT_NEAR((rig->cameras[0].upper_from_cam.translation() - Eigen::Vector3d(1.5, 0.5, 2.5)).norm(), 0.0, 1e-12);

  ASSERT_TRUE(WriteRig(*rig, dir_ / "copy.yaml").ok());
  auto copy = ReadRig(dir_ / "copy.yaml");
  ASSERT_TRUE(copy.ok()) << copy.status();
  ASSERT_EQ(copy->cameras.size(), 2u);
  for (size_t c = 0; c < 2; ++c) {
    EXPECT_TRUE(copy->cameras[c].upper_from_cam.isApprox(rig->cameras[c].upper_from_cam, 1e-9));
    EXPECT_EQ(copy->cameras[c].model_kind, rig->cameras[c].model_kind);
    EXPECT_NEAR(copy->cameras[c].model.MaxIncidenceRad(), rig->cameras[c].model.MaxIncidenceRad(), 1e-9);
  }
  EXPECT_EQ(copy->machine.urdf, rig->machine.urdf);
  EXPECT_NEAR(copy->blend.theta_th_rad, rig->blend.theta_th_rad, 1e-12);
}

TEST_F(RigFileTest, OptionalKeysSurviveAWriteBack) {
  // A calibration tool reads a rig, changes poses and writes it: the tuning keys must stay.
  std::string text = kGoodRig;
  text.replace(text.find("occluder_margin_m: 0.2"), 22, "occluder_margin_m: 0.2\n  limit_tolerance_rad: 0.05");
  text.replace(text.find("target_vertices: 20000}"), 23,
               "target_vertices: 20000, ground_share: 0.7, outer_ratio: 3, occlusion_below_ground_m: 2.5}");
  auto rig = ReadRig(Write("tuned.yaml", text));
  ASSERT_TRUE(rig.ok()) << rig.status();
  ASSERT_TRUE(WriteRig(*rig, dir_ / "tuned_copy.yaml").ok());
  auto copy = ReadRig(dir_ / "tuned_copy.yaml");
  ASSERT_TRUE(copy.ok()) << copy.status();
  EXPECT_DOUBLE_EQ(copy->machine.limit_tolerance_rad, 0.05);
  EXPECT_DOUBLE_EQ(copy->dome.ground_share, 0.7);
  EXPECT_DOUBLE_EQ(copy->dome.outer_ratio, 3.0);
  EXPECT_DOUBLE_EQ(copy->dome.occlusion_below_ground_m, 2.5);
  // Keys at their defaults are not written out.
  auto plain = ReadRig(Write("plain.yaml", kGoodRig));
  ASSERT_TRUE(plain.ok());
  ASSERT_TRUE(WriteRig(*plain, dir_ / "plain_copy.yaml").ok());
  std::ifstream plain_copy(dir_ / "plain_copy.yaml");
  const std::string written((std::istreambuf_iterator<char>(plain_copy)), std::istreambuf_iterator<char>());
  EXPECT_EQ(written.find("ground_share"), std::string::npos) << written;
  EXPECT_EQ(written.find("limit_tolerance_rad"), std::string::npos) << written;
}

void ExpectError(const absl::StatusOr<Rig>& rig, const std::string& needle) {
  ASSERT_FALSE(rig.ok()) << "expected an error containing '" << needle << "'";
  EXPECT_NE(rig.status().message().find(needle), std::string::npos) << rig.status().message();
}

TEST_F(RigFileTest, BadFilesAreErrorsWithFileAndLine) {
  std::string text = kGoodRig;
  ExpectError(ReadRig(Write("typo.yaml", std::string(text).replace(text.find("max_incidence_deg"), 17, "max_incidance_deg"))),
              "typo.yaml:11: unknown key 'max_incidance_deg'");
  ExpectError(ReadRig(Write("dup.yaml", std::string(text).replace(text.find("id: virtual"), 11, "id: front"))),
              "duplicate camera id 'front'");
  ExpectError(ReadRig(Write("model.yaml", std::string(text).replace(text.find("model: ocam"), 11, "model: pinball"))),
              "unknown camera model 'pinball'");
  ExpectError(ReadRig(Write("missing.yaml", std::string(text).replace(text.find("cams/a.txt"), 10, "cams/b.txt"))),
              "b.txt");
  ExpectError(ReadRig(Write("xyz.yaml", std::string(text).replace(text.find("[1.5, 0.5, 2.5]"), 15, "[1.5, 0.5]"))),
              "needs 3 numbers");
  ExpectError(ReadRig(Write("syntax.yaml", "machine: [unclosed\n")), "syntax.yaml:");
  ExpectError(ReadRig(dir_ / "nope.yaml"), "nope.yaml");
}

}  // namespace
}  // namespace excaview::scene
