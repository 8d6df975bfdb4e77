// Fidelity of arm removal against the simulator's ground truth (seed 000 §3.3.2).
#include "sim/fidelity.h"

#include <cstdio>
#include <cstdlib>
#include <string>

#include "scene/image_io.h"

#include <gtest/gtest.h>

#include "sim/sim_rig.h"

namespace excaview::sim {
namespace {

class FidelityTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    auto device = scene::EmbreeDevice::Create();
    ASSERT_TRUE(device.ok());
    device_ = new std::shared_ptr<scene::EmbreeDevice>(*device);
    rig_ = new scene::Rig(MakeSimulatedRig(EXCAVIEW_ASSETS_DIR, 512));
    auto sim = Simulator::Create(*rig_, *device_);
    ASSERT_TRUE(sim.ok()) << sim.status();
    sim_ = sim->release();
    auto renderer = scene::Renderer::Create(*rig_, *device_);
    ASSERT_TRUE(renderer.ok()) << renderer.status();
    renderer_ = renderer->release();
  }
  static void TearDownTestSuite() {
    delete renderer_;
    delete sim_;
    delete rig_;
    delete device_;
  }

  static std::shared_ptr<scene::EmbreeDevice>* device_;
  static scene::Rig* rig_;
  static Simulator* sim_;
  static scene::Renderer* renderer_;
};

std::shared_ptr<scene::EmbreeDevice>* FidelityTest::device_ = nullptr;
scene::Rig* FidelityTest::rig_ = nullptr;
Simulator* FidelityTest::sim_ = nullptr;
scene::Renderer* FidelityTest::renderer_ = nullptr;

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

TEST_F(FidelityTest, ArmRemovalRestoresWhatAnUnblockedCameraSees) {
  FidelityReport total;
  for (double t : kTimes) {
    FidelityOptions options;
    options.time_s = t;
    options.size_px = 700;
    options.metres_per_pixel = 0.03;
    auto report = EvaluateFidelity(*sim_, *renderer_, options);
    ASSERT_TRUE(report.ok()) << report.status();
    Print("proposed", t, *report);
    total.Accumulate(*report);
  }
  Print("proposed, all instants", 0.0, total);
  // The arm really hides ground in the conventional image over the cycle.
  EXPECT_GT(total.occluded_px, 5000);
  EXPECT_GT(total.recoverable_px, total.occluded_px / 4);
  EXPECT_GE(total.recovered_share_of_recoverable, 0.95);
  EXPECT_LT(total.remnant_share, 0.005);
}

TEST_F(FidelityTest, FailsWhenOcclusionHandlingIsOff) {
  FidelityReport total;
  for (double t : kTimes) {
    FidelityOptions options;
    options.time_s = t;
    options.size_px = 700;
    options.metres_per_pixel = 0.03;
    options.judged_mode = scene::RenderMode::kConventional;
    auto report = EvaluateFidelity(*sim_, *renderer_, options);
    ASSERT_TRUE(report.ok()) << report.status();
    total.Accumulate(*report);
  }
  Print("conventional, all instants", 0.0, total);
  // Without arm removal the arm stays where it was: the same checks must fail.
  EXPECT_GT(total.occluded_px, 5000);
  EXPECT_LT(total.recovered_share_of_recoverable, 0.5);
  EXPECT_GT(total.remnant_share, 0.5);
}

}  // namespace
}  // namespace excaview::sim
