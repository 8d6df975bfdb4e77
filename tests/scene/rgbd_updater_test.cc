// The depth pipeline's state over time: the sensor pose from forward kinematics, bad frames,
// the keep/drop rule for the last good mesh, and meshes held by readers.
#include "scene/rgbd_updater.h"

#include <gtest/gtest.h>

#include "scene/virtual_camera.h"

namespace excaview::scene {
namespace {

class DepthMeshUpdaterTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    MachineOptions options;
    options.urdf = std::string(EXCAVIEW_ASSETS_DIR) + "/zx200_description/urdf/zx200.urdf";
    options.package_dirs = {EXCAVIEW_ASSETS_DIR};
    auto machine = MachineModel::Load(options);
    ASSERT_TRUE(machine.ok()) << machine.status();
    machine_ = new MachineModel(std::move(*machine));
    device_ = *EmbreeDevice::Create(1);
  }
  static void TearDownTestSuite() {
    delete machine_;
    device_.reset();
  }

  static RgbdSensor Sensor() {
    RgbdSensor sensor;
    sensor.intrinsics = {60.0, 60.0, 32.0, 24.0, 64, 48};
    sensor.link_from_sensor.translation() = Eigen::Vector3d(1.0, 0.45, 0.7);
    sensor.mesh.step = 2;
    sensor.mesh.max_joint_skew_s = 0.040;
    sensor.mesh.keep_s = 1.0;
    return sensor;
  }
  static RgbdFrame Frame(std::int64_t capture_us, std::uint16_t depth_mm = 2000) {
    RgbdFrame frame;
    frame.depth_mm = cv::Mat(48, 64, CV_16UC1, cv::Scalar(depth_mm));
    frame.rgb = cv::Mat(48, 64, CV_8UC3, cv::Scalar(90, 80, 70));
    frame.capture_us = capture_us;
    return frame;
  }

  static inline MachineModel* machine_ = nullptr;
  static inline std::shared_ptr<EmbreeDevice> device_;
};

