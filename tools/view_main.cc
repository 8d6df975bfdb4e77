// excaview-view: the operator's client. By default a window shows the live stream and steers
// the view (tools/view_window.h); headless modes write one snapshot or a run of frames with
// their metadata, and --health answers whether the daemon serves.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <thread>

#include <grpcpp/grpcpp.h>

#include "absl/strings/str_cat.h"
#include "excaview/v1/excaview.grpc.pb.h"
#include "tools/cli_args.h"
#include "tools/view_health.h"
#include "tools/view_window.h"

namespace excaview::tools {
namespace {

namespace fs = std::filesystem;

constexpr char kUsage[] = R"(excaview-view: view the live stream of an excaview daemon.

  excaview-view [--server HOST:PORT] [view options]
                             a window with the live stream, steered with mouse and keys
                             (needs an X display; see the controls below)
  --server HOST:PORT         the daemon (default 127.0.0.1:50051)
  --snapshot FILE.jpg        write one frame of the newest state and exit
  --record DIR               write streamed frames as DIR/frame_000001.jpg ... and
                             DIR/frames.jsonl (sequence, times, latency, stale flag)
    --frames N               stop after N frames (default 30)
    --duration S             or after S seconds
  --wait S                   how long to wait for the daemon's first frame (default 30)
  --health                   exit 0 when the daemon answers SERVING to grpc.health.v1
                             Check (service ""), 1 otherwise; gives up after --wait S
                             (default 5 here)

View (defaults: the daemon's, bird's-eye 1280x720; the window starts with it and `r`
returns to it):
  --view PRESET              birdseye, rear, left, right, front-high, operator
  --pose x,y,z,roll,pitch,yaw  explicit pinhole view in the base frame (m, rad)
  --fov DEG                  horizontal field of view
  --scale M                  metres per pixel (orthographic)
  --size WxH                 output size
  --mode proposed|conventional
  --arm solid|ghost|hidden
  --quality Q                JPEG quality 1..100
  --max-fps F                frame-rate cap for this viewer

)";

absl::StatusOr<v1::ViewRequest> BuildRequest(const CliArgs& args) {
  v1::ViewRequest r;
  r.set_request_id(1);
  const std::string view = args.Get("view");
  if (!view.empty()) {
    static const std::map<std::string, v1::ViewPreset> presets = {
        {"birdseye", v1::VIEW_PRESET_BIRDSEYE}, {"rear", v1::VIEW_PRESET_REAR},
        {"left", v1::VIEW_PRESET_LEFT},         {"right", v1::VIEW_PRESET_RIGHT},
        {"front-high", v1::VIEW_PRESET_FRONT_HIGH}, {"operator", v1::VIEW_PRESET_OPERATOR}};
    auto it = presets.find(view);
    if (it == presets.end()) return absl::InvalidArgumentError(absl::StrCat("unknown view preset '", view, "'"));
    r.set_preset(it->second);
  }
  if (args.Has("pose")) {
    if (!view.empty()) return absl::InvalidArgumentError("--view and --pose exclude each other");
    auto p = args.GetDoubles("pose", 6);
    if (!p.ok()) return p.status();
    v1::ViewPose* pose = r.mutable_pose();
    pose->set_x_m((*p)[0]); pose->set_y_m((*p)[1]); pose->set_z_m((*p)[2]);
    pose->set_roll_rad((*p)[3]); pose->set_pitch_rad((*p)[4]); pose->set_yaw_rad((*p)[5]);
  }
  auto fov = args.GetDouble("fov", 0.0);
  if (!fov.ok()) return fov.status();
  r.set_horizontal_fov_deg(*fov);
  auto scale = args.GetDouble("scale", 0.0);
  if (!scale.ok()) return scale.status();
  r.set_metres_per_pixel(*scale);
  if (args.Has("size")) {
    auto size = args.GetSize("size", 0, 0);
    if (!size.ok()) return size.status();
    r.set_width(size->first);
    r.set_height(size->second);
  }
  const std::string mode = args.Get("mode", "proposed");
  if (mode != "proposed" && mode != "conventional") return absl::InvalidArgumentError("--mode: proposed or conventional");
  r.set_mode(mode == "proposed" ? v1::RENDER_MODE_PROPOSED : v1::RENDER_MODE_CONVENTIONAL);
  const std::string arm = args.Get("arm", "solid");
  if (arm != "solid" && arm != "ghost" && arm != "hidden") return absl::InvalidArgumentError("--arm: solid, ghost or hidden");
  r.set_arm(arm == "solid" ? v1::ARM_STYLE_SOLID : arm == "ghost" ? v1::ARM_STYLE_GHOST : v1::ARM_STYLE_HIDDEN);
  auto quality = args.GetDouble("quality", 0.0);
  if (!quality.ok()) return quality.status();
  r.set_jpeg_quality(static_cast<int>(*quality));
  auto fps = args.GetDouble("max-fps", 0.0);
  if (!fps.ok()) return fps.status();
  r.set_max_fps(*fps);
  return r;
}

std::int64_t NowUs() {
  return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
}

absl::Status WriteFile(const fs::path& path, const std::string& bytes) {
  std::ofstream f(path, std::ios::binary);
  f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!f) return absl::PermissionDeniedError(absl::StrCat("cannot write ", path.string()));
  return absl::OkStatus();
}

absl::Status FromGrpc(const grpc::Status& s, const std::string& what) {
  if (s.ok()) return absl::OkStatus();
  const auto code = static_cast<absl::StatusCode>(s.error_code());
  return absl::Status(code, absl::StrCat(what, ": ", s.error_message()));
}

