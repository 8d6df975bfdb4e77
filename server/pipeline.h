// The per-machine pipeline thread: turns the newest sensor snapshot into an immutable frame
// state (decoded images, posed machine, occlusion pass) that every viewer renders from.
// Latest wins: snapshots that arrive while a state is being prepared are folded into the next.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>
#include <vector>

#include <opencv2/core.hpp>
#include <tbb/task_arena.h>

#include "scene/renderer.h"
#include "scene/rgbd_updater.h"
#include "server/sensor_ingest.h"
#include "server/stats.h"

namespace excaview::server {

struct PreparedState {
  std::uint64_t sequence = 0;  // 1, 2, ... per state prepared
  std::shared_ptr<const scene::FrameState> frame;
  std::shared_ptr<const SensorSnapshot> sensors;
  // Per rig camera: an image has been decoded for it (false: black, never received).
  std::vector<bool> camera_present;
  // Per rig camera: capture time of the image in use (0 if none).
  std::vector<std::int64_t> camera_capture_unix_us;
  std::int64_t capture_unix_us = 0;  // earliest capture among the images and joints in use
  // The RGB-D depth mesh in use (null: the rig has no sensor, none has arrived, or the last
  // good one is older than the sensor's keep_s) and the number of meshes built so far.
  std::shared_ptr<const scene::DepthMeshFrame> depth_mesh;
  std::uint64_t depth_mesh_sequence = 0;
};

// A few threads of the pipeline's own that run one batch of jobs at a time with the calling
// thread. Decoding runs here rather than on TBB's workers: those also render for the viewers
// and run at the renders' nice value once they have (Daemon), while a state's decodes must
// come first; these threads stay at the daemon's.
class JobThreads {
 public:
  explicit JobThreads(int helpers);
  ~JobThreads();
  JobThreads(const JobThreads&) = delete;
  JobThreads& operator=(const JobThreads&) = delete;
  // Runs job(k) for every k in [0, n) on the helpers and the calling thread, each once, and
  // returns when all have returned. One caller at a time.
  void Run(int n, const std::function<void(int)>& job);
  int helpers() const { return static_cast<int>(threads_.size()); }

 private:
  void Loop();
  void Drain();
  std::mutex mu_;
  std::condition_variable start_, done_;
  const std::function<void(int)>* job_ = nullptr;
  int n_ = 0;
  std::atomic<int> next_{0};
  int running_ = 0;  // helpers still in the current batch
  std::uint64_t batch_ = 0;
  bool stop_ = false;
  std::vector<std::thread> threads_;
};

// How long a viewer about to render the newest state should wait for the next one instead,
// given when that is expected (Pipeline::LatestAndNext) and what this viewer's renders take
// (0: not known yet); zero: render now. A state due in less than half a render is worth the
// wait: rendering the one before it first would put off the new state's first frame by a
// whole render. The wait runs to a quarter of a render past the expected time (the pipeline
// may run late), at most 50 ms, and while it lasts the cores are the pipeline's.
std::chrono::milliseconds FramePacingWait(std::optional<std::chrono::steady_clock::time_point> next,
                                          std::chrono::steady_clock::time_point now, double render_ms);

// Whether a viewer's render of state `rendering`, `shaded_share` of it done, should stop
// because state `newest` is ready: only a render of the state the viewer showed last
// (`last_shown`; a state's first frame always finishes, so a viewer whose renders outlast
// the sensor's period still shows every state it takes), and only before kAbandonBeforeShare
// of it is shaded. Then little work is lost (the renders hardly run while the newer state is
// decoded), and the newer state's first frame does not wait for the rest of it.
inline constexpr double kAbandonBeforeShare = 0.3;
bool AbandonForNewerState(std::uint64_t rendering, std::uint64_t last_shown, std::uint64_t newest, double shaded_share);

class Pipeline {
 public:
  // Camera images are decoded at 1/decode_scale of their size (1, 2 or 4). A camera whose
  // newest image arrived more than `stale_after_s` before the machine's newest message (it
  // fell silent while the others kept sending), or that never sent one, is left out of the
  // state's blends (scene::Renderer::PrepareFrame's `usable`).
  // With `device` and a rig that has an RGB-D sensor, every new depth frame also becomes a
  // depth mesh (scene::DepthMeshUpdater; its rule decides what a bad frame keeps).
  Pipeline(const scene::Renderer& renderer, SensorIngest& ingest, int decode_scale = 1, double stale_after_s = 0.25,
           std::shared_ptr<scene::EmbreeDevice> device = nullptr);
  ~Pipeline();
  void Start();
  void Stop();

