// excaview-sim: the simulator's command line (rig files, camera images, the site, sensor
// recordings, and a simulated machine that feeds a daemon over the network).
#include <pthread.h>
#include <signal.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <mutex>
#include <optional>
#include <thread>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "scene/image_io.h"
#include "server/log.h"
#include "server/replayer.h"
#include "sim/fidelity.h"
#include "sim/sim_rig.h"
#include "sim/simulator.h"
#include "tools/cli_args.h"
#include "tools/progress.h"
#include "tools/sim_record.h"

namespace excaview::tools {
namespace {

namespace fs = std::filesystem;

constexpr char kUsage[] = R"(excaview-sim: the ground-truth simulator.

  excaview-sim write-rig [--size N] [-o FILE]
      writes the simulated rig (4 fisheye cameras of N x N, default 2048) and its camera
      calibration files; default FILE: assets/sim_rig/rig.yaml (rig_N.yaml for N != 2048)
  excaview-sim cameras [--time T] [--rig FILE] [--no-machine] -o DIR
      renders the rig's fisheye images at time T of the digging cycle into DIR, and
      DIR/joints.txt with the joint angles
  excaview-sim fidelity [--rig FILE] [--time T] [--size N] [--scale M] [-o DIR]
      measures arm removal against the ground truth in an N x N bird's-eye view at M m/px
      (defaults 800 and 0.02): the arm-occluded area, the share restored, remnants, NCC with
      the truth (and writes the images into DIR when given)
  excaview-sim record -o FILE [--rig FILE] [--start S] [--duration S] [--fps F] [--quality Q]
                      [--description TEXT]
      records the rig's cameras (JPEG, quality Q, default 90) and joints at F frames per
      second (default 15, at most 120) for S seconds (default 6) of the digging cycle from
      time --start (default 0) into the recording FILE (.exvrec, docs/API.md); the default
      rig is the 2048 px one, assets/sim_rig/rig_512.yaml is about 15 times faster
  excaview-sim replay --server HOST:PORT [--recording FILE | --rig FILE] [--cache-dir DIR]
      a simulated machine: streams a recording into the daemon at HOST:PORT over the machine
      API at its recorded rate, in a loop, until SIGINT or SIGTERM (a daemon that is not up
      yet or restarts is retried every second). Without --recording it replays the default
      recording of --rig (default the 2048 px rig), as `excaview-server --sim` does: 6 s of
      the digging cycle at 15 fps, rendered once on first use into DIR (default
      $XDG_CACHE_HOME/excaview or ~/.cache/excaview; about 4 minutes at 2048 px, 15 s with
      assets/sim_rig/rig_512.yaml). The daemon must run the recording's rig. Logs are JSON
      lines on stderr, with the frame counts every 10 s.
  excaview-sim describe-site
      prints the site (cloth, pit, obstacles) as JSON
)";

// SIGINT and SIGTERM, taken by one watcher thread: they are blocked in every thread started
// after this, so that a stop is seen both while the default recording renders (through
// SimRecordOptions::cancel) and while it is replayed, and no gRPC thread is interrupted.
class StopSignals {
 public:
  StopSignals() {
    sigemptyset(&signals_);
    sigaddset(&signals_, SIGINT);
    sigaddset(&signals_, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &signals_, nullptr);
    watcher_ = std::thread([this] { Watch(); });
  }
  ~StopSignals() {
    finished_ = true;
    watcher_.join();
  }
  StopSignals(const StopSignals&) = delete;
  StopSignals& operator=(const StopSignals&) = delete;

  const std::atomic<bool>* requested() const { return &requested_; }
  // True when a stop was requested within `timeout`.
  bool WaitFor(std::chrono::milliseconds timeout) {
    std::unique_lock<std::mutex> lock(mu_);
    return cv_.wait_for(lock, timeout, [this] { return requested_.load(); });
  }
  const char* name() const { return signal_ == SIGINT ? "SIGINT" : "SIGTERM"; }

 private:
  void Watch() {
    // sigtimedwait rather than sigwait, so that the destructor can end this thread when the
    // command ends without a signal.
    while (!finished_) {
      const timespec poll{0, 100'000'000};
      const int sig = sigtimedwait(&signals_, nullptr, &poll);
      if (sig == SIGINT || sig == SIGTERM) {
        {
          std::lock_guard<std::mutex> lock(mu_);
          signal_ = sig;
          requested_ = true;
        }
        cv_.notify_all();
        return;
      }
    }
  }

