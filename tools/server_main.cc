// excaview-server: the render daemon. `--sim` runs it on the built-in simulated excavator,
// fed through the machine API by a replay of a simulated digging cycle.
#include <pthread.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>

#include "absl/strings/str_cat.h"
#include "server/config.h"
#include "server/daemon.h"
#include "server/log.h"
#include "server/replayer.h"
#include "sim/sim_rig.h"
#include "tools/cli_args.h"
#include "tools/sim_record.h"

namespace excaview::tools {
namespace {

namespace fs = std::filesystem;

constexpr char kUsage[] = R"(excaview-server: the excaview render daemon (gRPC, excaview.v1).

  --config FILE              daemon configuration (YAML: listen, rig, limits; docs/SERVER.md)
  --rig FILE                 rig file (overrides the config's)
  --listen HOST:PORT         address to serve (default 127.0.0.1:50051; 0.0.0.0:PORT for
                             the network)
  --record FILE              record every machine message with its ack into FILE (replayable)
  --decode-scale N           decode camera JPEGs at 1/N size: 1 (default), 2 or 4. Four
                             2048 x 2048 cameras at 15 Hz need about two cores at 1/1 and a
                             third of that at 1/2 (docs/PERFORMANCE.md)
  --dome-sampling S          texture (default): views sample the dome texture that each
                             sensor frame blends once for every viewer; cameras: every view
                             samples the camera images per pixel (exact, slower)

  --sim                      the built-in simulated excavator: replays a simulated digging
                             cycle into this daemon over the machine API, in a loop
    --sim-recording FILE     replay FILE instead of the default recording
    --sim-rig FILE           the simulated rig (default assets/sim_rig/rig.yaml, 2048 px;
                             rig_512.yaml renders its recording 16x faster)
    --cache-dir DIR          where the default recording is kept (default
                             $XDG_CACHE_HOME/excaview or ~/.cache/excaview); it is rendered
                             on first use, a few minutes at 2048 px

SIGINT or SIGTERM: stop accepting, end every stream with UNAVAILABLE, exit within 2 s.
Logs are JSON lines on stderr.
)";

absl::Status Run(int argc, char** argv) {
  auto args = CliArgs::Parse(argc, argv, {"config", "rig", "listen", "record", "decode-scale", "dome-sampling", "sim-recording", "sim-rig", "cache-dir"},
                             {"sim", "help"});
  if (!args.ok()) return args.status();
  if (args->Has("help")) {
    std::fputs(kUsage, stdout);
    return absl::OkStatus();
  }
  server::DaemonOptions options;
  if (args->Has("config")) {
    auto config = server::ReadDaemonConfig(args->Get("config"));
    if (!config.ok()) return config.status();
    options = *config;
  }
  if (args->Has("listen")) options.listen = args->Get("listen");
  if (args->Has("record")) options.record_path = args->Get("record");
  if (args->Has("decode-scale")) {
    const std::string n = args->Get("decode-scale");
    if (n != "1" && n != "2" && n != "4") return absl::InvalidArgumentError("--decode-scale must be 1, 2 or 4");
    options.decode_scale = std::stoi(n);
  }
  if (args->Has("dome-sampling")) {
    auto sampling = server::ParseDomeSampling(args->Get("dome-sampling"));
    if (!sampling.ok()) {
      return absl::InvalidArgumentError(absl::StrCat("--dome-sampling: texture or cameras, got '", args->Get("dome-sampling"), "'"));
    }
    options.dome_sampling = *sampling;
  }
  const bool sim = args->Has("sim");
  if (!sim && (args->Has("sim-recording") || args->Has("sim-rig") || args->Has("cache-dir"))) {
    return absl::InvalidArgumentError("--sim-recording, --sim-rig and --cache-dir need --sim");
  }
  fs::path recording;
  if (sim) {
    const fs::path rig = args->Has("sim-rig") ? fs::path(args->Get("sim-rig")) : sim::DefaultAssetsDir() / "sim_rig" / "rig.yaml";
    if (args->Has("rig")) return absl::InvalidArgumentError("--sim uses the simulated rig; choose it with --sim-rig");
    options.rig_path = rig;
    if (args->Has("sim-recording")) {
      recording = args->Get("sim-recording");
    } else {
      auto r = DefaultSimRecording(rig, args->Get("cache-dir"), "excaview-server");
      if (!r.ok()) return r.status();
      recording = *r;
    }
  } else if (args->Has("rig")) {
    options.rig_path = args->Get("rig");
  }
  if (options.rig_path.empty()) return absl::InvalidArgumentError("give --sim, --rig FILE or --config FILE with a rig");

  // Signals go to this thread only, through sigwait: every other thread starts with them blocked.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGINT);
  sigaddset(&signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  auto daemon = server::Daemon::Start(options);
  if (!daemon.ok()) return daemon.status();
  std::unique_ptr<server::Replayer> replayer;
  if (sim) {
    server::ReplayOptions replay;
    replay.recording = recording;
    replay.target = (*daemon)->address();
    auto r = server::Replayer::Start(replay);
    if (!r.ok()) return r.status();
    replayer = *std::move(r);
    server::Log(server::LogLevel::kInfo, "sim", {{"event", "replaying"}, {"recording", recording.string()}});
  }
  std::fprintf(stderr, "excaview-server: serving excaview.v1 on %s; try: excaview-view --server %s --snapshot view.jpg\n",
               (*daemon)->address().c_str(), (*daemon)->address().c_str());
  int sig = 0;
  sigwait(&signals, &sig);
  server::Log(server::LogLevel::kInfo, "daemon", {{"event", "signal"}, {"signal", sig == SIGINT ? "SIGINT" : "SIGTERM"}});
  if (replayer) replayer->Stop();
  (*daemon)->Shutdown();
  return absl::OkStatus();
}

}  // namespace
}  // namespace excaview::tools

int main(int argc, char** argv) {
  return excaview::tools::ReportAndExit("excaview-server", excaview::tools::Run(argc, argv));
}
