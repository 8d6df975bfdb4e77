// Operator view requests resolved at the edge: defaults, frames, limits and the geometry a
// frame reports. The expected poses are built by hand from the definitions in the proto
// (REP-103 body, R = Rz(yaw) Ry(pitch) Rx(roll), `upper` = `base` turned by the swing about z),
// not through the helpers the code under test uses.
#include "server/view_request.h"

#include <cmath>
#include <limits>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

namespace excaview::server {
namespace {

using ::testing::HasSubstr;

constexpr double kTol = 1e-9;

v1::ViewPose Pose(double x, double y, double z, double roll, double pitch, double yaw) {
  v1::ViewPose p;
  p.set_x_m(x);
  p.set_y_m(y);
  p.set_z_m(z);
  p.set_roll_rad(roll);
  p.set_pitch_rad(pitch);
  p.set_yaw_rad(yaw);
  return p;
}

void ExpectPoseNear(const v1::ViewPose& got, const v1::ViewPose& want) {
  EXPECT_NEAR(got.x_m(), want.x_m(), kTol);
  EXPECT_NEAR(got.y_m(), want.y_m(), kTol);
  EXPECT_NEAR(got.z_m(), want.z_m(), kTol);
  EXPECT_NEAR(got.roll_rad(), want.roll_rad(), kTol);
  EXPECT_NEAR(got.pitch_rad(), want.pitch_rad(), kTol);
  EXPECT_NEAR(got.yaw_rad(), want.yaw_rad(), kTol);
}

// The rotation about z by `a`, written out.
Eigen::Matrix3d Rz(double a) {
  Eigen::Matrix3d r;
  r << std::cos(a), -std::sin(a), 0,
       std::sin(a), std::cos(a), 0,
       0, 0, 1;
  return r;
}

v1::ViewRequest PoseRequest(const v1::ViewPose& pose, v1::PoseFrame frame) {
  v1::ViewRequest r;
  *r.mutable_pose() = pose;
  r.set_pose_frame(frame);
  r.set_width(640);
  r.set_height(480);
  return r;
}

TEST(ViewRequest, BasePoseIsTheUpperPoseTurnedBackByTheSwing) {
  const double swing = 0.7;
  const v1::ViewPose in_base = Pose(3.0, 1.0, 2.0, 0.1, 0.3, 0.5);
  // POSE_FRAME_UNSPECIFIED means BASE.
  for (v1::PoseFrame frame : {v1::POSE_FRAME_BASE, v1::POSE_FRAME_UNSPECIFIED}) {
    SCOPED_TRACE(v1::PoseFrame_Name(frame));
    auto view = ResolveViewRequest(PoseRequest(in_base, frame), ViewLimits());
    ASSERT_TRUE(view.ok()) << view.status();
    EXPECT_EQ(view->camera.frame, scene::ViewFrame::kBase);
    EXPECT_EQ(view->camera.projection, scene::Projection::kPinhole);
    EXPECT_EQ(view->camera.horizontal_fov_deg, 90.0);
    EXPECT_EQ(view->camera.width, 640);
    EXPECT_EQ(view->camera.height, 480);
    // The optical axis is the body's forward axis: (cos p cos y, cos p sin y, -sin p).
    const Eigen::Vector3d forward(std::cos(0.3) * std::cos(0.5), std::cos(0.3) * std::sin(0.5), -std::sin(0.3));
    EXPECT_TRUE(view->camera.parent_from_view.linear().col(2).isApprox(forward, kTol));
    EXPECT_TRUE(view->camera.parent_from_view.translation().isApprox(Eigen::Vector3d(3, 1, 2), kTol));

    const v1::ViewGeometry g = ViewGeometryToProto(view->camera, swing);
    ExpectPoseNear(g.pose_in_base(), in_base);
    // Turning back by the swing about z: the position rotates by -swing, the yaw drops by the
    // swing, roll and pitch (about axes after the yaw) stay.
    const double c = std::cos(swing), s = std::sin(swing);
    ExpectPoseNear(g.pose_in_upper(), Pose(c * 3.0 + s * 1.0, -s * 3.0 + c * 1.0, 2.0, 0.1, 0.3, 0.5 - swing));
  }
}

TEST(ViewRequest, UpperPosePassesThroughAndTurnsWithTheSwing) {
  const double swing = -1.2;
  const v1::ViewPose in_upper = Pose(-2.0, 4.0, 5.0, -0.2, 0.6, 1.0);
  auto view = ResolveViewRequest(PoseRequest(in_upper, v1::POSE_FRAME_UPPER), ViewLimits());
  ASSERT_TRUE(view.ok()) << view.status();
  EXPECT_EQ(view->camera.frame, scene::ViewFrame::kUpper);
  const v1::ViewGeometry g = ViewGeometryToProto(view->camera, swing);
  ExpectPoseNear(g.pose_in_upper(), in_upper);
  const double c = std::cos(swing), s = std::sin(swing);
  ExpectPoseNear(g.pose_in_base(), Pose(c * -2.0 - s * 4.0, s * -2.0 + c * 4.0, 5.0, -0.2, 0.6, 1.0 + swing));
}

TEST(ViewRequest, ProjectionModeAndArmMapToTheRenderer) {
  v1::ViewRequest r = PoseRequest(Pose(0, 0, 10, 0, M_PI / 2, 0), v1::POSE_FRAME_UPPER);
  r.set_projection(v1::PROJECTION_ORTHOGRAPHIC);
  auto view = ResolveViewRequest(r, ViewLimits());
  ASSERT_TRUE(view.ok()) << view.status();
  EXPECT_EQ(view->camera.projection, scene::Projection::kOrthographic);
  EXPECT_EQ(view->camera.metres_per_pixel, kDefaultBirdseyeMetresPerPixel);
  r.set_metres_per_pixel(0.05);
  EXPECT_EQ(ResolveViewRequest(r, ViewLimits())->camera.metres_per_pixel, 0.05);

  // Presets keep their own projection unless the request names one.
  v1::ViewRequest preset;
  preset.set_preset(v1::VIEW_PRESET_BIRDSEYE);
  EXPECT_EQ(ResolveViewRequest(preset, ViewLimits())->camera.projection, scene::Projection::kOrthographic);
  preset.set_projection(v1::PROJECTION_PINHOLE);
  EXPECT_EQ(ResolveViewRequest(preset, ViewLimits())->camera.projection, scene::Projection::kPinhole);
  preset.set_preset(v1::VIEW_PRESET_REAR);
  preset.set_projection(v1::PROJECTION_UNSPECIFIED);
  view = ResolveViewRequest(preset, ViewLimits());
  EXPECT_EQ(view->camera.projection, scene::Projection::kPinhole);
  EXPECT_EQ(view->camera.horizontal_fov_deg, 80.0);
  preset.set_projection(v1::PROJECTION_ORTHOGRAPHIC);
  view = ResolveViewRequest(preset, ViewLimits());
  EXPECT_EQ(view->camera.projection, scene::Projection::kOrthographic);
  EXPECT_EQ(view->camera.metres_per_pixel, kDefaultBirdseyeMetresPerPixel);

  const std::pair<v1::RenderMode, scene::RenderMode> modes[] = {
      {v1::RENDER_MODE_UNSPECIFIED, scene::RenderMode::kProposed},
      {v1::RENDER_MODE_PROPOSED, scene::RenderMode::kProposed},
      {v1::RENDER_MODE_CONVENTIONAL, scene::RenderMode::kConventional}};
  for (const auto& [mode, want] : modes) {
    v1::ViewRequest m;
    m.set_mode(mode);
    EXPECT_EQ(ResolveViewRequest(m, ViewLimits())->options.mode, want) << v1::RenderMode_Name(mode);
  }
  const std::pair<v1::ArmStyle, scene::ArmStyle> arms[] = {{v1::ARM_STYLE_UNSPECIFIED, scene::ArmStyle::kSolid},
                                                           {v1::ARM_STYLE_SOLID, scene::ArmStyle::kSolid},
                                                           {v1::ARM_STYLE_GHOST, scene::ArmStyle::kGhost},
                                                           {v1::ARM_STYLE_HIDDEN, scene::ArmStyle::kHidden}};
  for (const auto& [arm, want] : arms) {
    v1::ViewRequest a;
    a.set_arm(arm);
    EXPECT_EQ(ResolveViewRequest(a, ViewLimits())->options.arm, want) << v1::ArmStyle_Name(arm);
  }
}

TEST(ViewRequest, SizesDefaultAndFollowSixteenByNine) {
  v1::ViewRequest r;
  auto view = ResolveViewRequest(r, ViewLimits());
  EXPECT_EQ(view->camera.width, 1280);
  EXPECT_EQ(view->camera.height, 720);
  r.set_width(640);
  view = ResolveViewRequest(r, ViewLimits());
  EXPECT_EQ(view->camera.height, 360);
  r.set_width(0);
  r.set_height(100);  // 177.8 wide
  view = ResolveViewRequest(r, ViewLimits());
  EXPECT_EQ(view->camera.width, 178);
}

TEST(ViewRequest, MaxFpsIsCappedByTheDaemonLimit) {
  // No daemon cap: the viewer's own, 0 (no cap) included.
  for (double fps : {0.0, 7.5, 200.0}) {
    v1::ViewRequest r;
    r.set_max_fps(fps);
    EXPECT_EQ(ResolveViewRequest(r, ViewLimits())->max_fps, fps);
  }
  // A daemon cap of 15: no cap and anything above become 15, slower requests stay.
  ViewLimits limits;
  limits.max_fps = 15.0;
  const std::pair<double, double> cases[] = {{0.0, 15.0}, {7.5, 7.5}, {15.0, 15.0}, {15.01, 15.0}, {60.0, 15.0}};
  for (const auto& [fps, want] : cases) {
    v1::ViewRequest r;
    r.set_max_fps(fps);
    EXPECT_EQ(ResolveViewRequest(r, limits)->max_fps, want) << "requested " << fps;
  }
}

// Every malformed field is INVALID_ARGUMENT with the field's name; a size above the daemon's
// limit is RESOURCE_EXHAUSTED.
TEST(ViewRequest, BadFieldsAreErrorsNamingTheField) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  for (int field = 0; field < 6; ++field) {
    for (double bad : {nan, inf, -inf}) {
      double v[6] = {1, 2, 3, 0.1, 0.2, 0.3};
      v[field] = bad;
      auto view = ResolveViewRequest(PoseRequest(Pose(v[0], v[1], v[2], v[3], v[4], v[5]), v1::POSE_FRAME_BASE), ViewLimits());
      EXPECT_EQ(view.status().code(), absl::StatusCode::kInvalidArgument) << "coordinate " << field << " = " << bad;
      EXPECT_THAT(view.status().message(), HasSubstr("pose")) << "coordinate " << field;
    }
  }

