// Fidelity of arm removal against the simulator's ground truth (seed 000 §3.3.2).
#include "sim/fidelity.h"

#include <cstdio>
#include <cstdlib>
#include <string>
#include <thread>

#include "scene/image_io.h"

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
      scene::RenderOptions options;
      options.dome = scene::DomeSampling::kTexture;
      cv::Mat front, both, hidden;
      textured->Render(**frame, *view, options, &front);
      textured->set_machine_front_faces_only(false);
      textured->Render(**frame, *view, options, &both);
      textured->set_machine_front_faces_only(true);
      options.arm = scene::ArmStyle::kHidden;
      textured->Render(**frame, *view, options, &hidden);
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
          EXPECT_LT(cv::mean(diff)[0], 0.3) << preset << " t=" << t;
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