  sigset_t signals_;
  std::thread watcher_;
  std::atomic<bool> finished_{false};
  std::atomic<bool> requested_{false};
  int signal_ = 0;
  std::mutex mu_;
  std::condition_variable cv_;
};

absl::Status Replay(const CliArgs& args) {
  for (const char* name : {"size", "o", "time", "scale", "start", "duration", "fps", "quality", "description", "no-machine"}) {
    if (args.Has(name)) return absl::InvalidArgumentError(absl::StrCat("replay: --", name, " does not apply (see --help)"));
  }
  if (!args.positional().empty()) {
    return absl::InvalidArgumentError(absl::StrCat("replay: unexpected argument '", args.positional().front(), "'"));
  }
  const std::string target = args.Get("server");
  if (target.empty()) return absl::InvalidArgumentError("replay: --server HOST:PORT is required (the daemon to feed)");
  // gRPC would accept a target without a port and fail later with a less helpful message.
  if (const size_t colon = target.rfind(':'); colon == std::string::npos || colon == 0 || colon + 1 == target.size()) {
    return absl::InvalidArgumentError(absl::StrCat("replay: --server must be HOST:PORT, got '", target, "'"));
  }
  if (args.Has("recording") && (args.Has("rig") || args.Has("cache-dir"))) {
    return absl::InvalidArgumentError(
        "replay: --recording replays that file (its header holds the rig); --rig and --cache-dir choose the default "
        "recording instead");
  }
  fs::path recording = args.Get("recording");
  const fs::path rig = args.Get("rig", (sim::DefaultAssetsDir() / "sim_rig" / "rig.yaml").string());
  // A cached recording is found by the rig's name alone: check the file before trusting it.
  std::error_code ec;
  if (recording.empty() && !fs::is_regular_file(rig, ec)) {
    return absl::NotFoundError(absl::StrCat("rig file not found: ", rig.string()));
  }

  StopSignals stop;
  if (recording.empty()) {
    auto r = DefaultSimRecording(rig, args.Get("cache-dir"), "excaview-sim", stop.requested());
    if (!r.ok()) {
      if (absl::IsCancelled(r.status())) {
        std::fprintf(stderr, "excaview-sim: %s: stopped before the recording was complete\n", stop.name());
        return absl::OkStatus();
      }
      return r.status();
    }
    recording = *r;
  }

  server::ReplayOptions options;
  options.recording = recording;
  options.target = target;
  auto replayer = server::Replayer::Start(options);
  if (!replayer.ok()) return replayer.status();
  const server::ReplayCounters& counters = (*replayer)->counters();
  server::Log(server::LogLevel::kInfo, "replay",
              {{"event", "replaying"}, {"recording", recording.string()}, {"server", target}});
  std::fprintf(stderr, "excaview-sim: replaying %s into %s in a loop; SIGINT or SIGTERM stops\n", recording.c_str(),
               target.c_str());

  std::uint64_t rejected_before = 0;
  while (!stop.WaitFor(std::chrono::seconds(10))) {
    const std::uint64_t rejected = counters.acks_rejected;
    std::vector<std::pair<std::string, std::string>> fields = {
        {"event", "progress"},
        {"frames_sent", std::to_string(counters.frames_sent)},
        {"acks_accepted", std::to_string(counters.acks_accepted)},
        {"acks_rejected", std::to_string(rejected)},
        {"loops", std::to_string(counters.loops)}};
    if (const absl::Status s = (*replayer)->status(); !s.ok()) fields.emplace_back("stream", std::string(s.message()));
    // Rejections mean a daemon on another rig, or a broken recording: say so where it shows.
    const bool rejecting = rejected > rejected_before;
    if (rejecting) {
      fields.emplace_back("hint", "the daemon rejects frames: it must run the recording's rig; its log names each part");
    }
    server::Log(rejecting ? server::LogLevel::kWarning : server::LogLevel::kInfo, "replay", fields);
    rejected_before = rejected;
  }
  server::Log(server::LogLevel::kInfo, "replay", {{"event", "signal"}, {"signal", stop.name()}});
  (*replayer)->Stop();
  std::fprintf(stderr, "excaview-sim: stopped by %s: %ju frames sent, %ju accepted, %ju rejected, %ju loops\n",
               stop.name(), static_cast<std::uintmax_t>(counters.frames_sent.load()),
               static_cast<std::uintmax_t>(counters.acks_accepted.load()),
               static_cast<std::uintmax_t>(counters.acks_rejected.load()),
               static_cast<std::uintmax_t>(counters.loops.load()));
  return absl::OkStatus();
}

absl::Status Record(const CliArgs& args) {
  SimRecordOptions options;
  options.output = args.Get("o");
  options.rig = args.Get("rig");
  options.description = args.Get("description");
  auto start = args.GetDouble("start", options.start_s);
  auto duration = args.GetDouble("duration", options.duration_s);
  auto fps = args.GetDouble("fps", options.fps);
  auto quality = args.GetDouble("quality", options.jpeg_quality);
  for (const auto* value : {&start, &duration, &fps, &quality}) {
    if (!value->ok()) return value->status();
  }
  if (!(*quality >= 1 && *quality <= 100) || *quality != std::floor(*quality)) {
    return absl::InvalidArgumentError(absl::StrCat("--quality must be an integer in 1..100, got ", args.Get("quality")));
  }
  options.start_s = *start;
  options.duration_s = *duration;
  options.fps = *fps;
  options.jpeg_quality = static_cast<int>(*quality);
  const auto began = std::chrono::steady_clock::now();
  auto first_frame = began;
  std::optional<ProgressBar> bar;  // started at the first frame: its ETA leaves out the setup
  int frames = 0;
  const absl::Status status = RecordSimulatedCycle(options, [&](int done, int total) {
    if (done == 0) {
      first_frame = std::chrono::steady_clock::now();
      bar.emplace("record");
    }
    bar->Update(done, total);
    frames = done;
  });
  if (bar) bar->Finish();
  if (!status.ok()) return status;
  const auto end = std::chrono::steady_clock::now();
  const double seconds = std::chrono::duration<double>(end - began).count();
  const double frame_seconds = std::chrono::duration<double>(end - first_frame).count();
  std::error_code ec;
  const std::uintmax_t bytes = fs::file_size(options.output, ec);
  std::fprintf(stderr, "%s: %d frames, %ju bytes, %.1f s (%.1f s setup, %.2f s per frame)\n", options.output.c_str(),
               frames, ec ? std::uintmax_t{0} : bytes, seconds, seconds - frame_seconds,
               frames > 0 ? frame_seconds / frames : 0.0);
  return absl::OkStatus();
}

absl::Status Run(int argc, char** argv) {
  if (argc < 2 || std::string(argv[1]) == "--help" || std::string(argv[1]) == "-h") {
    std::cout << kUsage;
    return argc < 2 ? absl::InvalidArgumentError("missing command") : absl::OkStatus();
  }
  const std::string command = argv[1];
  auto parsed = CliArgs::Parse(argc - 1, argv + 1,
                               {"size", "o", "time", "rig", "scale", "start", "duration", "fps", "quality", "description",
                                "server", "recording", "cache-dir"},
                               {"no-machine"});
  if (!parsed.ok()) return parsed.status();
  const CliArgs& args = *parsed;
  const fs::path assets = sim::DefaultAssetsDir();
  if (command == "describe-site") {
    std::cout << sim::SiteSpec::Default().ToJson();
    return absl::OkStatus();
  }
  if (command == "write-rig") {
    auto size = args.GetDouble("size", 2048);
    if (!size.ok()) return size.status();
    const int n = static_cast<int>(*size);
    if (n < 64 || n > 8192) return absl::InvalidArgumentError("--size must be in 64..8192");
    const fs::path out = args.Get("o", (assets / "sim_rig" / (n == 2048 ? "rig.yaml" : absl::StrCat("rig_", n, ".yaml"))).string());
    if (auto s = sim::WriteSimulatedRig(assets, n, out); !s.ok()) return s;
    std::fprintf(stderr, "rig written to %s\n", out.c_str());
    return absl::OkStatus();
  }
  if (command == "fidelity") {
    auto loaded = LoadSimulator(args.Get("rig", (assets / "sim_rig/rig.yaml").string()));
    if (!loaded.ok()) return loaded.status();
    std::fprintf(stderr, "building the renderer ...\n");
    auto renderer = scene::Renderer::Create(loaded->rig, loaded->device);
    if (!renderer.ok()) return renderer.status();
    sim::FidelityOptions options;
    auto time = args.GetDouble("time", options.time_s);
    auto size = args.GetDouble("size", options.size_px);
    auto scale = args.GetDouble("scale", options.metres_per_pixel);
    if (!time.ok()) return time.status();
    if (!size.ok()) return size.status();
    if (!scale.ok()) return scale.status();
    options.time_s = *time;
    options.size_px = static_cast<int>(*size);
    options.metres_per_pixel = *scale;
    std::fprintf(stderr, "simulating and rendering t=%.2f s ...\n", options.time_s);
    auto r = sim::EvaluateFidelity(*loaded->simulator, **renderer, options);
    if (!r.ok()) return r.status();
    std::printf("{\"time_s\": %.3f, \"occluded_px\": %ld, \"recoverable_px\": %ld, \"restored_share_of_occluded\": %.4f, "
                "\"restored_share_of_recoverable\": %.4f, \"remnant_share\": %.5f, \"ncc\": %.4f, \"ncc_px\": %ld}\n",
                options.time_s, r->occluded_px, r->recoverable_px, r->recovered_share_of_occluded,
                r->recovered_share_of_recoverable, r->remnant_share, r->ncc, r->ncc_px);
    if (args.Has("o")) {
      const fs::path dir = args.Get("o");
      std::error_code ec;
      fs::create_directories(dir, ec);
      for (const auto& [name, image] : {std::pair<const char*, const cv::Mat*>{"proposed", &r->proposed},
                                        {"conventional", &r->conventional}, {"truth", &r->truth}}) {
        if (auto s = scene::WriteImage(dir / (std::string(name) + ".png"), *image); !s.ok()) return s;
      }
    }
    return absl::OkStatus();
  }
  if (command == "cameras") {
    if (!args.Has("o")) return absl::InvalidArgumentError("cameras: -o DIR is required");
    auto time = args.GetDouble("time", 4.0);
    if (!time.ok()) return time.status();
    auto loaded = LoadSimulator(args.Get("rig", (assets / "sim_rig/rig.yaml").string()));
    if (!loaded.ok()) return loaded.status();
    const scene::JointAngles angles = sim::DiggingCycle::At(*time);
    const fs::path dir = args.Get("o");
    std::error_code ec;
    fs::create_directories(dir, ec);
    for (size_t c = 0; c < loaded->rig.cameras.size(); ++c) {
      std::fprintf(stderr, "[%zu/%zu] camera %s ...\n", c + 1, loaded->rig.cameras.size(), loaded->rig.cameras[c].id.c_str());
      auto image = loaded->simulator->RenderCamera(
          static_cast<int>(c), angles, args.Has("no-machine") ? sim::MachineVisibility::kInvisible : sim::MachineVisibility::kVisible);
      if (!image.ok()) return image.status();
      if (auto s = scene::WriteImage(dir / (loaded->rig.cameras[c].id + ".jpg"), *image, 92); !s.ok()) return s;
    }
    FILE* f = std::fopen((dir / "joints.txt").c_str(), "w");
    if (!f) return absl::PermissionDeniedError(absl::StrCat("cannot write ", (dir / "joints.txt").string()));
    bool first = true;
    for (const auto& [name, value] : angles) {
      std::fprintf(f, "%s%s=%.9g", first ? "" : ",", name.c_str(), value);
      first = false;
    }
    std::fprintf(f, "\n");
    std::fclose(f);
    std::fprintf(stderr, "images and joints.txt written to %s/\n", dir.c_str());
    return absl::OkStatus();
  }
  if (command == "record") return Record(args);
  if (command == "replay") return Replay(args);
  return absl::InvalidArgumentError(
      absl::StrCat("unknown command '", command, "' (write-rig, cameras, fidelity, record, replay, describe-site)"));
}

}  // namespace
}  // namespace excaview::tools

int main(int argc, char** argv) {
  return excaview::tools::ReportAndExit("excaview-sim", excaview::tools::Run(argc, argv));
}
