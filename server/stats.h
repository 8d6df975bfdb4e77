// Rolling timing statistics over a time window: what GetStats reports.
#pragma once

#include <chrono>
#include <cstdint>
#include <deque>
#include <mutex>

namespace excaview::server {

struct TimingStats {
  std::uint64_t count = 0;
  double mean_ms = 0, p50_ms = 0, p99_ms = 0, max_ms = 0;
};

// Samples (milliseconds) of the last `window` seconds. Thread-safe; memory is bounded by
// `max_samples` (the oldest go first), so a busy stage never grows it without end.
class TimingWindow {
 public:
  explicit TimingWindow(double window_s = 10.0, size_t max_samples = 20000)
      : window_(std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(window_s))),
        max_samples_(max_samples) {}

  void Add(double ms);
  TimingStats Summary() const;
  // Samples per second over the window.
  double Rate() const;

 private:
  using Clock = std::chrono::steady_clock;
  void Expire(Clock::time_point now) const;
  const Clock::duration window_;
  const size_t max_samples_;
  mutable std::mutex mu_;
  mutable std::deque<std::pair<Clock::time_point, double>> samples_;
};

}  // namespace excaview::server
