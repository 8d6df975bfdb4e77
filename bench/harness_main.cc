// excaview-bench: sizes a deployment. It starts a daemon on the simulated machine (or connects
// to one that a machine already feeds), opens N viewers whose viewpoints move every frame, and
// reports what an integrator needs: per-viewer frame rate, end-to-end latency (sensor capture ->
// frame received), daemon CPU and memory, bandwidth, the daemon's per-stage timings and the
// sensor states each viewer skipped because a newer one had arrived (latest wins).
#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <mutex>
#include <optional>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <grpcpp/grpcpp.h>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "bench/harness_orbit.h"
#include "excaview/v1/excaview.grpc.pb.h"
#include "tools/cli_args.h"

extern char** environ;

namespace excaview::bench {
namespace {

namespace fs = std::filesystem;
using tools::CliArgs;
using Clock = std::chrono::steady_clock;

constexpr char kUsage[] = R"(excaview-bench: load an excaview daemon with moving viewers and measure it.

Daemon (one of):
  (default)                  start `excaview-server --sim` on a free loopback port and stop it
                             afterwards; it replays the simulated digging cycle (four 2048 x 2048
                             fisheyes at 15 Hz, rendered into the cache on first use, minutes)
    --sim-rig FILE           simulated rig (e.g. assets/sim_rig/rig_512.yaml for a quick run)
    --sim-recording FILE     replay FILE instead of the default recording
    --cache-dir DIR          where the default recording is kept
    --decode-scale N         the daemon decodes camera JPEGs at 1/N size (1, 2, 4)
    --dome-sampling S        the daemon's dome sampling: texture (its default) or cameras
    --daemon-binary FILE     the excaview-server to start (default: found beside this program)
    --daemon-log FILE        the daemon's log (default: a temporary file, printed on failure)
  --server HOST:PORT         a running daemon that a machine feeds; CPU and memory are reported
    --daemon-pid PID         only when its process id is given (same host)

Load:
  --viewers N                viewers, each on its own connection (default 1)
  --size WxH                 output size (default 1280x720)
  --quality Q                JPEG quality (default 85)
  --mode proposed|conventional   (default proposed)
  --arm solid|ghost|hidden   (default solid)
  --motion orbit|still       orbit: every viewer's viewpoint moves every frame, circling the
                             machine at 20 deg/s at its own phase (default); still: fixed views
  --max-fps F                per-viewer frame-rate cap (default 0: none)
  --duration S               measured seconds (default 20)
  --warmup S                 seconds before measuring starts (default 3)
  --wait S                   how long to wait for the daemon's first frame (default 1800)
  --json FILE                also write the results as JSON (keys: fps_min, fps_mean,
                             latency_p50_ms, latency_p95_ms, latency_p99_ms, peak_rss_mb,
                             viewers, width, height, capture_latency_p50/p95/p99_ms, ...)

Latency is measured twice: every frame's age (sensor capture -> frame received), and for each
new sensor state the age of the first frame that shows it (capture latency). A state stays
the newest for a sensor period, so every frame's age includes up to 67 ms at 15 Hz however
fast the daemon renders; the capture latency does not.
)";

std::int64_t NowUnixUs() {
  return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// Nearest-rank percentile of unsorted samples; NaN when there are none.
double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return std::nan("");
  const size_t k = static_cast<size_t>(std::ceil(p / 100.0 * static_cast<double>(v.size())));
  const size_t i = std::min(v.size() - 1, k == 0 ? 0 : k - 1);
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(i), v.end());
  return v[i];
}

// ---------------------------------------------------------------------------------------------
// The daemon's process: CPU time and resident memory from /proc.

struct ProcSample {
  double cpu_s = 0.0;   // user + system
  double rss_mb = 0.0;  // VmRSS
  double hwm_mb = 0.0;  // VmHWM: the peak since the process started
};