TEST_F(DepthMeshUpdaterTest, MeshIsPosedByForwardKinematicsOfTheArm) {
  RgbdSensor sensor = Sensor();
  // Turned as well as moved on the link (URDF rpy -25, -17, -90 deg), so that composing the
  // two transforms in the wrong order gives a different pose.
  sensor.link_from_sensor.linear() = (Eigen::AngleAxisd(-90 * M_PI / 180, Eigen::Vector3d::UnitZ()) *
                                      Eigen::AngleAxisd(-17 * M_PI / 180, Eigen::Vector3d::UnitY()) *
                                      Eigen::AngleAxisd(-25 * M_PI / 180, Eigen::Vector3d::UnitX()))
                                         .toRotationMatrix();
  auto updater = DepthMeshUpdater::Create(device_, *machine_, sensor);
  ASSERT_TRUE(updater.ok()) << updater.status();
  JointAngles angles = machine_->NeutralPose();
  angles["swing_joint"] = 0.7;
  ASSERT_TRUE((*updater)->Update(Frame(1'000'000), angles, 1'000'000).ok());
  auto current = (*updater)->Current(1'000'000);
  ASSERT_NE(current, nullptr);
  // The arm link's pose worked out from the zx200 URDF's joint origins rather than by the
  // machine model: in `upper` (which turns with the swing) the swing joint sits on the axis,
  // 1.1206 m above the URDF root, whose origin is 3.4 mm below the crawler's lowest point (the
  // ground); boom and arm both pitch about y, by their origins' fixed pitch plus the joint angle.
  const double boom_pitch = 0.559128443 + angles.at("boom_joint");
  const double arm_pitch = boom_pitch + 0.296194591 + angles.at("arm_joint");
  const Eigen::Vector3d boom_pivot = Eigen::Vector3d(0.0, 0.0, 1.1206 - 0.0034129) +
                                     Eigen::Vector3d(0.22767, -0.040187, 0.83669);
  const Eigen::Vector3d arm_pivot =
      boom_pivot + Eigen::AngleAxisd(boom_pitch, Eigen::Vector3d::UnitY()) * Eigen::Vector3d(4.7878, 0.010957, 2.9959);
  const Eigen::Isometry3d upper_from_arm =
      Eigen::Translation3d(arm_pivot) * Eigen::AngleAxisd(arm_pitch, Eigen::Vector3d::UnitY());
  const Eigen::Isometry3d upper_from_sensor = upper_from_arm * sensor.link_from_sensor;
  // 0.0034129 is the crawler mesh's lowest vertex, rounded.
  EXPECT_LT((current->mesh.upper_from_sensor.translation() - upper_from_sensor.translation()).norm(), 1e-6)
      << current->mesh.upper_from_sensor.translation().transpose();
  EXPECT_TRUE(current->mesh.upper_from_sensor.linear().isApprox(upper_from_sensor.linear(), 1e-9))
      << current->mesh.upper_from_sensor.linear();
  // The centre ray's point is 2 m along the sensor's z from where the arm link puts it.
  const DepthMesh& mesh = current->mesh;
  const size_t centre = static_cast<size_t>(12) * mesh.cols + 16;  // pixel (32, 24)
  const Eigen::Vector3d expected = upper_from_sensor * Eigen::Vector3d(0.5 / 60.0 * 2.0, 0.5 / 60.0 * 2.0, 2.0);
  EXPECT_LT((mesh.positions_in_upper[centre].cast<double>() - expected).norm(), 1e-5);
  EXPECT_NEAR(mesh.height_m[centre], expected.z(), 1e-5);
  // Export to base turns by the swing; heights stay (upper and base share the ground).
  std::vector<Eigen::Vector3f> in_base;
  mesh.PositionsInBase(&in_base);
  const Eigen::Vector3d expected_in_base = MachineModel::BaseFromUpper(0.7) * expected;
  EXPECT_LT((in_base[centre].cast<double>() - expected_in_base).norm(), 1e-5);
  EXPECT_NEAR(in_base[centre].z(), mesh.height_m[centre], 1e-5);
  // After a further swing the kept mesh must turn back by it to stay on the same ground.
  EXPECT_LT((MachineModel::BaseFromUpper(1.2) * mesh.UpperNowFromMesh(1.2) * expected - expected_in_base).norm(), 1e-9);
  // The scene holds the mesh.
  EXPECT_EQ(current->geometry->primitive_count() > 0, true);

  RgbdSensor wrong = sensor;
  wrong.link = "stick_link";
  EXPECT_EQ(DepthMeshUpdater::Create(device_, *machine_, wrong).status().code(), absl::StatusCode::kNotFound);
}

