// Simulated sensor recordings: the simulated machine's cameras and joints over part of the
// digging cycle, written as an excaview recording (docs/API.md, "Recording format") that the
// daemon can replay and its tests can feed in. `excaview-sim record` is the command line; the
// default recording below is what `excaview-server --sim` and `excaview-sim replay` replay.
#pragma once

#include <atomic>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "scene/embree_device.h"
#include "scene/rig.h"
#include "sim/simulator.h"

namespace excaview::tools {

// A rig file and the simulator built for it, as every excaview-sim command needs them.
struct LoadedSimulator {
  scene::Rig rig;
  std::shared_ptr<scene::EmbreeDevice> device;
  std::unique_ptr<sim::Simulator> simulator;
};
absl::StatusOr<LoadedSimulator> LoadSimulator(const std::filesystem::path& rig_path);

struct SimRecordOptions {
  // Empty = sim::DefaultAssetsDir() / "sim_rig/rig.yaml" (2048 x 2048 cameras; rig_512.yaml
  // beside it is the fast, low-resolution one).
  std::filesystem::path rig;
  // Required. Written as `output` + ".partial" and renamed when complete, so that a run that
  // is killed never leaves a file that looks finished (the .partial reads as truncated).
  std::filesystem::path output;
  // Digging-cycle time of the first frame; frames follow at start_s + i / fps for every i
  // with i / fps < duration_s (so ceil(duration_s * fps) frames).
  double start_s = 0.0;
  double duration_s = 6.0;  // (0, 3600]: recorders start a new file every hour
  double fps = 15.0;        // (0, 120]
  int jpeg_quality = 90;    // 1 .. 100
  // Put before the generated description (rig, times, rate, quality). "" = only that.
  std::string description;
  // When not null and set (by a signal handler's thread, say), recording stops before the
  // next frame with Cancelled and leaves no file behind.
  const std::atomic<bool>* cancel = nullptr;
};

// Renders and records the cycle. Every frame holds all the rig's cameras and the joints, with
// one capture time: the recording's created_unix_us + t * 1e6 for cycle time t, so that
// (capture_unix_us - created_unix_us) / 1e6 gives back the cycle time a frame shows. Frames
// arrive the moment they are captured (received = capture) and carry no ack. `progress` (may
// be empty) is called with (0, total) before the first frame and after every frame.
// Bad options, rig or output folder: InvalidArgument (NotFound for a missing rig file).
absl::Status RecordSimulatedCycle(const SimRecordOptions& options, std::function<void(int done, int total)> progress);

// ---- The default simulated recording, shared by `excaview-server --sim` and `excaview-sim replay`

// Where default recordings are kept: `cache_dir` when given, else $XDG_CACHE_HOME/excaview,
// else ~/.cache/excaview, else excaview-cache in the temporary folder.
std::filesystem::path SimCacheDir(const std::filesystem::path& cache_dir);

// The default recording of `rig` (6 s of the digging cycle at 15 fps, the SimRecordOptions
// defaults) in SimCacheDir(cache_dir). Rendered there on first use, with a progress bar on
// stderr whose lines start with `program`, and reused after that. The file is named after
// the rig file's name (sim-rig_512-6s-15fps-v2.exvrec; v2 added the RGB-D frames), not its content: delete it after
// editing a rig in place. Two processes sharing the cache (a daemon with --sim and a
// replaying machine) render it once: the second waits for the first. `cancel` as in
// SimRecordOptions; a stop while waiting or rendering returns Cancelled.
absl::StatusOr<std::filesystem::path> DefaultSimRecording(const std::filesystem::path& rig,
                                                          const std::filesystem::path& cache_dir,
                                                          const std::string& program,
                                                          const std::atomic<bool>* cancel = nullptr);

}  // namespace excaview::tools