  struct Case {
    const char* field;
    void (*set)(v1::ViewRequest*);
  };
  const Case cases[] = {
      {"width and height", [](v1::ViewRequest* r) { r->set_width(-1); }},
      {"width and height", [](v1::ViewRequest* r) { r->set_height(-5); }},
      {"metres_per_pixel", [](v1::ViewRequest* r) { r->set_metres_per_pixel(10.0); }},
      {"metres_per_pixel", [](v1::ViewRequest* r) { r->set_metres_per_pixel(-0.1); }},
      {"metres_per_pixel", [](v1::ViewRequest* r) { r->set_metres_per_pixel(std::nan("")); }},
      {"horizontal_fov_deg", [](v1::ViewRequest* r) { r->set_horizontal_fov_deg(170.0); }},
      {"horizontal_fov_deg", [](v1::ViewRequest* r) { r->set_horizontal_fov_deg(1.0); }},
      {"preset", [](v1::ViewRequest* r) { r->set_preset(static_cast<v1::ViewPreset>(99)); }},
      {"mode", [](v1::ViewRequest* r) { r->set_mode(static_cast<v1::RenderMode>(99)); }},
      {"arm", [](v1::ViewRequest* r) { r->set_arm(static_cast<v1::ArmStyle>(99)); }},
      {"ghost_opacity", [](v1::ViewRequest* r) { r->set_ghost_opacity(1.5); }},
      {"depth_layers.height_range_m", [](v1::ViewRequest* r) { r->mutable_depth_layers()->set_height_range_m(101.0); }},
      {"depth_layers.points", [](v1::ViewRequest* r) { r->mutable_depth_layers()->set_points(static_cast<v1::Toggle>(7)); }},
      {"jpeg_quality", [](v1::ViewRequest* r) { r->set_jpeg_quality(101); }},
      {"max_fps", [](v1::ViewRequest* r) { r->set_max_fps(-1.0); }},
      {"max_fps", [](v1::ViewRequest* r) { r->set_max_fps(std::numeric_limits<double>::infinity()); }},
  };
  for (const Case& c : cases) {
    v1::ViewRequest r;
    c.set(&r);
    auto view = ResolveViewRequest(r, ViewLimits());
    EXPECT_EQ(view.status().code(), absl::StatusCode::kInvalidArgument) << c.field << ": " << view.status();
    EXPECT_THAT(view.status().message(), HasSubstr(c.field));
  }