TEST_F(DepthMeshUpdaterTest, BadFramesKeepTheLastGoodMeshUntilItIsTooOld) {
  auto made = DepthMeshUpdater::Create(device_, *machine_, Sensor());
  ASSERT_TRUE(made.ok());
  DepthMeshUpdater& updater = **made;
  const JointAngles angles = machine_->NeutralPose();
  EXPECT_EQ(updater.Current(0), nullptr);
  ASSERT_TRUE(updater.Update(Frame(1'000'000), angles, 1'010'000).ok());
  ASSERT_NE(updater.Current(1'000'000), nullptr);

  // Each bad frame is an error with its reason and leaves the 1.0 s mesh current.
  absl::Status s = updater.Update(Frame(1'100'000, 0), angles, 1'100'000);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("no returns"), std::string::npos) << s;
  RgbdFrame small = Frame(1'200'000);
  small.depth_mm = cv::Mat(24, 32, CV_16UC1, cv::Scalar(2000));
  s = updater.Update(small, angles, 1'200'000);
  EXPECT_NE(s.message().find("depth frame is 32x24 but the intrinsics are for 64x48"), std::string::npos) << s;
  // Joint angles 41 ms away from the depth frame: the pose would be wrong.
  s = updater.Update(Frame(1'300'000), angles, 1'341'000);
  EXPECT_EQ(s.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(s.message().find("41 ms apart, more than max_joint_skew_ms 40"), std::string::npos) << s;
  s = updater.Update(Frame(1'300'000), angles, 1'259'000);
  EXPECT_EQ(s.code(), absl::StatusCode::kFailedPrecondition) << "joint angles older than the frame count too";
  JointAngles broken = angles;
  broken["arm_joint"] = 9.0;
  EXPECT_FALSE(updater.Update(Frame(1'400'000), broken, 1'400'000).ok());
  // Out of order: older than the current mesh.
  s = updater.Update(Frame(900'000), angles, 900'000);
  EXPECT_NE(s.message().find("not newer"), std::string::npos) << s;

  auto kept = updater.Current(1'900'000);
  ASSERT_NE(kept, nullptr);
  EXPECT_EQ(kept->mesh.capture_us, 1'000'000);
  // Within the skew tolerance is fine, and a good frame replaces the mesh.
  ASSERT_TRUE(updater.Update(Frame(1'950'000, 2500), angles, 1'911'000).ok());
  EXPECT_EQ(updater.Current(1'950'000)->mesh.capture_us, 1'950'000);
  EXPECT_NEAR(updater.Current(1'950'000)->mesh.depth_m[0], 2.5f, 1e-6f);

  // keep_s = 1 s after capture: still there at exactly 1 s, gone after, and it stays gone.
  EXPECT_NE(updater.Current(2'950'000), nullptr);
  EXPECT_EQ(updater.Current(2'950'001), nullptr);
  EXPECT_EQ(updater.Current(1'960'000), nullptr);
  EXPECT_FALSE(updater.Update(Frame(3'000'000, 0), angles, 3'000'000).ok());
  EXPECT_EQ(updater.Current(3'000'000), nullptr);
  // Until a good frame comes.
  ASSERT_TRUE(updater.Update(Frame(3'100'000), angles, 3'100'000).ok());
  EXPECT_NE(updater.Current(3'100'000), nullptr);
}

TEST_F(DepthMeshUpdaterTest, MeshesHeldByReadersAreNeverChanged) {
  auto made = DepthMeshUpdater::Create(device_, *machine_, Sensor());
  ASSERT_TRUE(made.ok());
  DepthMeshUpdater& updater = **made;
  const JointAngles angles = machine_->NeutralPose();
  ASSERT_TRUE(updater.Update(Frame(1'000'000, 2000), angles, 1'000'000).ok());
  std::shared_ptr<const DepthMeshFrame> held = updater.Current(1'000'000);
  // Many frames later, with a reader holding the first all along, the held mesh is untouched
  // and the pool stays small: readers that let go are reused, nothing grows per frame.
  for (int f = 1; f <= 20; ++f) {
    const std::int64_t t = 1'000'000 + f * 66'667;
    ASSERT_TRUE(updater.Update(Frame(t, static_cast<std::uint16_t>(2000 + 10 * f)), angles, t).ok());
    std::shared_ptr<const DepthMeshFrame> latest = updater.Current(t);  // a reader of one frame
    ASSERT_NE(latest.get(), held.get());
  }
  EXPECT_EQ(held->mesh.capture_us, 1'000'000);
  EXPECT_FLOAT_EQ(held->mesh.depth_m[0], 2.0f);
  EXPECT_LE(updater.pool_size(), 3u);
  // Readers holding every pooled mesh: the next frame is refused, not written under them.
  std::vector<std::shared_ptr<const DepthMeshFrame>> readers = {held};
  std::int64_t t = 3'000'000;
  while (updater.pool_size() < DepthMeshUpdater::kMaxPool || readers.size() < DepthMeshUpdater::kMaxPool) {
    ASSERT_TRUE(updater.Update(Frame(t), angles, t).ok());
    readers.push_back(updater.Current(t));
    t += 66'667;
  }
  const absl::Status s = updater.Update(Frame(t), angles, t);
  EXPECT_EQ(s.code(), absl::StatusCode::kResourceExhausted) << s;
  readers.erase(readers.begin());
  held.reset();  // the first mesh is free again
  const absl::Status after = updater.Update(Frame(t), angles, t);
  EXPECT_TRUE(after.ok()) << after;
  EXPECT_EQ(updater.pool_size(), DepthMeshUpdater::kMaxPool);
}

}  // namespace
}  // namespace excaview::scene
