// The rolling timing window behind GetStats: nearest-rank percentiles, the sample cap and the
// expiry of old samples.
#include "server/stats.h"

#include <algorithm>
#include <chrono>
#include <numeric>
#include <random>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

namespace excaview::server {
namespace {

TEST(TimingWindow, EmptyWindowReportsNothing) {
  TimingWindow window;
  const TimingStats s = window.Summary();
  EXPECT_EQ(s.count, 0u);
  EXPECT_EQ(s.p50_ms, 0.0);
  EXPECT_EQ(s.max_ms, 0.0);
  EXPECT_EQ(window.Rate(), 0.0);
}

// Nearest rank: the p-th percentile of n sorted samples is sample ceil(p * n) (1-based), an
// actual sample and never an interpolation between two.
TEST(TimingWindow, NearestRankPercentilesOfOneToHundred) {
  std::vector<double> samples(100);
  std::iota(samples.begin(), samples.end(), 1.0);
  // Added out of order: the summary must sort.
  std::shuffle(samples.begin(), samples.end(), std::mt19937(3));
  TimingWindow window;
  for (double ms : samples) window.Add(ms);
  const TimingStats s = window.Summary();
  EXPECT_EQ(s.count, 100u);
  EXPECT_EQ(s.mean_ms, 50.5);
  EXPECT_EQ(s.p50_ms, 50.0);
  EXPECT_EQ(s.p99_ms, 99.0);
  EXPECT_EQ(s.max_ms, 100.0);
}

TEST(TimingWindow, NearestRankOfAFewSamplesIsOneOfThem) {
  TimingWindow window;
  for (double ms : {30.0, 10.0, 20.0}) window.Add(ms);
  const TimingStats s = window.Summary();
  EXPECT_EQ(s.count, 3u);
  EXPECT_EQ(s.mean_ms, 20.0);
  EXPECT_EQ(s.p50_ms, 20.0);  // rank ceil(1.5) = 2
  EXPECT_EQ(s.p99_ms, 30.0);  // rank ceil(2.97) = 3
  EXPECT_EQ(s.max_ms, 30.0);

  TimingWindow one;
  one.Add(4.0);
  EXPECT_EQ(one.Summary().p50_ms, 4.0);
  EXPECT_EQ(one.Summary().p99_ms, 4.0);
}

TEST(TimingWindow, MaxSamplesKeepsTheNewest) {
  TimingWindow window(/*window_s=*/60.0, /*max_samples=*/50);
  for (int i = 1; i <= 100; ++i) window.Add(i);
  const TimingStats s = window.Summary();
  // 51 .. 100 are left.
  EXPECT_EQ(s.count, 50u);
  EXPECT_EQ(s.mean_ms, 75.5);
  EXPECT_EQ(s.p50_ms, 75.0);
  EXPECT_EQ(s.max_ms, 100.0);
}

TEST(TimingWindow, SamplesOlderThanTheWindowAreGone) {
  TimingWindow window(/*window_s=*/0.01);
  for (int i = 1; i <= 10; ++i) window.Add(i);
  // Fifty times the window: long enough on any machine.
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  const TimingStats s = window.Summary();
  EXPECT_EQ(s.count, 0u);
  EXPECT_EQ(s.max_ms, 0.0);
  EXPECT_EQ(window.Rate(), 0.0);
}

}  // namespace
}  // namespace excaview::server
