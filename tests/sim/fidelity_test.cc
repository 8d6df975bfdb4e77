// Fidelity of arm removal against the simulator's ground truth (seed 000 §3.3.2).
#include "sim/fidelity.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <limits>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "scene/dome_texture.h"
#include "scene/image_io.h"
#include "scene/virtual_camera.h"

#include <opencv2/imgproc.hpp>

#include <gtest/gtest.h>

#include "sim/sim_rig.h"
#include "sim_world.h"

namespace excaview::sim {
namespace {

using FidelityTest = SimWorldTest<512>;

void Print(const char* what, double t, const FidelityReport& r) {
  std::printf("%s t=%.1f s: occluded %ld px, recoverable %ld px, restored %.1f %% of occluded, %.1f %% of "
              "recoverable, remnants %.2f %%, NCC %.4f over %ld px\n",
              what, t, r.occluded_px, r.recoverable_px, 100 * r.recovered_share_of_occluded,
              100 * r.recovered_share_of_recoverable, 100 * r.remnant_share, r.ncc, r.ncc_px);
  // EXCAVIEW_FIDELITY_DUMP=DIR keeps the images for a look.
  if (const char* dir = std::getenv("EXCAVIEW_FIDELITY_DUMP")) {
    const std::string prefix = std::string(dir) + "/" + what + "_" + std::to_string(static_cast<int>(t * 10));
    (void)scene::WriteImage(prefix + "_proposed.png", r.proposed);
    (void)scene::WriteImage(prefix + "_conventional.png", r.conventional);
    (void)scene::WriteImage(prefix + "_truth.png", r.truth);
    cv::Mat mask_rgb;
    cv::Mat channels[] = {r.occluded_mask, r.occluded_mask, r.occluded_mask};
    cv::merge(channels, 3, mask_rgb);
    (void)scene::WriteImage(prefix + "_occluded.png", mask_rgb);
  }
}

// Instants of the digging cycle: reaching out, digging, lifting, swinging, dumping, back.
constexpr double kTimes[] = {1.0, 4.0, 7.5, 10.0, 12.5, 15.5};

// Sums the measures over kTimes in a 21 m x 21 m bird's-eye view.
FidelityReport OverTheCycle(const Simulator& sim, const scene::Renderer& renderer, scene::RenderMode mode,
                            scene::DomeSampling dome = scene::DomeSampling::kCameras) {
  FidelityReport total;
  for (double t : kTimes) {
    FidelityOptions options;
    options.time_s = t;
    options.size_px = 700;
    options.metres_per_pixel = 0.03;
    options.judged_mode = mode;
    options.dome = dome;
    auto report = EvaluateFidelity(sim, renderer, options);
    EXPECT_TRUE(report.ok()) << report.status();
    if (!report.ok()) break;
    Print(mode == scene::RenderMode::kProposed ? "proposed" : "conventional", t, *report);
    total.Accumulate(*report);
  }
  return total;
}

TEST_F(FidelityTest, ArmRemovalRestoresWhatAnUnblockedCameraSees) {
  const FidelityReport total = OverTheCycle(*sim_, *renderer_, scene::RenderMode::kProposed);
  Print("proposed, all instants", 0.0, total);
  // The arm really hides ground in the conventional image over the cycle.
  EXPECT_GT(total.occluded_px, 5000);
  EXPECT_GT(total.recoverable_px, total.occluded_px / 4);
  EXPECT_GE(total.recovered_share_of_recoverable, 0.95);
  EXPECT_LT(total.remnant_share, 0.005);
}

// The same through the dome texture (the daemon's default): the frame's camera masks are
// applied when its texels are blended.
TEST_F(FidelityTest, ArmRemovalHoldsThroughTheDomeTexture) {
  auto textured = MakeTexturedRenderer();
  ASSERT_NE(textured, nullptr);
  const FidelityReport total = OverTheCycle(*sim_, *textured, scene::RenderMode::kProposed, scene::DomeSampling::kTexture);
  Print("proposed through the dome texture, all instants", 0.0, total);
  EXPECT_GT(total.occluded_px, 5000);
  EXPECT_GE(total.recovered_share_of_recoverable, 0.95);
  EXPECT_LT(total.remnant_share, 0.005);
  const FidelityReport off = OverTheCycle(*sim_, *textured, scene::RenderMode::kConventional, scene::DomeSampling::kTexture);
  EXPECT_LT(off.recovered_share_of_recoverable, 0.5);
  EXPECT_GT(off.remnant_share, 0.5);
}

TEST_F(FidelityTest, FailsWhenOcclusionHandlingIsOff) {
  const FidelityReport total = OverTheCycle(*sim_, *renderer_, scene::RenderMode::kConventional);
  Print("conventional, all instants", 0.0, total);
  // Without arm removal the arm stays where it was: the same checks must fail.
  EXPECT_GT(total.occluded_px, 5000);
  EXPECT_LT(total.recovered_share_of_recoverable, 0.5);
  EXPECT_GT(total.remnant_share, 0.5);
}

// A daemon may decode the camera JPEGs at half size: the frame then starts its pyramid there
// and views sample the halved images with the calibration's (full-size) coordinates scaled.
TEST_F(FidelityTest, HalvedCameraImagesRenderTheSameViewSofter) {
  const scene::JointAngles angles = DiggingCycle::At(7.5);
  auto images = sim_->RenderCameras(angles);
  ASSERT_TRUE(images.ok());
  std::vector<cv::Mat> halved, wrong;
  for (const cv::Mat& im : *images) {
    halved.emplace_back();
    cv::resize(im, halved.back(), cv::Size((im.cols + 1) / 2, (im.rows + 1) / 2), 0, 0, cv::INTER_AREA);
    wrong.emplace_back();
    cv::resize(im, wrong.back(), cv::Size(im.cols * 3 / 4, im.rows * 3 / 4), 0, 0, cv::INTER_AREA);
  }
  auto full = renderer_->PrepareFrame(angles, *images);
  auto half = renderer_->PrepareFrame(angles, halved);
  ASSERT_TRUE(full.ok()) << full.status();
  ASSERT_TRUE(half.ok()) << half.status();
  for (int level : (*half)->base_level) EXPECT_EQ(level, 1);
  for (int level : (*full)->base_level) EXPECT_EQ(level, 0);
  auto bad = renderer_->PrepareFrame(angles, wrong);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("or a halving of it"), std::string::npos) << bad.status();