std::optional<ProcSample> SampleProcess(pid_t pid) {
  ProcSample s;
  std::ifstream stat(absl::StrCat("/proc/", pid, "/stat"));
  std::string line;
  if (!std::getline(stat, line)) return std::nullopt;
  // Fields after the command name, which is in parentheses and may hold spaces.
  const size_t close = line.rfind(')');
  if (close == std::string::npos) return std::nullopt;
  std::istringstream rest(line.substr(close + 2));
  std::vector<std::string> fields;
  for (std::string f; rest >> f;) fields.push_back(f);
  if (fields.size() < 13) return std::nullopt;
  const double ticks = static_cast<double>(sysconf(_SC_CLK_TCK));
  s.cpu_s = (std::stod(fields[11]) + std::stod(fields[12])) / ticks;  // utime, stime
  std::ifstream status(absl::StrCat("/proc/", pid, "/status"));
  while (std::getline(status, line)) {
    if (line.rfind("VmRSS:", 0) == 0) s.rss_mb = std::stod(line.substr(6)) / 1024.0;
    if (line.rfind("VmHWM:", 0) == 0) s.hwm_mb = std::stod(line.substr(6)) / 1024.0;
  }
  return s;
}

// A daemon this program started; stopped with SIGINT (then SIGKILL) when it goes out of scope.
class ChildDaemon {
 public:
  static absl::StatusOr<std::unique_ptr<ChildDaemon>> Start(const fs::path& binary, const std::vector<std::string>& args,
                                                            const fs::path& log) {
    if (!fs::exists(binary)) {
      return absl::NotFoundError(absl::StrCat("daemon binary not found: ", binary.string(),
                                              " (build excaview-server or give --daemon-binary / --server)"));
    }
    std::vector<std::string> argv_s = {binary.string()};
    argv_s.insert(argv_s.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (auto& a : argv_s) argv.push_back(a.data());
    argv.push_back(nullptr);
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_adddup2(&actions, STDOUT_FILENO, STDERR_FILENO);
    pid_t pid = 0;
    const int rc = posix_spawn(&pid, binary.c_str(), &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    if (rc != 0) return absl::InternalError(absl::StrCat("cannot start ", binary.string(), ": ", std::strerror(rc)));
    return std::unique_ptr<ChildDaemon>(new ChildDaemon(pid, log));
  }
  ~ChildDaemon() { Stop(); }

  pid_t pid() const { return pid_; }
  const fs::path& log() const { return log_; }
  // Exit status once it has exited on its own, else nullopt.
  std::optional<int> Exited() {
    if (pid_ <= 0) return exit_code_;
    int status = 0;
    if (waitpid(pid_, &status, WNOHANG) == pid_) {
      pid_ = 0;
      exit_code_ = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    }
    return pid_ > 0 ? std::nullopt : exit_code_;
  }
  void Stop() {
    if (pid_ <= 0) return;
    kill(pid_, SIGINT);
    for (int i = 0; i < 50 && !Exited(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(100));
    if (pid_ > 0) {
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
      pid_ = 0;
    }
  }
  // The log's last lines, to explain a daemon that failed.
  std::string Tail(size_t lines) const {
    std::ifstream f(log_);
    std::vector<std::string> all;
    for (std::string l; std::getline(f, l);) all.push_back(l);
    std::string out;
    for (size_t i = all.size() > lines ? all.size() - lines : 0; i < all.size(); ++i) out += "  " + all[i] + "\n";
    return out;
  }

 private:
  ChildDaemon(pid_t pid, fs::path log) : pid_(pid), log_(std::move(log)) {}
  pid_t pid_;
  std::optional<int> exit_code_;
  fs::path log_;
};

// A loopback port nobody listens on now (the daemon binds it a moment later).
absl::StatusOr<int> FreePort() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return absl::InternalError("socket() failed");
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof addr;
  int port = -1;
  if (bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0 &&
      getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) == 0) {
    port = ntohs(addr.sin_port);
  }
  close(fd);
  if (port <= 0) return absl::InternalError("cannot find a free loopback port");
  return port;
}

// ---------------------------------------------------------------------------------------------
// Viewers.

struct LoadOptions {
  int width = 1280, height = 720;
  int quality = 85;
  v1::RenderMode mode = v1::RENDER_MODE_PROPOSED;
  v1::ArmStyle arm = v1::ARM_STYLE_SOLID;
  bool orbit = true;
  double max_fps = 0.0;
};

// Viewer i's request at time t: a pinhole view 13 m from the swing axis, 6 m up, looking at
// the machine, circling it. Phases are spread so that viewers see different parts of the dome.
v1::ViewRequest ViewAt(const LoadOptions& o, int viewer, int viewers, double t_s, std::uint64_t request_id) {
  v1::ViewRequest r;
  r.set_request_id(request_id);
  r.set_width(o.width);
  r.set_height(o.height);
  r.set_jpeg_quality(o.quality);
  r.set_mode(o.mode);
  r.set_arm(o.arm);
  r.set_max_fps(o.max_fps);
  r.set_horizontal_fov_deg(HarnessViewpoint::kHorizontalFovDeg);
  constexpr double kRate = 20.0 * M_PI / 180.0;
  const double a = 2.0 * M_PI * viewer / std::max(1, viewers) + M_PI + (o.orbit ? kRate * t_s : 0.0);
  const HarnessViewpoint v = HarnessViewpointAt(a);
  v1::ViewPose* p = r.mutable_pose();
  p->set_x_m(v.x_m);
  p->set_y_m(v.y_m);
  p->set_z_m(v.z_m);
  p->set_roll_rad(v.roll_rad);
  p->set_pitch_rad(v.pitch_rad);
  p->set_yaw_rad(v.yaw_rad);
  return r;
}

struct ViewerResult {
  std::uint64_t frames = 0;        // in the measured interval
  std::uint64_t bytes = 0;
  std::uint64_t states_skipped = 0;
  std::uint64_t stale_frames = 0;
  std::uint64_t wrong_size = 0;
  std::vector<double> latency_ms;  // capture -> received, every frame
  // capture -> received for the first frame that shows each capture: how long a sensor
  // state takes to reach the operator. Every frame's age also counts the time a state stays
  // the newest, up to a sensor period (67 ms at 15 Hz), however fast the daemon renders.
  std::vector<double> first_latency_ms;
  double render_ms_sum = 0.0, encode_ms_sum = 0.0;
  std::string error;               // how the stream ended, if not by us
};

std::shared_ptr<grpc::Channel> MakeChannel(const std::string& server, int tag) {
  grpc::ChannelArguments a;
  a.SetMaxReceiveMessageSize(-1);
  // Every viewer gets its own connection, as separate operator stations would.
  a.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
  a.SetInt("excaview.bench.viewer", tag);
  a.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, 500);
  a.SetInt(GRPC_ARG_MIN_RECONNECT_BACKOFF_MS, 500);
  a.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, 1000);
  return grpc::CreateCustomChannel(server, grpc::InsecureChannelCredentials(), a);
}