// Retries a daemon that is still starting (or restarting) every second, not with gRPC's
// backoff of up to 2 min.
std::shared_ptr<grpc::Channel> Connect(const std::string& server) {
  grpc::ChannelArguments channel_args;
  channel_args.SetMaxReceiveMessageSize(-1);
  channel_args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, 500);
  channel_args.SetInt(GRPC_ARG_MIN_RECONNECT_BACKOFF_MS, 500);
  channel_args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, 1000);
  return grpc::CreateCustomChannel(server, grpc::InsecureChannelCredentials(), channel_args);
}

absl::Status Run(int argc, char** argv) {
  auto args = CliArgs::Parse(argc, argv,
                             {"server", "snapshot", "record", "frames", "duration", "wait", "view", "pose",
                              "fov", "scale", "size", "mode", "arm", "quality", "max-fps"},
                             {"help", "health"});
  if (!args.ok()) return args.status();
  if (args->Has("help")) {
    std::fputs(kUsage, stdout);
    std::fputs(kViewWindowControls, stdout);
    return absl::OkStatus();
  }
  if (args->Has("snapshot") + args->Has("record") + args->Has("health") > 1) {
    return absl::InvalidArgumentError("give at most one of --snapshot, --record and --health");
  }
  const std::string server = args->Get("server", "127.0.0.1:50051");
  if (args->Has("health")) {
    auto timeout_s = args->GetDouble("wait", 5.0);
    if (!timeout_s.ok()) return timeout_s.status();
    if (auto s = CheckDaemonHealth(server, *timeout_s); !s.ok()) return s;
    std::printf("excaview-view: %s is SERVING\n", server.c_str());
    return absl::OkStatus();
  }
  auto request = BuildRequest(*args);
  if (!request.ok()) return request.status();
  auto channel = Connect(server);
  if (!args->Has("snapshot") && !args->Has("record")) return RunViewWindow(server, *request, channel);

  auto wait_s = args->GetDouble("wait", 30.0);
  if (!wait_s.ok()) return wait_s.status();
  auto stub = v1::OperatorView::NewStub(channel);
  const auto deadline = std::chrono::system_clock::now() + std::chrono::duration_cast<std::chrono::system_clock::duration>(
                                                               std::chrono::duration<double>(*wait_s));
  if (!channel->WaitForConnected(deadline)) {
    return absl::UnavailableError(absl::StrCat("no daemon answers at ", server, " (start one with excaview-server --sim)"));
  }

  if (args->Has("snapshot")) {
    const fs::path out = args->Get("snapshot");
    // The daemon may still be preparing its first state: retry UNAVAILABLE until --wait.
    while (true) {
      grpc::ClientContext context;
      v1::Frame frame;
      const grpc::Status s = stub->Snapshot(&context, *request, &frame);
      if (s.ok()) {
        if (auto w = WriteFile(out, frame.jpeg()); !w.ok()) return w;
        std::printf("excaview-view: wrote %s (%dx%d, %zu bytes, rendered in %.1f ms%s)\n", out.c_str(), frame.width(),
                    frame.height(), frame.jpeg().size(), frame.render_us() / 1000.0, frame.stale() ? ", STALE" : "");
        return absl::OkStatus();
      }
      if (s.error_code() != grpc::StatusCode::UNAVAILABLE || std::chrono::system_clock::now() > deadline) {
        return FromGrpc(s, "snapshot");
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
  }

  const fs::path dir = args->Get("record");
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) return absl::PermissionDeniedError(absl::StrCat("cannot create ", dir.string(), ": ", ec.message()));
  auto frames = args->GetDouble("frames", 30);
  auto duration = args->GetDouble("duration", 0.0);
  if (!frames.ok()) return frames.status();
  if (!duration.ok()) return duration.status();
  if (*frames < 1) return absl::InvalidArgumentError("--frames must be >= 1");
  std::ofstream meta(dir / "frames.jsonl");
  grpc::ClientContext context;
  auto stream = stub->StreamView(&context);
  stream->Write(*request);
  const auto t0 = std::chrono::steady_clock::now();
  int n = 0;
  v1::Frame frame;
  while (n < *frames && stream->Read(&frame)) {
    const std::int64_t now = NowUs();
    ++n;
    char name[32];
    std::snprintf(name, sizeof name, "frame_%06d.jpg", n);
    if (auto w = WriteFile(dir / name, frame.jpeg()); !w.ok()) return w;
    meta << "{\"file\":\"" << name << "\",\"sequence\":" << frame.sequence()
         << ",\"sensor_state\":" << frame.sensor_state_sequence() << ",\"capture_unix_us\":" << frame.capture_unix_us()
         << ",\"received_unix_us\":" << now << ",\"latency_ms\":" << (now - frame.capture_unix_us()) / 1000.0
         << ",\"render_ms\":" << frame.render_us() / 1000.0 << ",\"encode_ms\":" << frame.encode_us() / 1000.0
         << ",\"stale\":" << (frame.stale() ? "true" : "false") << "}\n";
    if (*duration > 0 && std::chrono::steady_clock::now() - t0 > std::chrono::duration<double>(*duration)) break;
  }
  context.TryCancel();
  const grpc::Status s = stream->Finish();
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (n == 0) return FromGrpc(s.ok() ? grpc::Status(grpc::StatusCode::UNAVAILABLE, "no frame received") : s, "stream");
  std::printf("excaview-view: wrote %d frames to %s in %.1f s (%.1f fps)\n", n, dir.c_str(), secs, n / secs);
  return absl::OkStatus();
}

}  // namespace
}  // namespace excaview::tools

int main(int argc, char** argv) { return excaview::tools::ReportAndExit("excaview-view", excaview::tools::Run(argc, argv)); }
