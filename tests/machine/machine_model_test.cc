#include "scene/machine_model.h"

#include <cmath>
#include <cstdio>
#include <iterator>
#include <random>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "test_util.h"

namespace excaview::scene {
namespace {

using ::testing::ElementsAre;
using testing::FirstHit;
using ::testing::HasSubstr;
using testing::ScratchDir;
using testing::WriteFile;
using testing::Zx200Urdf;

// Loading the zx200 (assimp + inflating 30k triangles) once keeps the suite fast.
class Zx200 : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    MachineOptions options;
    options.urdf = Zx200Urdf();
    absl::StatusOr<MachineModel> model = MachineModel::Load(options);
    ASSERT_TRUE(model.ok()) << model.status();
    model_ = new MachineModel(*std::move(model));
  }
  static void TearDownTestSuite() {
    delete model_;
    model_ = nullptr;
  }
  void SetUp() override { ASSERT_NE(model_, nullptr); }

  static const MachineLink& Link(const std::string& name) {
    const int index = model_->LinkIndex(name);
    EXPECT_GE(index, 0) << name;
    return model_->links()[index];
  }
  static Eigen::Isometry3d UpperFrom(const std::vector<Eigen::Isometry3d>& frames,
                                     const std::string& name) {
    return frames[model_->LinkIndex(name)];
  }
  static JointAngles Pose(double swing, double boom, double arm, double bucket) {
    return {
        {"swing_joint", swing}, {"boom_joint", boom}, {"arm_joint", arm}, {"bucket_joint", bucket}};
  }

  static MachineModel* model_;
};
MachineModel* Zx200::model_ = nullptr;

std::vector<std::string> Names(const std::vector<UrdfJoint>& joints) {
  std::vector<std::string> names;
  for (const UrdfJoint& joint : joints) names.push_back(joint.name);
  return names;
}

TEST_F(Zx200, LinksJointsAndMeshes) {
  std::vector<std::string> links;
  for (const MachineLink& link : model_->links()) links.push_back(link.name);
  EXPECT_THAT(links, ElementsAre("base_link", "track_link", "body_link", "boom_link", "arm_link",
                                 "bucket_link", "bucket_end_link"));
  EXPECT_THAT(Names(model_->actuated_joints()),
              ElementsAre("swing_joint", "boom_joint", "arm_joint", "bucket_joint"));
  EXPECT_THAT(Names(model_->passive_joints()), ElementsAre("bucket_end_joint"));

  // Triangle counts of the README; the links without meshes stay, empty.
  EXPECT_EQ(Link("body_link").visual.num_triangles(), 13939u + 5 * 336u);
  EXPECT_EQ(Link("track_link").visual.num_triangles(), 11938u);
  EXPECT_EQ(Link("boom_link").visual.num_triangles(), 1900u);
  EXPECT_EQ(Link("arm_link").visual.num_triangles(), 1418u);
  EXPECT_EQ(Link("bucket_link").visual.num_triangles(), 1352u);
  EXPECT_TRUE(Link("base_link").visual.empty());
  EXPECT_TRUE(Link("bucket_end_link").occluder.empty());

  // One texture for all five meshes.
  const auto& texture = Link("body_link").visual.texture;
  ASSERT_NE(texture, nullptr);
  EXPECT_EQ(texture->rgb.size(), cv::Size(2048, 2048));
  for (const char* name : {"track_link", "boom_link", "arm_link", "bucket_link"}) {
    EXPECT_EQ(Link(name).visual.texture, texture) << name;
    EXPECT_EQ(Link(name).visual.uvs.size(), Link(name).visual.positions.size()) << name;
  }

  // Only the body is rigid in `upper`.
  for (const MachineLink& link : model_->links()) {
    EXPECT_EQ(link.fixed_in_upper, link.name == "body_link") << link.name;
  }
}