  ViewLimits limits;
  limits.max_width = 1920;
  limits.max_height = 1080;
  v1::ViewRequest big;
  big.set_width(1921);
  big.set_height(1080);
  auto view = ResolveViewRequest(big, limits);
  EXPECT_EQ(view.status().code(), absl::StatusCode::kResourceExhausted) << view.status();
  EXPECT_THAT(view.status().message(), HasSubstr("1921x1080"));
  big.set_width(1920);
  EXPECT_TRUE(ResolveViewRequest(big, limits).ok());
}

// What a client does to freeze its view: send the frame's pose_in_base back as an explicit
// pose. That view is the same one at this swing and stays put in `base` when the cab turns.
TEST(ViewRequest, GeometrySentBackAsAPoseIsTheSameView) {
  const double swing = 0.9;
  for (v1::ViewPreset preset : {v1::VIEW_PRESET_REAR, v1::VIEW_PRESET_OPERATOR, v1::VIEW_PRESET_FRONT_HIGH,
                                v1::VIEW_PRESET_BIRDSEYE}) {
    SCOPED_TRACE(v1::ViewPreset_Name(preset));
    v1::ViewRequest first;
    first.set_preset(preset);
    first.set_width(800);
    first.set_height(600);
    auto a = ResolveViewRequest(first, ViewLimits());
    ASSERT_TRUE(a.ok()) << a.status();
    const v1::ViewGeometry ga = ViewGeometryToProto(a->camera, swing);
    EXPECT_EQ(ga.width(), 800);
    EXPECT_EQ(ga.height(), 600);
    if (a->camera.projection == scene::Projection::kPinhole) {
      EXPECT_EQ(ga.projection(), v1::PROJECTION_PINHOLE);
      EXPECT_EQ(ga.horizontal_fov_deg(), a->camera.horizontal_fov_deg);
      EXPECT_EQ(ga.metres_per_pixel(), 0.0);
    } else {
      EXPECT_EQ(ga.projection(), v1::PROJECTION_ORTHOGRAPHIC);
      EXPECT_EQ(ga.metres_per_pixel(), a->camera.metres_per_pixel);
      EXPECT_EQ(ga.horizontal_fov_deg(), 0.0);
    }

    v1::ViewRequest second = PoseRequest(ga.pose_in_base(), v1::POSE_FRAME_BASE);
    second.set_width(ga.width());
    second.set_height(ga.height());
    second.set_projection(ga.projection());
    second.set_horizontal_fov_deg(ga.horizontal_fov_deg());
    second.set_metres_per_pixel(ga.metres_per_pixel());
    auto b = ResolveViewRequest(second, ViewLimits());
    ASSERT_TRUE(b.ok()) << b.status();
    EXPECT_EQ(b->camera.projection, a->camera.projection);
    if (a->camera.projection == scene::Projection::kPinhole) {
      EXPECT_EQ(b->camera.horizontal_fov_deg, a->camera.horizontal_fov_deg);
    } else {
      EXPECT_EQ(b->camera.metres_per_pixel, a->camera.metres_per_pixel);
    }
    // The preset is in `upper`; the pose sent back is in `base`: base_from_upper = Rz(swing).
    // Compared as transforms: straight down (birdseye) roll and yaw are not unique.
    Eigen::Isometry3d base_from_upper = Eigen::Isometry3d::Identity();
    base_from_upper.linear() = Rz(swing);
    EXPECT_TRUE(b->camera.parent_from_view.isApprox(base_from_upper * a->camera.parent_from_view, kTol))
        << b->camera.parent_from_view.matrix() << "\nwant\n" << (base_from_upper * a->camera.parent_from_view).matrix();
    // Its geometry at the same swing gives both poses back.
    const v1::ViewGeometry gb = ViewGeometryToProto(b->camera, swing);
    EXPECT_EQ(gb.projection(), ga.projection());
    ExpectPoseNear(gb.pose_in_base(), ga.pose_in_base());
    ExpectPoseNear(gb.pose_in_upper(), ga.pose_in_upper());
    // The cab turns on: the frozen view stays put in `base`.
    ExpectPoseNear(ViewGeometryToProto(b->camera, swing + 0.5).pose_in_base(), ga.pose_in_base());
  }
}

}  // namespace
}  // namespace excaview::server