  std::shared_ptr<const PreparedState> Latest() const;
  // The newest state, and while the pipeline is making the next one, when that is expected:
  // when it began plus what the recent states took (an average).
  struct Outlook {
    std::shared_ptr<const PreparedState> latest;
    std::optional<std::chrono::steady_clock::time_point> next;
  };
  Outlook LatestAndNext() const;
  // Blocks until a state newer than `seen` exists, `timeout` passes or Stop() (then null).
  // With `interrupt`, it also returns (null unless a newer state exists) once that flag is
  // set; whoever sets it then calls Wake(), so that a viewer waiting for the next state
  // still sees a new viewpoint at once.
  std::shared_ptr<const PreparedState> WaitNewer(std::uint64_t seen, std::chrono::milliseconds timeout,
                                                 const std::atomic<bool>* interrupt = nullptr) const;
  // Makes every WaitNewer look at its interrupt flag again.
  void Wake() const;
  // The newest state's sequence number (0: none yet), without the lock: a render asks it
  // while it shades, to drop a frame whose state a newer one has overtaken.
  std::uint64_t latest_sequence() const { return latest_sequence_.load(std::memory_order_relaxed); }

  const TimingWindow& decode_times() const { return decode_; }
  const TimingWindow& prepare_times() const { return prepare_; }
  const TimingWindow& depth_mesh_times() const { return depth_mesh_; }
  std::uint64_t snapshots_superseded() const { return superseded_.load(); }

 private:
  void Run();
  // Decodes, meshes and prepares one snapshot and publishes it as the next state.
  void Process(const std::shared_ptr<const SensorSnapshot>& snap, std::uint64_t* sequence);
  absl::Status UpdateDepthMesh(const SensorSnapshot& snap);

  const scene::Renderer& renderer_;
  const int decode_scale_;
  const std::int64_t stale_us_;
  SensorIngest& ingest_;
  std::thread thread_;
  JobThreads jobs_;
  tbb::task_arena arena_{tbb::task_arena::automatic, 1, tbb::task_arena::priority::high};
  std::atomic<bool> stop_{false};
  mutable std::mutex mu_;
  mutable std::condition_variable published_;
  std::shared_ptr<const PreparedState> latest_;
  std::atomic<std::uint64_t> latest_sequence_{0};
  // Guarded by mu_: whether a snapshot is being made into a state, since when, and the
  // average time from there to its state (exponential, over about the last ten).
  bool busy_ = false;
  std::chrono::steady_clock::time_point busy_since_;
  double state_ms_ = 0;
  TimingWindow decode_, prepare_, depth_mesh_;
  std::atomic<std::uint64_t> superseded_{0};

  // Decoded images and the JPEG each came from (pipeline thread only).
  std::vector<cv::Mat> images_;
  std::vector<std::shared_ptr<const std::string>> decoded_from_;
  std::vector<std::int64_t> image_capture_;
  // RGB-D (pipeline thread only).
  std::unique_ptr<scene::DepthMeshUpdater> depth_;
  std::shared_ptr<const std::string> depth_from_;
  std::uint64_t depth_sequence_ = 0;
  scene::JpegCodec depth_codec_;
};

}  // namespace excaview::server