  auto view = scene::ViewPreset("rear", 400, 240);
  ASSERT_TRUE(view.ok());
  cv::Mat a, b, diff;
  renderer_->Render(**full, *view, {scene::RenderMode::kProposed, scene::ArmStyle::kHidden}, &a);
  renderer_->Render(**half, *view, {scene::RenderMode::kProposed, scene::ArmStyle::kHidden}, &b);
  cv::absdiff(a, b, diff);
  const double mean = cv::mean(diff.reshape(1))[0];
  std::printf("halved camera images: mean difference %.2f levels\n", mean);
  EXPECT_GT(mean, 0.05);  // the halved images were used
  EXPECT_LT(mean, 6.0);   // and in the right places: sampled at full-size coordinates they would scramble the view
  cv::Mat ga, gb;
  cv::cvtColor(a, ga, cv::COLOR_RGB2GRAY);
  cv::cvtColor(b, gb, cv::COLOR_RGB2GRAY);
  cv::Mat ncc;
  cv::matchTemplate(ga, gb, ncc, cv::TM_CCOEFF_NORMED);
  EXPECT_GT(ncc.at<float>(0, 0), 0.95);
}

// The daemon poses the machine while it decodes the cameras: the two halves make the frame
// PrepareFrame makes, with one camera unusable too, and report PrepareFrame's errors.
TEST_F(FidelityTest, PosingAndFinishingMakeWhatPrepareFrameMakes) {
  const scene::JointAngles angles = DiggingCycle::At(7.5);
  auto images = sim_->RenderCameras(angles);
  ASSERT_TRUE(images.ok());
  const scene::CameraMask usable = 0b1101;
  auto whole = renderer_->PrepareFrame(angles, *images, usable);
  ASSERT_TRUE(whole.ok()) << whole.status();
  auto posed = renderer_->PoseFrame(angles);
  ASSERT_TRUE(posed.ok()) << posed.status();
  auto halves = renderer_->FinishFrame(*posed, *images, usable);
  ASSERT_TRUE(halves.ok()) << halves.status();
  const scene::FrameState& a = **whole;
  const scene::FrameState& b = **halves;
  EXPECT_EQ(a.vertex_mask, b.vertex_mask);
  EXPECT_EQ(a.triangle_mask, b.triangle_mask);
  EXPECT_EQ(a.conventional_triangle_mask, b.conventional_triangle_mask);
  EXPECT_EQ(a.base_level, b.base_level);
  EXPECT_EQ(a.usable_cameras, b.usable_cameras);
  EXPECT_FALSE(b.conventional_triangle_mask.empty());  // camera 1 is out
  // A triangle keeps a camera where all three of its vertices do (the posing computes the
  // triangles' masks before the usable cameras are known, and the finishing clears theirs).
  const std::vector<std::uint32_t>& tri = renderer_->dome().indices;
  ASSERT_EQ(b.triangle_mask.size(), tri.size() / 3);
  size_t wrong_triangles = 0, with_camera_1 = 0, with_camera_0 = 0;
  for (size_t t = 0; t < b.triangle_mask.size(); ++t) {
    const scene::CameraMask m = b.vertex_mask[tri[3 * t]] & b.vertex_mask[tri[3 * t + 1]] & b.vertex_mask[tri[3 * t + 2]];
    wrong_triangles += b.triangle_mask[t] != m;
    with_camera_1 += (b.triangle_mask[t] & 0b10) != 0;
    with_camera_0 += (b.triangle_mask[t] & 0b01) != 0;
  }
  EXPECT_EQ(wrong_triangles, 0u);
  EXPECT_EQ(with_camera_1, 0u);
  EXPECT_GT(with_camera_0, b.triangle_mask.size() / 10);
  auto view = scene::ViewPreset("rear", 400, 240);
  ASSERT_TRUE(view.ok());
  for (const scene::RenderMode mode : {scene::RenderMode::kProposed, scene::RenderMode::kConventional}) {
    cv::Mat ra, rb, diff;
    renderer_->Render(a, *view, {mode, scene::ArmStyle::kSolid}, &ra);
    renderer_->Render(b, *view, {mode, scene::ArmStyle::kSolid}, &rb);
    cv::absdiff(ra, rb, diff);
    EXPECT_EQ(cv::countNonZero(diff.reshape(1)), 0);
  }
  // The errors.
  EXPECT_EQ(renderer_->FinishFrame(nullptr, *images).status().code(), absl::StatusCode::kInvalidArgument);
  std::vector<cv::Mat> wrong = *images;
  cv::resize(wrong[2], wrong[2], cv::Size(100, 100));
  auto bad = renderer_->FinishFrame(*renderer_->PoseFrame(angles), wrong);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("or a halving of it"), std::string::npos) << bad.status();
  scene::JointAngles nan = angles;
  nan.begin()->second = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(renderer_->PoseFrame(nan).ok());
}