TEST_F(Zx200, BodyBoundsMatchTheReadme) {
  // In body_link (the swing joint's frame): z 0..2.34 above the swing joint, x -2.90..1.75.
  // The lamps are child nodes of the COLLADA scene: their node transform must be applied.
  const Eigen::AlignedBox3f box = Link("body_link").visual.Bounds();
  EXPECT_NEAR(box.min().z(), 0.0f, 0.01f);
  EXPECT_NEAR(box.max().z(), 2.34f, 0.01f);
  EXPECT_NEAR(box.min().x(), -2.90f, 0.01f);
  EXPECT_NEAR(box.max().x(), 1.75f, 0.01f);
}

TEST_F(Zx200, BaseFrameIsOnTheGroundUnderTheSwingAxis) {
  const Eigen::Isometry3d& base_from_root = model_->base_from_root();
  EXPECT_TRUE(base_from_root.linear().isIdentity(1e-12));
  // Swing axis at (0.10787, -0.034301) in base_link; the crawler's lowest point 3.4 mm above it.
  EXPECT_NEAR(base_from_root.translation().x(), -0.10787, 1e-9);
  EXPECT_NEAR(base_from_root.translation().y(), 0.034301, 1e-9);
  EXPECT_NEAR(base_from_root.translation().z(), -0.0034129, 1e-6);

  for (double swing : {0.0, 0.7, -2.5}) {
    SCOPED_TRACE(swing);
    const JointAngles pose = Pose(swing, -0.5, 1.5, 1.0);
    const std::vector<Eigen::Isometry3d> frames = model_->UpperFromLinks(pose);
    const Eigen::Isometry3d base_from_upper = MachineModel::BaseFromUpper(swing);
    // The crawler's bottom is on z = 0 whatever the swing.
    float min_z = 1e9f;
    const Eigen::Isometry3d base_from_track = base_from_upper * UpperFrom(frames, "track_link");
    for (const Eigen::Vector3f& p : Link("track_link").visual.positions) {
      min_z = std::min(min_z, static_cast<float>((base_from_track * p.cast<double>()).z()));
    }
    EXPECT_NEAR(min_z, 0.0f, 1e-5f);
    // The swing joint's frame (the body's origin) is on the axis: x = y = 0 in base and upper.
    const Eigen::Vector3d body_origin = UpperFrom(frames, "body_link").translation();
    EXPECT_NEAR(body_origin.x(), 0.0, 1e-9);
    EXPECT_NEAR(body_origin.y(), 0.0, 1e-9);
    EXPECT_NEAR(body_origin.z(), 1.1206 - 0.0034129, 1e-6);
  }
}

TEST_F(Zx200, SwingTurnsTheCrawlerInUpperButNotTheArm) {
  const std::vector<Eigen::Isometry3d> straight = model_->UpperFromLinks(Pose(0.0, -0.5, 1.5, 1.0));
  const double swing = 0.8;
  const std::vector<Eigen::Isometry3d> turned = model_->UpperFromLinks(Pose(swing, -0.5, 1.5, 1.0));
  for (const char* name :
       {"body_link", "boom_link", "arm_link", "bucket_link", "bucket_end_link"}) {
    EXPECT_TRUE(UpperFrom(turned, name).isApprox(UpperFrom(straight, name), 1e-12)) << name;
  }
  // The crawler turns by -swing about the axis in upper, and stays put in base.
  for (const char* name : {"base_link", "track_link"}) {
    const Eigen::Isometry3d expected =
        MachineModel::BaseFromUpper(-swing) * UpperFrom(straight, name);
    EXPECT_TRUE(UpperFrom(turned, name).isApprox(expected, 1e-12)) << name;
    const Eigen::Isometry3d in_base = MachineModel::BaseFromUpper(swing) * UpperFrom(turned, name);
    EXPECT_TRUE(in_base.isApprox(UpperFrom(straight, name), 1e-12)) << name;
  }
  // In base, a quarter turn to the left (+z) swings the bucket tip from +x to +y.
  const std::vector<Eigen::Isometry3d> left =
      model_->UpperFromLinks(Pose(M_PI / 2, -0.5, 1.5, 1.0));
  const Eigen::Vector3d tip_front = UpperFrom(straight, "bucket_end_link").translation();
  const Eigen::Vector3d tip_left =
      (MachineModel::BaseFromUpper(M_PI / 2) * UpperFrom(left, "bucket_end_link")).translation();
  EXPECT_GT(tip_front.x(), 4.0);
  EXPECT_NEAR(tip_left.y(), tip_front.x(), 1e-9);
  EXPECT_NEAR(tip_left.x(), -tip_front.y(), 1e-9);
}