void RunViewer(const std::string& server, const LoadOptions& o, int index, int viewers, Clock::time_point t0,
               Clock::time_point measure_from, Clock::time_point end, std::atomic<bool>* abort, ViewerResult* out) {
  auto stub = v1::OperatorView::NewStub(MakeChannel(server, index));
  grpc::ClientContext context;
  auto stream = stub->StreamView(&context);
  std::uint64_t request_id = 1;
  auto seconds = [&](Clock::time_point t) { return std::chrono::duration<double>(t - t0).count(); };
  if (!stream->Write(ViewAt(o, index, viewers, seconds(Clock::now()), request_id))) {
    out->error = "the daemon closed the stream";
  }
  std::uint64_t last_state = 0;
  v1::Frame frame;
  while (out->error.empty() && !abort->load() && stream->Read(&frame)) {
    const std::int64_t now_us = NowUnixUs();
    const auto now = Clock::now();
    if (now >= end) break;
    if (now >= measure_from) {
      ++out->frames;
      out->bytes += frame.jpeg().size();
      if (last_state != 0 && frame.sensor_state_sequence() > last_state + 1) {
        out->states_skipped += frame.sensor_state_sequence() - last_state - 1;
      }
      out->latency_ms.push_back((now_us - frame.capture_unix_us()) / 1000.0);
      if (frame.sensor_state_sequence() > last_state) {
        out->first_latency_ms.push_back((now_us - frame.capture_unix_us()) / 1000.0);
      }
      out->render_ms_sum += frame.render_us() / 1000.0;
      out->encode_ms_sum += frame.encode_us() / 1000.0;
      if (frame.stale()) ++out->stale_frames;
      if (frame.width() != o.width || frame.height() != o.height) ++out->wrong_size;
    }
    last_state = frame.sensor_state_sequence();
    // The next viewpoint as soon as a frame arrives: the daemon renders every frame of a
    // moving viewer from a new view, as it would for an operator dragging the view around.
    if (o.orbit && !stream->Write(ViewAt(o, index, viewers, seconds(now), ++request_id))) break;
  }
  context.TryCancel();
  const grpc::Status s = stream->Finish();
  if (out->error.empty() && !s.ok() && s.error_code() != grpc::StatusCode::CANCELLED) {
    out->error = absl::StrCat(static_cast<int>(s.error_code()), " ", s.error_message());
  }
}