// The machine model drawn by the renderer covers exactly the pixels where the simulator's true
// view sees the machine, and ghosting mixes it with the restored background.
TEST_F(FidelityTest, MachineIsDrawnWhereTheTruthSeesIt) {
  // Mid-swing, so that base and upper differ and a frame mix-up would show.
  const scene::JointAngles angles = DiggingCycle::At(10.0);
  ASSERT_LT(angles.at("swing_joint"), -0.3);
  auto images = sim_->RenderCameras(angles);
  ASSERT_TRUE(images.ok());
  auto frame = renderer_->PrepareFrame(angles, *images);
  ASSERT_TRUE(frame.ok());
  for (const char* preset : {"rear", "front-high", "left"}) {
    auto view = scene::ViewPreset(preset, 480, 270);
    ASSERT_TRUE(view.ok());
    cv::Mat solid, hidden, ghost, labels;
    renderer_->Render(**frame, *view, {scene::RenderMode::kProposed, scene::ArmStyle::kSolid}, &solid);
    renderer_->Render(**frame, *view, {scene::RenderMode::kProposed, scene::ArmStyle::kHidden}, &hidden);
    renderer_->Render(**frame, *view, {scene::RenderMode::kProposed, scene::ArmStyle::kGhost}, &ghost);
    ASSERT_TRUE(sim_->RenderTruth(*view, angles, true, &labels).ok());
    long both = 0, either = 0, ghost_between = 0, drawn = 0;
    for (int y = 0; y < solid.rows; ++y) {
      for (int x = 0; x < solid.cols; ++x) {
        const bool truth_machine = labels.at<std::uint8_t>(y, x) == static_cast<std::uint8_t>(TruthLabel::kMachine);
        const cv::Vec3b s = solid.at<cv::Vec3b>(y, x), h = hidden.at<cv::Vec3b>(y, x), g = ghost.at<cv::Vec3b>(y, x);
        const bool render_machine = s != h;
        both += truth_machine && render_machine;
        either += truth_machine || render_machine;
        if (render_machine) {
          ++drawn;
          bool between = true;
          for (int c = 0; c < 3; ++c) between &= g[c] >= std::min(s[c], h[c]) - 1 && g[c] <= std::max(s[c], h[c]) + 1;
          ghost_between += between;
        }
      }
    }
    // Pixels where solid and hidden happen to agree in colour count as "not drawn": a few.
    const double iou = either ? double(both) / either : 0.0;
    std::printf("%s: machine IoU with the truth %.4f over %ld px\n", preset, iou, either);
    EXPECT_GT(either, 1000) << preset;
    EXPECT_GT(iou, 0.97) << preset;
    EXPECT_GT(ghost_between, drawn * 99 / 100) << preset;
  }
}

// The dome texture is a resampling of what the cameras show: views through it look like
// views straight from the cameras (a little softer), in every mode and arm style, and renders
// that blend the same frame's tiles concurrently get what one render alone gets.
// The simulated cameras at time t of the digging cycle, prepared by `renderer`.
absl::StatusOr<std::shared_ptr<const scene::FrameState>> PrepareAt(const Simulator& sim, const scene::Renderer& renderer,
                                                                   double t) {
  const scene::JointAngles angles = DiggingCycle::At(t);
  auto images = sim.RenderCameras(angles);
  if (!images.ok()) return images.status();
  return renderer.PrepareFrame(angles, *images);
}

TEST_F(FidelityTest, SmoothTextureBlocksRenderWhatTheTilesRender) {
  // Blocks of 8 x 8 pixels interpolate their texture coordinates from their corners and
  // place and sample four pixels at a time; the 4 x 4 tiles evaluate the dome per pixel. The
  // interpolation is held to 0.02 texels at its check points, so the two differ by a level or
  // two at a tenth of a percent of the pixels (more at sharp edges), not more: a wrong texel,
  // fraction or tile would show all over. The tiles then evaluate every pixel exactly.
  auto textured = MakeTexturedRenderer();
  ASSERT_NE(textured, nullptr);
  auto frame = PrepareAt(*sim_, *textured, 7.5);
  ASSERT_TRUE(frame.ok()) << frame.status();
  for (const char* preset : {"rear", "birdseye", "front-high"}) {
    auto view = scene::ViewPreset(preset, 400, 240, 0.05);
    ASSERT_TRUE(view.ok());
    scene::RenderOptions options;
    options.dome = scene::DomeSampling::kTexture;
    cv::Mat blocks, tiles, diff;
    textured->set_smooth_texture_blocks(true);
    textured->Render(**frame, *view, options, &blocks);
    textured->set_smooth_texture_blocks(false);
    textured->Render(**frame, *view, options, &tiles);
    textured->set_smooth_texture_blocks(true);
    cv::absdiff(blocks, tiles, diff);
    diff = diff.reshape(1);
    double worst = 0;
    cv::minMaxLoc(diff, nullptr, &worst);
    const double mean = cv::mean(diff)[0];
    const double over_two = static_cast<double>(cv::countNonZero(diff > 2)) / static_cast<double>(diff.total());
    std::printf("%s: blocks vs tiles mean difference %.3f levels, %.4f %% over 2, worst %.0f\n", preset, mean,
                100 * over_two, worst);
    EXPECT_LT(mean, 0.05) << preset;      // 0.010 - 0.016 measured
    EXPECT_LT(over_two, 0.003) << preset;  // 0.06 - 0.11 %
  }
}