TEST_F(Zx200, PivotDistancesMatchTheLinkLengths) {
  for (const JointAngles& pose : {model_->NeutralPose(), Pose(0.3, -1.137, 0.594, -0.622),
                                  Pose(-1.0, -0.1, 2.687, 2.372), Pose(2.0, -0.8, 1.2, 0.3)}) {
    const std::vector<Eigen::Isometry3d> frames = model_->UpperFromLinks(pose);
    auto distance = [&](const char* a, const char* b) {
      return (UpperFrom(frames, a).translation() - UpperFrom(frames, b).translation()).norm();
    };
    EXPECT_NEAR(distance("boom_link", "arm_link"), 5.65, 0.01);
    EXPECT_NEAR(distance("arm_link", "bucket_link"), 2.89, 0.01);
    EXPECT_NEAR(distance("bucket_link", "bucket_end_link"), 1.56, 0.01);
  }
}

// The chain in the side view, worked out by hand: every joint pitches about y, so the pivots
// follow from 2D rotations of the URDF offsets (the few mm of y offset do not enter x-z).
TEST_F(Zx200, PivotsFollowThePlanarChain) {
  auto rotate = [](double pitch, double x, double z) {
    // A rotation about +y by `pitch` maps (x, z) to (x cos + z sin, -x sin + z cos).
    return Eigen::Vector2d(x * std::cos(pitch) + z * std::sin(pitch),
                           -x * std::sin(pitch) + z * std::cos(pitch));
  };
  for (const JointAngles& pose :
       {model_->NeutralPose(), Pose(0.0, -1.0, 1.0, 0.0), Pose(0.0, -0.2, 2.5, 2.0)}) {
    const double boom = 32.0357 * M_PI / 180.0 + pose.at("boom_joint");
    const double arm = boom + 16.9707 * M_PI / 180.0 + pose.at("arm_joint");
    const double bucket = arm - 9.20083 * M_PI / 180.0 + pose.at("bucket_joint");
    const Eigen::Vector2d swing_pivot(0.0, 1.1206 - 0.0034129);
    const Eigen::Vector2d boom_pivot = swing_pivot + Eigen::Vector2d(0.22767, 0.83669);
    const Eigen::Vector2d arm_pivot = boom_pivot + rotate(boom, 4.7878, 2.9959);
    const Eigen::Vector2d bucket_pivot = arm_pivot + rotate(arm, 1.8954, 2.1809);
    const Eigen::Vector2d tip = bucket_pivot + rotate(bucket, 1.2, 1.0);

    const std::vector<Eigen::Isometry3d> frames = model_->UpperFromLinks(pose);
    auto side = [&](const char* name) {
      const Eigen::Vector3d p = UpperFrom(frames, name).translation();
      return Eigen::Vector2d(p.x(), p.z());
    };
    EXPECT_TRUE(side("arm_link").isApprox(arm_pivot, 1e-9)) << side("arm_link").transpose();
    EXPECT_TRUE(side("bucket_link").isApprox(bucket_pivot, 1e-9))
        << side("bucket_link").transpose();
    EXPECT_TRUE(side("bucket_end_link").isApprox(tip, 1e-9)) << side("bucket_end_link").transpose();
  }
}

