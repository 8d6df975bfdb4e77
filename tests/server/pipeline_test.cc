// The pipeline's own threads (each batch's jobs run once each, on the helpers and the caller),
// the rule by which a viewer waits for a state about to come, and how a viewer's wait for
// the next state ends early.
#include "server/pipeline.h"

#include <atomic>
#include <chrono>
#include <future>
#include <mutex>
#include <set>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "scene/embree_device.h"
#include "scene/renderer.h"
#include "scene/rig.h"
#include "server/sensor_ingest.h"

namespace excaview::server {
namespace {

TEST(JobThreads, EveryJobRunsOnceInEveryBatch) {
  JobThreads threads(3);
  EXPECT_EQ(threads.helpers(), 3);
  for (int batch = 0; batch < 200; ++batch) {
    const int n = batch % 11;  // 0 and 1 too, which the caller runs alone
    std::vector<std::atomic<int>> runs(static_cast<size_t>(n));
    threads.Run(n, [&](int k) {
      ASSERT_GE(k, 0);
      ASSERT_LT(k, n);
      // Jobs of different lengths, so that some are still running when others are done.
      std::this_thread::sleep_for(std::chrono::microseconds(100 * (k % 3)));
      runs[static_cast<size_t>(k)].fetch_add(1);
    });
    // Run returned: every job has finished, none runs twice.
    for (int k = 0; k < n; ++k) ASSERT_EQ(runs[static_cast<size_t>(k)].load(), 1) << "batch " << batch << " job " << k;
  }
}

TEST(JobThreads, TheCallerAndTheHelpersRunJobsAtOnce) {
  JobThreads threads(1);
  std::mutex mu;
  std::set<std::thread::id> ran_on;
  std::atomic<int> started{0};
  bool overlapped = true;
  threads.Run(2, [&](int) {
    {
      std::lock_guard<std::mutex> lock(mu);
      ran_on.insert(std::this_thread::get_id());
    }
    started.fetch_add(1);
    // Each of the two jobs waits for the other to start: one thread alone would run them
    // one after the other and time out here.
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(5);
    while (started.load() < 2 && std::chrono::steady_clock::now() < deadline) std::this_thread::yield();
    if (started.load() < 2) overlapped = false;
  });
  EXPECT_TRUE(overlapped);
  EXPECT_EQ(ran_on.size(), 2u);
  EXPECT_EQ(ran_on.count(std::this_thread::get_id()), 1u);
}

TEST(JobThreads, WithoutHelpersTheCallerRunsEverything) {
  JobThreads threads(0);
  std::vector<int> order;
  const std::thread::id caller = std::this_thread::get_id();
  threads.Run(5, [&](int k) {
    EXPECT_EQ(std::this_thread::get_id(), caller);
    order.push_back(k);
  });
  EXPECT_EQ(order, (std::vector<int>{0, 1, 2, 3, 4}));
}

TEST(FramePacingWait, WaitsOnlyForAStateDueWithinHalfARender) {
  using std::chrono::milliseconds;
  const auto now = std::chrono::steady_clock::now();
  // Nothing coming, or this viewer's render time not known yet: render now.
  EXPECT_EQ(FramePacingWait(std::nullopt, now, 30.0), milliseconds(0));
  EXPECT_EQ(FramePacingWait(now + milliseconds(5), now, 0.0), milliseconds(0));
  // Due in half a render or later: rendering the newest state first costs the next one less
  // than waiting would.
  EXPECT_EQ(FramePacingWait(now + milliseconds(15), now, 30.0), milliseconds(0));
  EXPECT_EQ(FramePacingWait(now + milliseconds(40), now, 30.0), milliseconds(0));
  // Sooner: until a quarter of a render past the time it is due.
  EXPECT_EQ(FramePacingWait(now + milliseconds(5), now, 30.0), milliseconds(13));  // 5 + 7.5, up
  EXPECT_EQ(FramePacingWait(now, now, 30.0), milliseconds(8));
  // Already late: a quarter of a render more.
  EXPECT_EQ(FramePacingWait(now - milliseconds(20), now, 30.0), milliseconds(8));
  // Never more than 50 ms, whatever a huge view's renders take.
  EXPECT_EQ(FramePacingWait(now + milliseconds(100), now, 400.0), milliseconds(50));
}

TEST(AbandonForNewerState, StopsOnlyARepeatOfTheLastStateEarlyInItsRender) {
  // A render of the state shown last, a newer one ready, little shaded: stop.
  EXPECT_TRUE(AbandonForNewerState(7, 7, 8, 0.0));
  EXPECT_TRUE(AbandonForNewerState(7, 7, 9, 0.29));
  // Far enough along: finishing costs the newer state's frame less than the work lost.
  EXPECT_FALSE(AbandonForNewerState(7, 7, 8, kAbandonBeforeShare));
  EXPECT_FALSE(AbandonForNewerState(7, 7, 8, 0.9));
  // Nothing newer yet.
  EXPECT_FALSE(AbandonForNewerState(7, 7, 7, 0.0));
  // A state's first frame for this viewer always finishes: with renders longer than the
  // sensor's period every one of them would otherwise stop, and the viewer show nothing.
  EXPECT_FALSE(AbandonForNewerState(8, 7, 9, 0.0));
  EXPECT_FALSE(AbandonForNewerState(1, 0, 2, 0.0));
}

// A viewer with a view on screen waits in the pipeline for the next state; a new viewpoint
// sets its flag and wakes it, and the wait must end then, not at the state or its timeout.
TEST(PipelineWait, AnInterruptEndsTheWaitForTheNextState) {
  auto rig = scene::ReadRig(std::string(EXCAVIEW_ASSETS_DIR) + "/sim_rig/rig_512.yaml");
  ASSERT_TRUE(rig.ok()) << rig.status();
  auto device = scene::EmbreeDevice::Create();
  ASSERT_TRUE(device.ok()) << device.status();
  auto renderer = scene::Renderer::Create(*rig, *device);
  ASSERT_TRUE(renderer.ok()) << renderer.status();
  SensorIngest ingest((*renderer)->rig(), (*renderer)->machine(), 1 << 20);
  Pipeline pipeline(**renderer, ingest);  // not started: no state ever comes

  // With the flag clear the wait runs to its timeout, and finds no state.
  std::atomic<bool> flag{false};
  EXPECT_EQ(pipeline.WaitNewer(0, std::chrono::milliseconds(20)), nullptr);
  EXPECT_EQ(pipeline.WaitNewer(0, std::chrono::milliseconds(20), &flag), nullptr);

  // Waits of an hour: only the interrupt can end them. The guard of a minute only keeps a
  // broken interrupt from hanging the suite; Stop() then releases the waiter.
  auto wait_in_thread = [&] {
    return std::async(std::launch::async, [&] { return pipeline.WaitNewer(0, std::chrono::hours(1), &flag); });
  };
  // Set and woken while the wait is (most often) already inside wait_for.
  auto woken = wait_in_thread();
  std::this_thread::sleep_for(std::chrono::milliseconds(10));
  flag = true;
  pipeline.Wake();
  const bool woken_ended = woken.wait_for(std::chrono::minutes(1)) == std::future_status::ready;
  // Already set when the wait begins.
  auto preset = wait_in_thread();
  const bool preset_ended = preset.wait_for(std::chrono::minutes(1)) == std::future_status::ready;
  if (!woken_ended || !preset_ended) pipeline.Stop();
  EXPECT_TRUE(woken_ended);
  EXPECT_TRUE(preset_ended);
  EXPECT_EQ(woken.get(), nullptr);
  EXPECT_EQ(preset.get(), nullptr);
}

}  // namespace
}  // namespace excaview::server