TEST_F(FidelityTest, AMovingViewStopsWhereItsAbandonAsks) {
  // A server drops a frame of an older sensor state once a newer one is ready: Render asks
  // `abandon` between rows of blocks with the share shaded so far. Never true, the picture is
  // the one rendered without asking; true from half way, the render ends there unfinished
  // and says so, having asked with shares from 0 to about a half.
  auto textured = MakeTexturedRenderer();
  ASSERT_NE(textured, nullptr);
  auto frame = PrepareAt(*sim_, *textured, 7.5);
  ASSERT_TRUE(frame.ok()) << frame.status();
  auto view = scene::ViewPreset("front-high", 400, 240, 0.05);
  ASSERT_TRUE(view.ok());
  scene::RenderOptions options;
  options.dome = scene::DomeSampling::kTexture;
  // A view cache renders a pose on the moving path until its third render in a row (then it
  // is held): each cache here renders the same pose at most twice.
  scene::ViewCache cache;
  cv::Mat plain, asked, stopped;
  ASSERT_TRUE(textured->Render(**frame, *view, options, &plain, &cache));
  std::mutex mu;
  std::vector<double> shares;
  const std::function<bool(double)> never = [&](double share) {
    std::lock_guard<std::mutex> lock(mu);
    shares.push_back(share);
    return false;
  };
  scene::ViewCache cache2;
  ASSERT_TRUE(textured->Render(**frame, *view, options, &asked, &cache2, &never));
  cv::Mat diff;
  cv::absdiff(plain, asked, diff);
  EXPECT_EQ(cv::countNonZero(diff.reshape(1)), 0);
  // Once before the shading and once per row of 8 x 8 blocks.
  EXPECT_EQ(shares.size(), 1u + (240u + 7u) / 8u);
  EXPECT_EQ(*std::min_element(shares.begin(), shares.end()), 0.0);
  EXPECT_LT(*std::max_element(shares.begin(), shares.end()), 1.0);

  shares.clear();
  const std::function<bool(double)> half = [&](double share) {
    std::lock_guard<std::mutex> lock(mu);
    shares.push_back(share);
    return share >= 0.5;
  };
  stopped = cv::Mat(plain.size(), plain.type(), cv::Scalar(1, 2, 3));
  EXPECT_FALSE(textured->Render(**frame, *view, options, &stopped, &cache2, &half));
  ASSERT_FALSE(shares.empty());
  EXPECT_GE(*std::max_element(shares.begin(), shares.end()), 0.5);
  EXPECT_LT(shares.size(), 1u + (240u + 7u) / 8u);  // it stopped before the last rows
  // Not every row was shaded: some still hold what the picture held before.
  cv::absdiff(plain, stopped, diff);
  EXPECT_GT(cv::countNonZero(diff.reshape(1)), static_cast<int>(plain.total()) / 10);
}

// A view through the dome texture with one of the renderer's reference switches on (its
// default) and off, and with the arm hidden (what differs from it is the machine).
struct SwitchedRenders {
  cv::Mat on, off, hidden;
};
SwitchedRenders RenderSwitched(scene::Renderer& renderer, const scene::FrameState& frame, const scene::VirtualCamera& view,
                               void (scene::Renderer::*set)(bool), scene::ArmStyle arm = scene::ArmStyle::kSolid) {
  scene::RenderOptions options;
  options.dome = scene::DomeSampling::kTexture;
  options.arm = arm;
  SwitchedRenders out;
  renderer.Render(frame, view, options, &out.on);
  (renderer.*set)(false);
  renderer.Render(frame, view, options, &out.off);
  (renderer.*set)(true);
  options.arm = scene::ArmStyle::kHidden;
  renderer.Render(frame, view, options, &out.hidden);
  return out;
}

TEST_F(FidelityTest, MachineFrontFacesAloneRenderWhatBothFacesRender) {
  // Through the texture the machine's raster drops the back faces of links seen from outside
  // their boxes. The links are closed meshes wound outwards, so the pictures must agree but
  // for the odd pixel where a mesh has a gap; a wrong sign would drop the faces that show
  // (percents of the view), and the operator's seat inside the cab needs the cab's both faces.
  auto textured = MakeTexturedRenderer();
  ASSERT_NE(textured, nullptr);
  for (double t : {1.0, 7.5}) {
    auto frame = PrepareAt(*sim_, *textured, t);
    ASSERT_TRUE(frame.ok()) << frame.status();
    for (const char* preset : {"rear", "left", "right", "front-high", "birdseye", "operator"}) {
      auto view = scene::ViewPreset(preset, 400, 240, 0.05);
      ASSERT_TRUE(view.ok());
      const SwitchedRenders r = RenderSwitched(*textured, **frame, *view, &scene::Renderer::set_machine_front_faces_only);
      const cv::Mat &front = r.on, &both = r.off, &hidden = r.hidden;
      auto differing = [](const cv::Mat& a, const cv::Mat& b) {
        cv::Mat diff, worst;
        cv::absdiff(a, b, diff);
        cv::Mat channels[3];
        cv::split(diff, channels);
        worst = cv::max(cv::max(channels[0], channels[1]), channels[2]);
        return cv::countNonZero(worst > 8);
      };
      const int machine = differing(both, hidden), dropped = differing(front, both);
      std::printf("t=%.1f %s: machine on %d px, %d px differ with front faces alone\n", t, preset, machine, dropped);
      EXPECT_GT(machine, 500) << preset;  // the machine is in the view
      EXPECT_LE(dropped, static_cast<int>(0.0002 * front.total())) << preset;
    }
  }
}