TEST_F(Zx200, ArmReachesForwardWhenDigging) {
  // Boom lowered, arm reaching out, bucket curled in: everything ahead of the cab (+x).
  const std::vector<Eigen::Isometry3d> frames = model_->UpperFromLinks(Pose(0.0, -0.3, 1.0, 0.8));
  for (const char* name : {"boom_link", "arm_link", "bucket_link"}) {
    const Eigen::AlignedBox3d box =
        Link(name).visual.Bounds().cast<double>().transformed(UpperFrom(frames, name));
    EXPECT_GT(box.center().x(), 1.5) << name;
    EXPECT_LT(std::abs(box.center().y()), 0.5) << name;
  }
  const Eigen::Vector3d tip = UpperFrom(frames, "bucket_end_link").translation();
  EXPECT_GT(tip.x(), 7.0);
  EXPECT_LT(tip.z(), 1.0);  // near the ground, where it digs
}

// Where each mesh lands at the neutral pose (in `upper`, which is `base` at swing 0), as
// measured from this model to the millimetre: a COLLADA node transform left out, a mesh turned
// from Z-up, or a link drawn in another link's frame moves a box by decimetres. Each arm link's
// mesh must also span its own pivot and its child's, which a mesh in the wrong frame would not.
TEST_F(Zx200, LinkBoundsAtTheNeutralPose) {
  struct Expected {
    const char* link;
    Eigen::Vector3d min, max;
    std::vector<const char*> pivots;  // link frames whose origins lie inside the mesh's box
  };
  const Expected expected[] = {
      {"track_link", {-2.1233, -1.8033, 0.0}, {2.2273, 1.7742, 1.1171}, {}},
      {"body_link", {-2.8960, -1.2739, 1.1215}, {1.7545, 1.5086, 3.4590}, {}},
      {"boom_link", {-0.0669, -0.4452, 1.8287}, {5.1118, 0.4424, 5.3333}, {"boom_link", "arm_link"}},
      {"arm_link", {3.7728, -0.2885, 2.6109}, {7.3043, 0.1991, 6.2618}, {"arm_link", "bucket_link"}},
      {"bucket_link", {5.2125, -0.6215, 1.1124}, {7.2874, 0.5045, 3.0578}, {"bucket_link", "bucket_end_link"}},
  };
  const absl::StatusOr<JointAngles> neutral = model_->Validate(model_->NeutralPose());
  ASSERT_TRUE(neutral.ok()) << neutral.status();
  const std::vector<Eigen::Isometry3d> frames = model_->UpperFromLinks(*neutral);
  for (const Expected& e : expected) {
    SCOPED_TRACE(e.link);
    const Eigen::AlignedBox3d box = Link(e.link).visual.Bounds().cast<double>().transformed(UpperFrom(frames, e.link));
    EXPECT_LT((box.min() - e.min).cwiseAbs().maxCoeff(), 1e-3) << box.min().transpose();
    EXPECT_LT((box.max() - e.max).cwiseAbs().maxCoeff(), 1e-3) << box.max().transpose();
    for (const char* pivot : e.pivots) {
      EXPECT_TRUE(box.contains(UpperFrom(frames, pivot).translation())) << pivot;
    }
  }
  // Every mesh is listed above, and none is under the ground.
  int with_mesh = 0;
  for (size_t i = 0; i < model_->links().size(); ++i) {
    const MachineLink& link = model_->links()[i];
    if (link.visual.empty()) continue;
    ++with_mesh;
    const Eigen::AlignedBox3d box = link.visual.Bounds().cast<double>().transformed(frames[i]);
    EXPECT_GE(box.min().z(), -1e-5) << link.name;
  }
  EXPECT_EQ(with_mesh, static_cast<int>(std::size(expected)));
}

