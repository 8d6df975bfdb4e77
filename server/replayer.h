// Streams a recording into a daemon over the machine-side API, at the recorded rate, as a
// machine would: the daemon cannot tell a replay from a live machine.
#pragma once

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace excaview::server {

struct ReplayOptions {
  std::filesystem::path recording;
  std::string target = "127.0.0.1:50051";
  bool loop = true;
  double speed = 1.0;  // 2 = twice the recorded rate
};

struct ReplayCounters {
  std::atomic<std::uint64_t> frames_sent{0};
  std::atomic<std::uint64_t> acks_accepted{0};
  std::atomic<std::uint64_t> acks_rejected{0};  // rejected or partially accepted
  std::atomic<std::uint64_t> loops{0};
};

// The unix time a replayed frame's capture times are moved to: when it was due, read off
// the wall clock as it is sent (`now_unix_us` less `late_us`, how late the steady clock says
// it is), and never at or before the last frame's (`last_unix_us`: a wall clock stepped
// back). Read per frame, not once at the start plus the schedule: a VM's wall clock can be
// slewed by half a percent, which would move a run's capture times by tens of milliseconds
// against the clock that the latencies are measured with.
std::int64_t ReplayDueUnixUs(std::int64_t now_unix_us, std::int64_t late_us, std::int64_t last_unix_us);

class Replayer {
 public:
  // Opens the recording (errors name it) and starts streaming on a thread. Capture times are
  // moved to "now" (the offset is kept across loops), so they keep increasing when the
  // recording starts over and latencies measured against them are real.
  static absl::StatusOr<std::unique_ptr<Replayer>> Start(const ReplayOptions& options);
  ~Replayer();

  void Stop();
  const ReplayCounters& counters() const { return counters_; }
  // OK while running or after Stop(); the stream's error once it failed.
  absl::Status status() const;

 private:
  Replayer() = default;
  void Run();

  ReplayOptions options_;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  ReplayCounters counters_;
  mutable std::mutex mu_;
  absl::Status status_;
  struct Impl;
  std::shared_ptr<Impl> impl_;
};

}  // namespace excaview::server