TEST_F(FidelityTest, MachineTilesWithoutTheDomeRenderWhatTheyRenderWithIt) {
  // A solid machine's tile skips the dome when every hit lies inside the dome's solid with
  // the eye, which makes the dome farther than the hit. Where a hit is outside (the bucket
  // below the ground in the pit, a link past the wall) the dome is evaluated as before, so the
  // picture must not change by a single value. Counting every hit as inside (a change made to
  // see this test fail) changes 6 - 339 values in four of the five presets at t = 4 s, where
  // the bucket digs below the ground. A ghosted arm needs the dome behind it, and from an eye
  // outside the dome the wall is in front of the machine: neither may skip it (skipping it
  // anyway changes 11 602 - 283 237 values a view, and 2 784 - 3 408 from outside).
  auto textured = MakeTexturedRenderer();
  ASSERT_NE(textured, nullptr);
  scene::VirtualCamera outside;  // 30 m out, outside the wall's ball, looking at the machine
  outside.projection = scene::Projection::kPinhole;
  outside.frame = scene::ViewFrame::kBase;
  outside.width = 400;
  outside.height = 240;
  outside.horizontal_fov_deg = 60.0;
  outside.parent_from_view = scene::OpticalFromBodyPose({30.0, 0.0, 8.0}, {0.0, std::atan2(7.0, 30.0), M_PI});
  for (double t : {1.0, 4.0, 7.5}) {
    auto frame = PrepareAt(*sim_, *textured, t);
    ASSERT_TRUE(frame.ok()) << frame.status();
    for (const char* preset : {"rear", "left", "right", "front-high", "operator"}) {
      auto view = scene::ViewPreset(preset, 400, 240, 0.05);
      ASSERT_TRUE(view.ok());
      for (const scene::ArmStyle arm : {scene::ArmStyle::kSolid, scene::ArmStyle::kGhost}) {
        const SwitchedRenders r =
            RenderSwitched(*textured, **frame, *view, &scene::Renderer::set_machine_tiles_skip_dome, arm);
        cv::Mat diff;
        cv::absdiff(r.off, r.hidden, diff);
        EXPECT_GT(cv::countNonZero(diff.reshape(1)), 1000) << preset << " t=" << t;  // the machine is in the view
        cv::absdiff(r.on, r.off, diff);
        EXPECT_EQ(cv::countNonZero(diff.reshape(1)), 0) << preset << " t=" << t;
      }
    }
    const SwitchedRenders r = RenderSwitched(*textured, **frame, outside, &scene::Renderer::set_machine_tiles_skip_dome);
    cv::Mat diff;
    cv::absdiff(r.on, r.off, diff);
    EXPECT_EQ(cv::countNonZero(diff.reshape(1)), 0) << "outside t=" << t;
  }
}