TEST_F(Zx200, NeutralPoseIsMidRange) {
  const JointAngles neutral = model_->NeutralPose();
  EXPECT_DOUBLE_EQ(neutral.at("swing_joint"), 0.0);
  EXPECT_DOUBLE_EQ(neutral.at("boom_joint"), 0.5 * (-1.137 - 0.1));
  EXPECT_DOUBLE_EQ(neutral.at("arm_joint"), 0.5 * (0.594 + 2.687));
  EXPECT_DOUBLE_EQ(neutral.at("bucket_joint"), 0.5 * (-0.622 + 2.372));
  EXPECT_DOUBLE_EQ(neutral.at("bucket_end_joint"), 0.0);
}

TEST_F(Zx200, ValidateClampsSmallOvershootAndFillsPassiveJoints) {
  absl::StatusOr<JointAngles> valid = model_->Validate(Pose(7.0, -0.1 + 0.015, 0.594 - 0.019, 1.0));
  ASSERT_TRUE(valid.ok()) << valid.status();
  EXPECT_DOUBLE_EQ(valid->at("swing_joint"), 7.0);  // continuous: no limits
  EXPECT_DOUBLE_EQ(valid->at("boom_joint"), -0.1);
  EXPECT_DOUBLE_EQ(valid->at("arm_joint"), 0.594);
  EXPECT_DOUBLE_EQ(valid->at("bucket_joint"), 1.0);
  EXPECT_DOUBLE_EQ(valid->at("bucket_end_joint"), 0.0);
  JointAngles with_tip = Pose(0, -0.5, 1, 1);
  with_tip["bucket_end_joint"] = 0.5;
  ASSERT_TRUE(model_->Validate(with_tip).ok());
  EXPECT_DOUBLE_EQ(model_->Validate(with_tip)->at("bucket_end_joint"), 0.5);
}

TEST_F(Zx200, ValidateErrorsNameTheJoint) {
  JointAngles pose = Pose(0.0, -0.5, 1.0, std::nan(""));
  absl::Status status = model_->Validate(pose).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(status.message(), HasSubstr("bucket_joint"));

  pose = Pose(std::numeric_limits<double>::infinity(), -0.5, 1.0, 1.0);
  status = model_->Validate(pose).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(status.message(), HasSubstr("swing_joint"));

  pose = Pose(0.0, -0.05, 1.0, 1.0);  // 0.05 above the boom's upper limit
  status = model_->Validate(pose).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kOutOfRange);
  EXPECT_THAT(status.message(), HasSubstr("boom_joint"));
  EXPECT_THAT(status.message(), HasSubstr("-0.05"));
  EXPECT_THAT(status.message(), HasSubstr("[-1.137, -0.1]"));

  pose = Pose(0.0, -0.5, 1.0, 1.0);
  pose.erase("arm_joint");
  status = model_->Validate(pose).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(status.message(), HasSubstr("arm_joint"));

  pose = Pose(0.0, -0.5, 1.0, 1.0);
  pose["bom_joint"] = 0.0;
  status = model_->Validate(pose).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(status.message(), HasSubstr("unknown joint 'bom_joint'"));

  pose = Pose(0.0, -0.5, 1.0, 1.0);
  pose["base_joint"] = 0.0;
  status = model_->Validate(pose).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(status.message(), HasSubstr("'base_joint' is fixed"));
}

// Rays from far away aimed at random points of a link's visual mesh: whatever part of the visual
// mesh they hit first, the occluder should be hit no later, and with about the margin to spare.
struct Enclosure {
  int rays = 0;
  int enclosed = 0;        // occluder hit no later than the visual mesh
  int with_clearance = 0;  // ... and at least half the margin earlier
};