// ---------------------------------------------------------------------------------------------

std::string Num(double v, int decimals = 1) {
  if (!std::isfinite(v)) return "null";
  return absl::StrFormat("%.*f", decimals, v);
}

void TimingJson(std::ostream& j, const char* name, const v1::TimingSummary& t) {
  j << "    \"" << name << "\": {\"count\": " << t.count() << ", \"mean_ms\": " << Num(t.mean_ms(), 2)
    << ", \"p50_ms\": " << Num(t.p50_ms(), 2) << ", \"p99_ms\": " << Num(t.p99_ms(), 2) << "}";
}

absl::Status Run(int argc, char** argv) {
  auto args = CliArgs::Parse(argc, argv,
                             {"server", "daemon-pid", "sim-rig", "sim-recording", "cache-dir", "decode-scale", "dome-sampling", "daemon-binary",
                              "daemon-log", "viewers", "size", "quality", "mode", "arm", "motion", "max-fps",
                              "duration", "warmup", "wait", "json"},
                             {"help"});
  if (!args.ok()) return args.status();
  if (args->Has("help")) {
    std::fputs(kUsage, stdout);
    return absl::OkStatus();
  }
  if (!args->positional().empty()) {
    return absl::InvalidArgumentError(absl::StrCat("unexpected argument '", args->positional()[0], "'"));
  }

  LoadOptions load;
  auto viewers_d = args->GetDouble("viewers", 1);
  if (!viewers_d.ok()) return viewers_d.status();
  if (*viewers_d < 1 || *viewers_d > 256 || *viewers_d != std::floor(*viewers_d)) {
    return absl::InvalidArgumentError("--viewers must be a whole number in 1..256");
  }
  const int viewers = static_cast<int>(*viewers_d);
  auto size = args->GetSize("size", 1280, 720);
  if (!size.ok()) return size.status();
  load.width = size->first;
  load.height = size->second;
  auto quality = args->GetDouble("quality", 85);
  if (!quality.ok()) return quality.status();
  if (*quality < 1 || *quality > 100) return absl::InvalidArgumentError("--quality must be in 1..100");
  load.quality = static_cast<int>(*quality);
  const std::string mode = args->Get("mode", "proposed");
  if (mode != "proposed" && mode != "conventional") return absl::InvalidArgumentError("--mode: proposed or conventional");
  load.mode = mode == "proposed" ? v1::RENDER_MODE_PROPOSED : v1::RENDER_MODE_CONVENTIONAL;
  const std::string arm = args->Get("arm", "solid");
  if (arm != "solid" && arm != "ghost" && arm != "hidden") return absl::InvalidArgumentError("--arm: solid, ghost or hidden");
  load.arm = arm == "solid" ? v1::ARM_STYLE_SOLID : arm == "ghost" ? v1::ARM_STYLE_GHOST : v1::ARM_STYLE_HIDDEN;
  const std::string motion = args->Get("motion", "orbit");
  if (motion != "orbit" && motion != "still") return absl::InvalidArgumentError("--motion: orbit or still");
  load.orbit = motion == "orbit";
  auto max_fps = args->GetDouble("max-fps", 0.0);
  if (!max_fps.ok()) return max_fps.status();
  if (*max_fps < 0) return absl::InvalidArgumentError("--max-fps must be >= 0");
  load.max_fps = *max_fps;
  auto duration = args->GetDouble("duration", 20.0);
  auto warmup = args->GetDouble("warmup", 3.0);
  auto wait_s = args->GetDouble("wait", 1800.0);
  if (!duration.ok()) return duration.status();
  if (!warmup.ok()) return warmup.status();
  if (!wait_s.ok()) return wait_s.status();
  if (*duration <= 0) return absl::InvalidArgumentError("--duration must be > 0");
  if (*warmup < 0) return absl::InvalidArgumentError("--warmup must be >= 0");
  const bool external = args->Has("server");
  if (external && (args->Has("sim-rig") || args->Has("sim-recording") || args->Has("cache-dir") || args->Has("decode-scale") ||
                   args->Has("dome-sampling") || args->Has("daemon-binary") || args->Has("daemon-log"))) {
    return absl::InvalidArgumentError("--server connects to a running daemon: --sim-*, --cache-dir and --daemon-* "
                                      "are for the daemon this program starts");
  }
  if (!external && args->Has("daemon-pid")) return absl::InvalidArgumentError("--daemon-pid needs --server");
  fs::path json_path;
  if (args->Has("json")) {
    json_path = args->Get("json");
    std::ofstream probe(json_path, std::ios::app);
    if (!probe) return absl::PermissionDeniedError(absl::StrCat("cannot write ", json_path.string()));
  }

  // The daemon.
  std::unique_ptr<ChildDaemon> child;
  std::string server;
  pid_t daemon_pid = 0;
  fs::path temp_log;
  if (external) {
    server = args->Get("server");
    if (args->Has("daemon-pid")) {
      auto pid = args->GetDouble("daemon-pid", 0);
      if (!pid.ok()) return pid.status();
      daemon_pid = static_cast<pid_t>(*pid);
      if (!SampleProcess(daemon_pid)) {
        return absl::InvalidArgumentError(absl::StrCat("--daemon-pid ", daemon_pid, ": no such process here"));
      }
    }
  } else {
    auto port = FreePort();
    if (!port.ok()) return port.status();
    server = absl::StrCat("127.0.0.1:", *port);
    fs::path binary = args->Get("daemon-binary");
    if (binary.empty()) {
      // Installed side by side, or in the build tree (bench/ next to tools/).
      const fs::path self = fs::weakly_canonical(fs::path("/proc/self/exe")).parent_path();
      binary = fs::exists(self / "excaview-server") ? self / "excaview-server" : self.parent_path() / "tools" / "excaview-server";
    }
    std::vector<std::string> dargs = {"--sim", "--listen", server};
    for (const char* o : {"sim-rig", "sim-recording", "cache-dir", "decode-scale", "dome-sampling"}) {
      if (args->Has(o)) {
        dargs.push_back(absl::StrCat("--", o));
        dargs.push_back(args->Get(o));
      }
    }
    fs::path log = args->Get("daemon-log");
    if (log.empty()) {
      log = temp_log = fs::temp_directory_path() / absl::StrCat("excaview-bench-daemon-", getpid(), ".log");
    }
    auto started = ChildDaemon::Start(binary, dargs, log);
    if (!started.ok()) return started.status();
    child = std::move(*started);
    daemon_pid = child->pid();
    std::fprintf(stderr, "excaview-bench: started %s --sim on %s (log %s)\n", binary.c_str(), server.c_str(), log.c_str());
  }
  auto fail_with_log = [&](absl::Status s) {
    if (child) s = absl::Status(s.code(), absl::StrCat(s.message(), "\ndaemon log (", child->log().string(), "):\n", child->Tail(15)));
    return s;
  };

  // Wait for the first frame: a fresh cache renders the default recording first.
  {
    auto stub = v1::OperatorView::NewStub(MakeChannel(server, -1));
    const auto deadline = Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(*wait_s));
    auto next_note = Clock::now() + std::chrono::seconds(10);
    const auto waited_from = Clock::now();
    while (true) {
      if (child && child->Exited()) {
        return fail_with_log(absl::InternalError(absl::StrCat("the daemon exited with code ", *child->Exited())));
      }
      grpc::ClientContext context;
      context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(2));
      v1::ViewRequest small;
      small.set_width(64);
      small.set_height(64);
      v1::Frame frame;
      const grpc::Status s = stub->Snapshot(&context, small, &frame);
      if (s.ok()) break;
      const bool retry = s.error_code() == grpc::StatusCode::UNAVAILABLE || s.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED;
      if (!retry) return fail_with_log(absl::UnavailableError(absl::StrCat("snapshot from ", server, ": ", s.error_message())));
      if (Clock::now() > deadline) {
        return fail_with_log(absl::UnavailableError(absl::StrCat("no frame from ", server, " within ", *wait_s, " s")));
      }
      if (Clock::now() > next_note) {
        std::fprintf(stderr, "excaview-bench: waiting for the daemon's first frame (%.0f s; a first run renders the "
                             "default recording)\n", std::chrono::duration<double>(Clock::now() - waited_from).count());
        next_note += std::chrono::seconds(10);
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(250));
    }
  }

  std::fprintf(stderr, "excaview-bench: %d viewer(s) at %dx%d, %s, %s, warm-up %.1f s, measuring %.1f s\n", viewers,
               load.width, load.height, mode.c_str(), load.orbit ? "moving viewpoints" : "still viewpoints", *warmup,
               *duration);
  const auto t0 = Clock::now();
  const auto measure_from = t0 + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(*warmup));
  const auto end = measure_from + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(*duration));
  std::vector<ViewerResult> results(static_cast<size_t>(viewers));
  std::atomic<bool> abort{false};
  std::vector<std::thread> threads;
  for (int i = 0; i < viewers; ++i) {
    threads.emplace_back(RunViewer, server, load, i, viewers, t0, measure_from, end, &abort, &results[static_cast<size_t>(i)]);
  }
  // Sample the daemon while the viewers run.
  std::optional<ProcSample> proc_start, proc_end;
  double peak_rss_mb = std::nan("");
  bool started_measuring = false;
  while (Clock::now() < end) {
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    if (daemon_pid > 0) {
      auto s = SampleProcess(daemon_pid);
      if (s) {
        peak_rss_mb = std::isnan(peak_rss_mb) ? s->rss_mb : std::max(peak_rss_mb, s->rss_mb);
        if (!started_measuring && Clock::now() >= measure_from) {
          proc_start = s;
          started_measuring = true;
        }
        proc_end = s;
      }
    }
    if (child && child->Exited()) {
      abort = true;
      break;
    }
  }
  const auto measured_until = std::min(Clock::now(), end);
  // Stats before the viewers leave, so that the per-viewer entries are still there.
  v1::Stats stats;
  bool have_stats = false;
  {
    auto stub = v1::OperatorView::NewStub(MakeChannel(server, -2));
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
    have_stats = stub->GetStats(&context, v1::GetStatsRequest(), &stats).ok();
  }
  abort = true;
  for (auto& t : threads) t.join();
  if (child && child->Exited()) {
    return fail_with_log(absl::InternalError(absl::StrCat("the daemon exited during the run with code ", *child->Exited())));
  }

  // Results.
  std::uint64_t abandoned = 0;
  for (const v1::ViewerStats& v : stats.viewers()) abandoned += v.renders_abandoned();
  const double secs = std::max(1e-9, std::chrono::duration<double>(measured_until - measure_from).count());
  std::vector<double> all_latency, all_first_latency;
  std::vector<double> fps;
  std::uint64_t bytes = 0, skipped = 0, frames = 0, stale = 0, wrong_size = 0;
  std::string errors;
  for (size_t i = 0; i < results.size(); ++i) {
    const ViewerResult& r = results[i];
    fps.push_back(r.frames / secs);
    all_latency.insert(all_latency.end(), r.latency_ms.begin(), r.latency_ms.end());
    all_first_latency.insert(all_first_latency.end(), r.first_latency_ms.begin(), r.first_latency_ms.end());
    bytes += r.bytes;
    skipped += r.states_skipped;
    frames += r.frames;
    stale += r.stale_frames;
    wrong_size += r.wrong_size;
    if (!r.error.empty()) errors += absl::StrCat("  viewer ", i, ": ", r.error, "\n");
  }
  const double fps_min = *std::min_element(fps.begin(), fps.end());
  double fps_mean = 0.0;
  for (double f : fps) fps_mean += f / static_cast<double>(fps.size());
  const double p50 = Percentile(all_latency, 50), p95 = Percentile(all_latency, 95), p99 = Percentile(all_latency, 99);
  const double first_p50 = Percentile(all_first_latency, 50), first_p95 = Percentile(all_first_latency, 95),
               first_p99 = Percentile(all_first_latency, 99);
  double cpu_percent = std::nan("");
  if (proc_start && proc_end && proc_end->cpu_s >= proc_start->cpu_s) {
    const double proc_secs = std::chrono::duration<double>(measured_until - measure_from).count();
    cpu_percent = 100.0 * (proc_end->cpu_s - proc_start->cpu_s) / std::max(1e-9, proc_secs);
  }
  const double hwm_mb = proc_end ? proc_end->hwm_mb : std::nan("");

  std::printf("\nexcaview-bench against %s: %d viewer(s), %dx%d, %s, %s, %.1f s measured\n\n", server.c_str(), viewers,
              load.width, load.height, mode.c_str(), load.orbit ? "moving viewpoints" : "still viewpoints", secs);
  std::printf("  %-7s %8s %10s %10s %10s %10s %10s %8s\n", "viewer", "fps", "p50 ms", "p95 ms", "p99 ms", "render ms",
              "encode ms", "skipped");
  for (size_t i = 0; i < results.size(); ++i) {
    const ViewerResult& r = results[i];
    const double n = std::max<double>(1, static_cast<double>(r.frames));
    std::printf("  %-7zu %8.1f %10.1f %10.1f %10.1f %10.1f %10.2f %8llu\n", i, fps[i], Percentile(r.latency_ms, 50),
                Percentile(r.latency_ms, 95), Percentile(r.latency_ms, 99), r.render_ms_sum / n, r.encode_ms_sum / n,
                static_cast<unsigned long long>(r.states_skipped));
  }
  std::printf("\n  fps min / mean           %.1f / %.1f\n", fps_min, fps_mean);
  std::printf("  latency p50 / p95 / p99  %.1f / %.1f / %.1f ms (sensor capture -> frame received)\n", p50, p95, p99);
  std::printf("  new capture p50/p95/p99  %.1f / %.1f / %.1f ms (sensor capture -> first frame showing it)\n", first_p50,
              first_p95, first_p99);
  std::printf("  bandwidth                %.2f MB/s (%.1f kB per frame)\n", bytes / secs / 1e6,
              frames ? bytes / 1e3 / static_cast<double>(frames) : 0.0);
  std::printf("  daemon CPU               %s %%\n", Num(cpu_percent).c_str());
  std::printf("  daemon RSS peak (run)    %s MB (since start: %s MB)\n", Num(peak_rss_mb).c_str(), Num(hwm_mb).c_str());
  std::printf("  sensor states skipped    %llu (latest wins)\n", static_cast<unsigned long long>(skipped));
  if (stale) std::printf("  STALE frames             %llu\n", static_cast<unsigned long long>(stale));
  if (have_stats) {
    auto line = [](const char* name, const v1::TimingSummary& t) {
      std::printf("  %-24s p50 %6.2f  p99 %6.2f  mean %6.2f ms (%llu)\n", name, t.p50_ms(), t.p99_ms(), t.mean_ms(),
                  static_cast<unsigned long long>(t.count()));
    };
    std::printf("\n  daemon stages over its last %.0f s (GetStats):\n", stats.window_s());
    line("decode (per state)", stats.decode());
    line("occlusion (per state)", stats.occlusion());
    line("depth mesh (per frame)", stats.depth_mesh());
    line("render wait (per frame)", stats.render_wait());
    line("render (per frame)", stats.render());
    line("encode (per frame)", stats.encode());
    std::printf("  ingest / prepare         %.1f / %.1f states/s\n", stats.ingest_fps(), stats.prepare_fps());
    std::printf("  renders abandoned        %llu (for a newer state, since the viewers connected)\n",
                static_cast<unsigned long long>(abandoned));
  }
  if (!errors.empty()) std::printf("\n  streams that ended with an error:\n%s", errors.c_str());

  if (!json_path.empty()) {
    std::ofstream j(json_path, std::ios::trunc);
    j << "{\n  \"server\": \"" << server << "\",\n  \"viewers\": " << viewers << ",\n  \"width\": " << load.width
      << ",\n  \"height\": " << load.height << ",\n  \"quality\": " << load.quality << ",\n  \"mode\": \"" << mode
      << "\",\n  \"motion\": \"" << motion << "\",\n  \"duration_s\": " << Num(secs, 2)
      << ",\n  \"fps_min\": " << Num(fps_min, 2) << ",\n  \"fps_mean\": " << Num(fps_mean, 2) << ",\n  \"fps\": [";
    for (size_t i = 0; i < fps.size(); ++i) j << (i ? ", " : "") << Num(fps[i], 2);
    j << "],\n  \"latency_p50_ms\": " << Num(p50, 2) << ",\n  \"latency_p95_ms\": " << Num(p95, 2)
      << ",\n  \"latency_p99_ms\": " << Num(p99, 2) << ",\n  \"capture_latency_p50_ms\": " << Num(first_p50, 2)
      << ",\n  \"capture_latency_p95_ms\": " << Num(first_p95, 2)
      << ",\n  \"capture_latency_p99_ms\": " << Num(first_p99, 2) << ",\n  \"peak_rss_mb\": " << Num(peak_rss_mb)
      << ",\n  \"rss_since_start_mb\": " << Num(hwm_mb) << ",\n  \"cpu_percent\": " << Num(cpu_percent)
      << ",\n  \"bytes_per_s\": " << Num(bytes / secs, 0) << ",\n  \"frames\": " << frames
      << ",\n  \"states_skipped\": " << skipped << ",\n  \"stale_frames\": " << stale
      << ",\n  \"wrong_size_frames\": " << wrong_size << ",\n  \"stream_errors\": " << (errors.empty() ? 0 : 1);
    if (have_stats) {
      j << ",\n  \"renders_abandoned\": " << abandoned;
      j << ",\n  \"stages\": {\n";
      TimingJson(j, "decode", stats.decode());
      j << ",\n";
      TimingJson(j, "occlusion", stats.occlusion());
      j << ",\n";
      TimingJson(j, "depth_mesh", stats.depth_mesh());
      j << ",\n";
      TimingJson(j, "render_wait", stats.render_wait());
      j << ",\n";
      TimingJson(j, "render", stats.render());
      j << ",\n";
      TimingJson(j, "encode", stats.encode());
      j << "\n  }";
    }
    j << "\n}\n";
    if (!j) return absl::PermissionDeniedError(absl::StrCat("cannot write ", json_path.string()));
    std::printf("\n  JSON: %s\n", json_path.c_str());
  }
  if (child) child->Stop();
  if (!temp_log.empty()) fs::remove(temp_log);
  if (!errors.empty()) return absl::InternalError("some viewer streams failed (above)");
  if (wrong_size) return absl::InternalError(absl::StrCat(wrong_size, " frames had the wrong size"));
  if (frames == 0) return absl::InternalError("no frame was received in the measured interval");
  return absl::OkStatus();
}

}  // namespace
}  // namespace excaview::bench

int main(int argc, char** argv) { return excaview::tools::ReportAndExit("excaview-bench", excaview::bench::Run(argc, argv)); }