TEST_F(FidelityTest, DomeTextureRendersWhatTheCamerasRender) {
  auto textured = MakeTexturedRenderer();
  ASSERT_NE(textured, nullptr);
  auto frame = PrepareAt(*sim_, *textured, 7.5);
  ASSERT_TRUE(frame.ok()) << frame.status();
  const char* presets[] = {"rear", "birdseye", "front-high", "operator"};
  for (const char* preset : presets) {
    auto view = scene::ViewPreset(preset, 400, 240, 0.05);
    ASSERT_TRUE(view.ok());
    for (auto mode : {scene::RenderMode::kProposed, scene::RenderMode::kConventional}) {
      for (auto arm : {scene::ArmStyle::kSolid, scene::ArmStyle::kGhost}) {
        scene::RenderOptions options{mode, arm};
        cv::Mat cameras, texture, diff, gc, gt, ncc;
        textured->Render(**frame, *view, options, &cameras);
        options.dome = scene::DomeSampling::kTexture;
        textured->Render(**frame, *view, options, &texture);
        cv::absdiff(cameras, texture, diff);
        cv::cvtColor(cameras, gc, cv::COLOR_RGB2GRAY);
        cv::cvtColor(texture, gt, cv::COLOR_RGB2GRAY);
        cv::matchTemplate(gc, gt, ncc, cv::TM_CCOEFF_NORMED);
        const double mean = cv::mean(diff.reshape(1))[0];
        std::printf("%s %s: texture vs cameras mean difference %.2f levels, NCC %.4f\n", preset,
                    mode == scene::RenderMode::kProposed ? "proposed" : "conventional", mean, ncc.at<float>(0, 0));
        EXPECT_LT(mean, 3.0) << preset;
        EXPECT_GT(ncc.at<float>(0, 0), 0.97) << preset;
      }
    }
  }
  EXPECT_GT((*frame)->texture[0]->tiles_filled(), 0);
  EXPECT_GT((*frame)->texture[1]->tiles_filled(), 0);  // each mode blends its own texture

  // A view held still gets its view cache in either sampling: through the cameras from its
  // second frame, through the texture from its third (a moving viewer may render one pose
  // twice). From then on the texture path renders what the camera path renders, pixel for
  // pixel, even though its earlier frames left the machine, not the dome, in the cache's raster.
  {
    auto view = scene::ViewPreset("rear", 400, 240);
    scene::ViewCache through_texture, through_cameras;
    scene::RenderOptions tex_options, cam_options;
    tex_options.dome = scene::DomeSampling::kTexture;
    for (int k = 0; k < 4; ++k) {
      cv::Mat a, b, diff;
      textured->Render(**frame, *view, tex_options, &a, &through_texture);
      EXPECT_EQ(through_texture.Matches(*view, view->parent_from_view), k >= 2) << "frame " << k;
      textured->Render(**frame, *view, cam_options, &b, &through_cameras);
      cv::absdiff(a, b, diff);
      const int differing = cv::countNonZero(diff.reshape(1));
      if (k < 2) {
        EXPECT_GT(differing, 0);  // not yet held: texture against cameras
      } else {
        EXPECT_EQ(differing, 0) << "frame " << k;
      }
    }
    EXPECT_TRUE(through_texture.Matches(*view, view->parent_from_view));
  }

  // Views through the texture rasterise the machine instead of tracing it: the same pixels.
  for (const char* preset : presets) {
    auto view = scene::ViewPreset(preset, 400, 240, 0.05);
    cv::Mat drawn[2];
    for (int k = 0; k < 2; ++k) {
      scene::RenderOptions options{scene::RenderMode::kProposed, scene::ArmStyle::kSolid};
      options.dome = k ? scene::DomeSampling::kTexture : scene::DomeSampling::kCameras;
      cv::Mat solid, hidden, diff;
      textured->Render(**frame, *view, options, &solid);
      options.arm = scene::ArmStyle::kHidden;
      textured->Render(**frame, *view, options, &hidden);
      cv::absdiff(solid, hidden, diff);
      cv::cvtColor(diff, drawn[k], cv::COLOR_RGB2GRAY);
      drawn[k] = drawn[k] > 0;
    }
    const int both = cv::countNonZero(drawn[0] & drawn[1]), either = cv::countNonZero(drawn[0] | drawn[1]);
    std::printf("%s: machine pixels, rasterised vs traced IoU %.4f over %d px\n", preset, either ? double(both) / either : 0.0, either);
    EXPECT_GT(either, 500) << preset;
    EXPECT_GT(both, either * 98 / 100) << preset;
  }

  // Four renders at once on a fresh frame, each view twice (the second reads what the others
  // blended), against one render at a time on another fresh frame.
  auto concurrent = PrepareAt(*sim_, *textured, 7.5);
  auto alone = PrepareAt(*sim_, *textured, 7.5);
  ASSERT_TRUE(concurrent.ok() && alone.ok());
  scene::RenderOptions options;
  options.dome = scene::DomeSampling::kTexture;
  cv::Mat together[4];
  std::vector<std::thread> threads;
  for (int i = 0; i < 4; ++i) {
    threads.emplace_back([&, i] {
      auto view = scene::ViewPreset(presets[i], 400, 240, 0.05);
      for (int k = 0; k < 2; ++k) textured->Render(**concurrent, *view, options, &together[i]);
    });
  }
  for (auto& t : threads) t.join();
  for (int i = 0; i < 4; ++i) {
    cv::Mat one, diff;
    textured->Render(**alone, *scene::ViewPreset(presets[i], 400, 240, 0.05), options, &one);
    cv::absdiff(one, together[i], diff);
    EXPECT_EQ(cv::countNonZero(diff.reshape(1)), 0) << presets[i];
  }
  EXPECT_EQ((*concurrent)->texture[0]->tiles_filled(), (*alone)->texture[0]->tiles_filled());
}