Enclosure MeasureEnclosure(const MachineLink& link, float margin, int samples) {
  std::mt19937 random(7);
  std::uniform_int_distribution<size_t> pick_triangle(0, link.visual.num_triangles() - 1);
  std::uniform_real_distribution<float> unit(0.0f, 1.0f);
  std::normal_distribution<float> gauss;
  Enclosure result;
  for (int i = 0; i < samples; ++i) {
    const std::uint32_t* tri = &link.visual.indices[3 * pick_triangle(random)];
    float a = unit(random), b = unit(random);
    if (a + b > 1.0f) a = 1.0f - a, b = 1.0f - b;
    const Eigen::Vector3f& p0 = link.visual.positions[tri[0]];
    const Eigen::Vector3f target =
        p0 + a * (link.visual.positions[tri[1]] - p0) + b * (link.visual.positions[tri[2]] - p0);
    const Eigen::Vector3f direction =
        Eigen::Vector3f(gauss(random), gauss(random), gauss(random)).normalized();
    const Eigen::Vector3f origin = target - 20.0f * direction;
    const float visual_hit = FirstHit(link.visual, origin, direction);
    if (!std::isfinite(visual_hit)) continue;  // slipped past the sampled triangle's edge
    ++result.rays;
    const float occluder_hit = FirstHit(link.occluder, origin, direction);
    if (occluder_hit <= visual_hit) ++result.enclosed;
    if (occluder_hit <= visual_hit - 0.5f * margin) ++result.with_clearance;
  }
  return result;
}

TEST_F(Zx200, OccluderEnclosesTheArm) {
  const float margin = MachineOptions().occluder_margin_m;
  for (const char* name : {"arm_link", "bucket_link"}) {
    const Enclosure arm = MeasureEnclosure(Link(name), margin, 600);
    ASSERT_GT(arm.rays, 550) << name;
    EXPECT_EQ(arm.enclosed, arm.rays) << name;
    EXPECT_GE(arm.with_clearance, 0.97 * arm.rays) << name;
  }
}

TEST_F(Zx200, OccludersCoverNearlyAllOfEveryLink) {
  // The boom and the crawler have open boundaries and non-manifold edges where the vertex offset
  // falls short in spots (see InflateMesh); nearly all of their surface is still covered.
  const float margin = MachineOptions().occluder_margin_m;
  for (const MachineLink& link : model_->links()) {
    if (link.visual.empty()) continue;
    const Enclosure result = MeasureEnclosure(link, margin, 400);
    std::printf("%-12s occluder: %d rays, %d hit it first, %d with >= margin/2 to spare\n",
                link.name.c_str(), result.rays, result.enclosed, result.with_clearance);
    ASSERT_GT(result.rays, 350) << link.name;
    EXPECT_GE(result.enclosed, 0.985 * result.rays) << link.name;
    EXPECT_GE(result.with_clearance, 0.97 * result.rays) << link.name;
    // Conservative but not absurd: the hull grows by the margin and at most 4x it.
    const Eigen::AlignedBox3f visual = link.visual.Bounds();
    const Eigen::AlignedBox3f occluder = link.occluder.Bounds();
    EXPECT_GE((visual.min() - occluder.min()).minCoeff(), 0.99f * margin) << link.name;
    EXPECT_GE((occluder.max() - visual.max()).minCoeff(), 0.99f * margin) << link.name;
    EXPECT_LE((visual.min() - occluder.min()).maxCoeff(), 4.0f * margin) << link.name;
    EXPECT_LE((occluder.max() - visual.max()).maxCoeff(), 4.0f * margin) << link.name;
  }
}