// Where the dome's texture is cut or folded, a bug draws a line: a tile's border texels (each
// tile keeps its own copy of its neighbours' first row and column), the wall's octant creases
// (the octahedral map kinks there), a change of mip level, the ground's fine disc (its texels
// start to grow) and the rim where the ground meets the wall. Along those lines the texture
// must differ from the direct camera path no more than a few pixels away from them.
TEST_F(FidelityTest, DomeTextureShowsNoSeams) {
  auto textured = MakeTexturedRenderer();
  ASSERT_NE(textured, nullptr);
  auto frame = PrepareAt(*sim_, *textured, 7.5);
  ASSERT_TRUE(frame.ok()) << frame.status();
  const scene::DomeTextureLayout& layout = *textured->dome_texture();

  // The views: top down at the ground's texel size (level 0 throughout), around the machine
  // looking down at its foot (the ground at all levels), and out to the wall.
  std::vector<scene::VirtualCamera> views;
  for (const Eigen::Vector3d& centre : {Eigen::Vector3d(4.5, 1.0, 0.0), Eigen::Vector3d(-3.0, -3.5, 0.0)}) {
    // Beside the machine (the ground under it is black in both), turned against the texture's
    // grid: pixels on texel centres would sample the same camera point both ways.
    scene::VirtualCamera top;
    top.projection = scene::Projection::kOrthographic;
    top.width = 480;
    top.height = 270;
    top.metres_per_pixel = 0.01;
    const Eigen::Vector3d up(std::cos(0.3), std::sin(0.3), 0.0);
    top.parent_from_view = scene::LookAt(centre + Eigen::Vector3d(0, 0, 10), centre, up);
    views.push_back(top);
  }
  for (double azimuth_deg : {20.0, 135.0, 250.0}) {
    const double a = azimuth_deg * M_PI / 180.0;
    scene::VirtualCamera view;
    view.width = 480;
    view.height = 270;
    view.horizontal_fov_deg = 80.0;
    view.parent_from_view = scene::LookAt({9.0 * std::cos(a), 9.0 * std::sin(a), 5.0}, {0.0, 0.0, 1.0});
    views.push_back(view);
  }
  {
    // Out to the wall from above the cab, across the crease at azimuth 0 and the rim.
    scene::VirtualCamera view;
    view.width = 480;
    view.height = 270;
    view.horizontal_fov_deg = 90.0;
    view.parent_from_view = scene::LookAt({0.0, 0.0, 4.0}, {10.0 * std::cos(0.5), 10.0 * std::sin(0.5), 1.5});
    views.push_back(view);
  }

  // How the texture is sampled at each pixel: part, octant and mip level, from the pixel's ray
  // and the analytic dome (as the renderer finds it).
  struct Label {
    int part = -1, octant = 0, level = 0, fine = 0;
    bool operator==(const Label&) const = default;
  };
  int views_with_seams = 0;
  for (size_t k = 0; k < views.size(); ++k) {
    const scene::VirtualCamera& view = views[k];
    scene::RenderOptions options{scene::RenderMode::kProposed, scene::ArmStyle::kHidden};
    cv::Mat cameras, texture, diff, grey;
    textured->Render(**frame, view, options, &cameras);
    options.dome = scene::DomeSampling::kTexture;
    textured->Render(**frame, view, options, &texture);
    cv::absdiff(cameras, texture, diff);
    cv::cvtColor(diff, grey, cv::COLOR_RGB2GRAY);

    const int w = view.width, h = view.height;
    std::vector<float> u(static_cast<size_t>(w) * h, NAN), v(u.size(), NAN);
    std::vector<Label> labels(u.size());
    for (int y = 0; y < h; ++y) {
      for (int x = 0; x < w; ++x) {
        Eigen::Vector3d o, d;
        view.RayInView(x + 0.5, y + 0.5, &o, &d);
        o = view.parent_from_view * o;
        d = view.parent_from_view.linear() * d;
        const size_t i = static_cast<size_t>(y) * w + x;
        Label& l = labels[i];
        Eigen::Vector3d p = o + d * (-o.z() / d.z());
        if (d.z() < 0 && p.head<2>().norm() <= layout.ground_radius()) {
          l.part = 0;
          l.fine = p.head<2>().norm() < layout.fine_radius();
          layout.GroundCoord(static_cast<float>(p.x()), static_cast<float>(p.y()), &u[i], &v[i]);
        } else {
          // The eye is inside the sphere: the far root.
          const Eigen::Vector3d c(0, 0, layout.wall_centre_z());
          const double b = d.dot(o - c), q = (o - c).squaredNorm() - layout.wall_radius() * layout.wall_radius();
          if (b * b - q < 0) continue;
          p = o + d * (-b + std::sqrt(b * b - q));
          if (p.z() < 0) continue;
          l.part = 1;
          l.octant = (p.x() < 0) | (p.y() < 0) << 1;
          layout.WallCoord(p.cast<float>(), &u[i], &v[i]);
        }
      }
    }
    // The level from the texel steps to the next pixels, by the renderer's rule (under 2
    // texels per pixel level 0, under 4 level 1, else 2). Then, in texels of that level, where
    // the sample lies in its tile: a bilinear sample at a position p in [31.5, 32) reads the
    // tile's border texel (its copy of the next tile's first), one in [30.5, 31.5) only the
    // tile's own.
    cv::Mat border(h, w, CV_8U, cv::Scalar(0)), inside(h, w, CV_8U, cv::Scalar(0));
    cv::Mat seam(h, w, CV_8U, cv::Scalar(0)), valid(h, w, CV_8U, cv::Scalar(0));
    constexpr float kTile = scene::DomeTextureLayout::kTileTexels;
    for (int y = 0; y + 1 < h; ++y) {
      for (int x = 0; x + 1 < w; ++x) {
        const size_t i = static_cast<size_t>(y) * w + x;
        Label& l = labels[i];
        if (l.part < 0) continue;
        valid.at<std::uint8_t>(y, x) = 255;
        float step2 = 0;
        for (size_t j : {i + 1, i + static_cast<size_t>(w)}) {
          const float du = u[j] - u[i], dv = v[j] - v[i];
          if (labels[j].part == l.part) step2 = std::max(step2, du * du + dv * dv);
        }
        l.level = step2 < 4 ? 0 : step2 < 16 ? 1 : 2;
        const float su = u[i] / static_cast<float>(1 << l.level), sv = v[i] / static_cast<float>(1 << l.level);
        const float pu = su - kTile * std::floor(su / kTile), pv = sv - kTile * std::floor(sv / kTile);
        if (pu >= kTile - 0.5f || pv >= kTile - 0.5f) {
          border.at<std::uint8_t>(y, x) = 255;
        } else if (pu >= kTile - 1.5f || pv >= kTile - 1.5f) {
          inside.at<std::uint8_t>(y, x) = 255;
        }
      }
    }
    // The other seams: pixels whose right or lower neighbour is sampled otherwise (part,
    // octant, level, fine disc), and the pixels next to them; the control there is the pixels
    // 3 to 8 px from any such seam, the same scene around them. (The last row and column have
    // no level: their neighbours are not compared with them.)
    for (int y = 0; y + 2 < h; ++y) {
      for (int x = 0; x + 2 < w; ++x) {
        const size_t i = static_cast<size_t>(y) * w + x;
        if (labels[i].part >= 0 && (!(labels[i] == labels[i + 1]) || !(labels[i] == labels[i + w]))) {
          seam.at<std::uint8_t>(y, x) = 255;
        }
      }
    }
    cv::dilate(seam, seam, cv::Mat::ones(3, 3, CV_8U));
    cv::Mat distance;
    cv::distanceTransform(~seam, distance, cv::DIST_L2, 3);
    const cv::Mat near_seams = (distance >= 3) & (distance <= 8) & valid;
    seam &= valid;

    struct Measure {
      double px, mean;
    };
    auto measure = [&](const cv::Mat& mask) {
      return Measure{static_cast<double>(cv::countNonZero(mask)), cv::mean(grey, mask)[0]};
    };
    const Measure on_border = measure(border), in_tile = measure(inside);
    const Measure on_seam = measure(seam), near = measure(near_seams);
    std::printf("view %zu: texture vs cameras, mean difference: tile borders %.3f levels over %.0f px, next to them in "
                "the tile %.3f over %.0f px; other seams %.3f over %.0f px, near them %.3f over %.0f px\n",
                k, on_border.mean, on_border.px, in_tile.mean, in_tile.px, on_seam.mean, on_seam.px, near.mean, near.px);
    if (const char* dir = std::getenv("EXCAVIEW_FIDELITY_DUMP")) {
      const std::string prefix = std::string(dir) + "/seams_" + std::to_string(k);
      cv::Mat marked = texture.clone();
      marked.setTo(cv::Scalar(255, 0, 255), seam);
      marked.setTo(cv::Scalar(0, 255, 255), border);
      (void)scene::WriteImage(prefix + ".png", marked);
    }
    // Every view crosses tile borders; the other seams are compared where a view has them.
    ASSERT_GT(on_border.px, 0.01 * w * h) << "view " << k;
    ASSERT_GT(in_tile.px, 0.01 * w * h) << "view " << k;
    // Measured: 0.88 - 1.16 times the difference beside them; with each tile's border copied
    // from its own last texels instead of the next tile's first, 1.2 - 1.7 (in four views).
    EXPECT_LT(on_border.mean, 1.25 * in_tile.mean + 0.02) << "view " << k;
    if (on_seam.px > 1000 && near.px > 1000) {
      ++views_with_seams;
      // Measured: 0.57 - 1.13; with no texels beyond the ground's rim, 3.7 - 6.9 (in four).
      EXPECT_LT(on_seam.mean, 1.3 * near.mean + 0.1) << "view " << k;
    }
  }
  EXPECT_GE(views_with_seams, 4);
}

// A viewer's cache of dome hits and camera projections changes nothing but the speed: the
// cached render matches the direct one, frame after frame, and follows the view when it moves.
TEST_F(FidelityTest, ViewCacheRendersWhatTheDirectPathRenders) {
  scene::ViewCache cache;
  for (double t : {7.5, 10.0}) {
    const scene::JointAngles angles = DiggingCycle::At(t);
    auto images = sim_->RenderCameras(angles);
    ASSERT_TRUE(images.ok());
    auto frame = renderer_->PrepareFrame(angles, *images);
    ASSERT_TRUE(frame.ok());
    for (const char* preset : {"rear", "birdseye"}) {
      auto view = scene::ViewPreset(preset, 400, 240, 0.05);
      ASSERT_TRUE(view.ok());
      for (auto mode : {scene::RenderMode::kProposed, scene::RenderMode::kConventional}) {
        for (auto arm : {scene::ArmStyle::kSolid, scene::ArmStyle::kGhost, scene::ArmStyle::kHidden}) {
          cv::Mat direct, cached, diff;
          renderer_->Render(**frame, *view, {mode, arm}, &direct);
          renderer_->Render(**frame, *view, {mode, arm}, &cached, &cache);
          cv::absdiff(direct, cached, diff);
          // Cached projections are rounded to 1/16 px: a level or two at sharp edges. The
          // cache draws the dome where the direct path traces it: on an edge between two
          // triangles either may win, and where their camera masks differ (the arm's shadow
          // border) so may the colour of that one pixel.
          std::vector<cv::Mat> channels;
          cv::split(diff, channels);
          const cv::Mat worst_channel = cv::max(cv::max(channels[0], channels[1]), channels[2]);
          const int off = cv::countNonZero(worst_channel > 12);
          EXPECT_LE(off, view->width * view->height / 2000) << preset << " t=" << t;
          // Over all three channels (measured: at most 0.0013 levels).
          EXPECT_LT(cv::mean(diff.reshape(1))[0], 0.3) << preset << " t=" << t;
        }
      }
      // The first frame of a view is drawn without the cache (the raster path, compared
      // above too); the second builds it.
      EXPECT_TRUE(cache.Matches(*view, view->parent_from_view));
    }
  }
  EXPECT_GT(cache.Bytes(), 400u * 240u * 30u);
}

}  // namespace
}  // namespace excaview::sim