TEST(MachineModel, LoadErrors) {
  const std::filesystem::path dir = ScratchDir();
  MachineOptions options;
  options.urdf = dir / "missing.urdf";
  EXPECT_EQ(MachineModel::Load(options).status().code(), absl::StatusCode::kNotFound);

  options.urdf = WriteFile(dir / "garbage.urdf", "\x01\x02 not xml");
  EXPECT_EQ(MachineModel::Load(options).status().code(), absl::StatusCode::kInvalidArgument);

  // A mesh the package dirs cannot resolve: NotFound, naming the link and the URI.
  options.urdf = WriteFile(dir / "pkg/urdf/robot.urdf", R"(<robot name="r">
    <link name="a"/>
    <link name="b"><visual><geometry><mesh filename="package://elsewhere/m.dae"/></geometry></visual></link>
    <joint name="swing_joint" type="continuous"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/></joint>
  </robot>)");
  absl::Status status = MachineModel::Load(options).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(status.message(), HasSubstr("link 'b'"));
  EXPECT_THAT(status.message(), HasSubstr("package://elsewhere/m.dae"));

  // No joint of the configured swing name.
  options.swing_joint = "slew";
  status = MachineModel::Load(options).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(status.message(), HasSubstr("no swing joint 'slew'"));

  // A swing axis that is not vertical.
  options.swing_joint = "swing_joint";
  options.urdf = WriteFile(dir / "tilted.urdf", R"(<robot name="r">
    <link name="a"/><link name="b"/>
    <joint name="swing_joint" type="continuous"><parent link="a"/><child link="b"/><axis xyz="0 1 0"/></joint>
  </robot>)");
  status = MachineModel::Load(options).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(status.message(), HasSubstr("must turn about +z"));
}

TEST(MachineModel, FindsTheUrdfsOwnPackageAndAppliesVisualTransforms) {
  // A package folder laid out as ROS does, outside any package dir the caller names: the mesh
  // still resolves through the URDF's own package. The visual is scaled and moved.
  const std::filesystem::path dir = ScratchDir();
  const std::filesystem::path meshes =
      std::filesystem::path(EXCAVIEW_ASSETS_DIR) / "zx200_description/meshes";
  std::filesystem::create_directories(dir / "my_pkg/meshes");
  std::filesystem::copy_file(meshes / "zx200-bucket.dae", dir / "my_pkg/meshes/bucket.dae");
  std::filesystem::copy_file(meshes / "bake.png", dir / "my_pkg/meshes/bake.png");
  WriteFile(dir / "my_pkg/package.xml", "<package><name>my_pkg</name></package>");
  MachineOptions options;
  options.urdf = WriteFile(dir / "my_pkg/urdf/robot.urdf", R"(<robot name="r">
    <link name="ground"/>
    <link name="top"><visual><origin xyz="0 0 1" rpy="0 0 3.141592653589793"/>
      <geometry><mesh filename="package://my_pkg/meshes/bucket.dae" scale="2 2 2"/></geometry></visual></link>
    <joint name="swing_joint" type="continuous"><parent link="ground"/><child link="top"/>
      <origin xyz="1 2 0"/><axis xyz="0 0 1"/></joint>
  </robot>)");
  absl::StatusOr<MachineModel> model = MachineModel::Load(options);
  ASSERT_TRUE(model.ok()) << model.status();
  TextureCache textures;
  absl::StatusOr<TriangleMesh> bucket = ReadMeshFile(meshes / "zx200-bucket.dae", &textures);
  ASSERT_TRUE(bucket.ok());
  const Eigen::AlignedBox3f original = bucket->Bounds();
  const Eigen::AlignedBox3f moved = model->links()[1].visual.Bounds();
  // Yaw by pi flips x and y, scale 2, then 1 m up.
  EXPECT_NEAR(moved.max().x(), -2.0f * original.min().x(), 1e-4f);
  EXPECT_NEAR(moved.min().y(), -2.0f * original.max().y(), 1e-4f);
  EXPECT_NEAR(moved.min().z(), 2.0f * original.min().z() + 1.0f, 1e-4f);
  // No undercarriage mesh: the root's origin stays on the ground; the swing axis is moved to 0.
  EXPECT_TRUE(model->base_from_root().translation().isApprox(Eigen::Vector3d(-1, -2, 0)));
  EXPECT_TRUE(model->links()[1].fixed_in_upper);
  EXPECT_THAT(Names(model->actuated_joints()), ElementsAre("swing_joint"));
}

}  // namespace
}  // namespace excaview::scene
