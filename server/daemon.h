// excaview's render daemon: the gRPC services (machine ingest, operator views), the pipeline
// thread and the viewers' render loops, around one Renderer.
//
// Threads: gRPC's sync server gives every stream its own thread. The machine's stream
// validates and publishes sensor snapshots; the pipeline thread turns the newest snapshot
// into a FrameState; each viewer's thread renders the newest FrameState for its own view
// (TBB spreads one render over the cores) and writes one frame at a time, so a slow viewer
// only skips states (latest wins) and never holds more than its one frame.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include <grpcpp/grpcpp.h>

#include "absl/status/statusor.h"
#include "excaview/v1/excaview.grpc.pb.h"
#include "scene/renderer.h"
#include "server/pipeline.h"
#include "server/recording.h"
#include "server/render_gate.h"
#include "server/rig_proto.h"
#include "server/sensor_ingest.h"
#include "server/stats.h"
#include "server/view_request.h"

namespace excaview::server {

struct DaemonOptions {
  std::string listen = "127.0.0.1:50051";  // host:port; port 0 picks a free one
  std::filesystem::path rig_path;
  ViewLimits view_limits;
  int max_viewers = 16;
  // A camera (or the whole machine) silent for longer than this is reported stale.
  double stale_after_s = 0.25;
  std::int64_t max_message_bytes = kDefaultMaxMessageBytes;
  std::int64_t max_image_bytes = kDefaultMaxImageBytes;
  // When set, every machine message, with the ack it got, is appended to this recording.
  std::filesystem::path record_path;
  // Camera JPEGs are decoded at 1/decode_scale of their size (1, 2 or 4; TurboJPEG scales in
  // its inverse DCT). Four 2048 x 2048 cameras at 15 Hz take about two cores to decode at full
  // size and a third of that at 1/2; views then sample the halved image where they would
  // have sampled the full one, which shows only in views that magnify the camera images.
  int decode_scale = 1;
  // Where views take the dome's colours from: the frame's dome texture, blended once per
  // sensor frame and shared by every viewer (the default: a view costs a few times less), or
  // the camera images per pixel (exact, one resampling fewer, every viewer pays for it).
  scene::DomeSampling dome_sampling = scene::DomeSampling::kTexture;
  // A moving viewer waits for a sensor state due within half a render instead of rendering
  // the one before it (FramePacingWait): frames 15 - 21 ms younger at the median for 4 - 13 %
  // of a lone viewer's frame rate (docs/PERFORMANCE.md). Off: every viewer renders as fast as
  // it can.
  bool frame_pacing = true;
  // Viewers' renders that run at once (RenderGate); the others wait their turn and then
  // render the newest state. Each render uses every core, so more than one only shares them.
  int renders_at_once = 1;
};
inline constexpr int kMaxRendersAtOnce = 64;

class Daemon {
 public:
  // Loads the rig (a few seconds: machine meshes, dome, dome-camera map), starts the
  // pipeline and listens. Errors: the rig (InvalidArgument/NotFound), the address
  // (Unavailable).
  static absl::StatusOr<std::unique_ptr<Daemon>> Start(const DaemonOptions& options);
  ~Daemon();

  // host:port actually listened on.
  const std::string& address() const { return address_; }
  int port() const { return port_; }
  const scene::Renderer& renderer() const { return *renderer_; }
  const Pipeline& pipeline() const { return *pipeline_; }
  v1::Stats Stats() const;

  // Stops accepting, ends every stream with UNAVAILABLE within `grace`, stops the pipeline.
  void Shutdown(std::chrono::milliseconds grace = std::chrono::milliseconds(1500));
  bool shutting_down() const { return stopping_.load(); }

 private:
  class IngestService;
  class ViewService;
  class ViewReactor;
  friend class IngestService;
  friend class ViewService;
  friend class ViewReactor;
  Daemon() = default;

  struct ViewerInfo {
    std::string peer;
    std::int64_t connected_unix_us = 0;
    int width = 0, height = 0;
    std::uint64_t request_id = 0;
    std::uint64_t frames_sent = 0, frames_skipped = 0, renders_abandoned = 0;
    std::shared_ptr<TimingWindow> latency;  // also gives the frame rate
  };

  // True while the machine's stream is connected with its newest message within
  // stale_after_s; frames rendered otherwise are marked STALE.
  bool SensorsLive(std::int64_t now_unix_us) const;
  // Keeps the health service's excaview.v1.OperatorView entry SERVING while a state has been
  // prepared and the sensors are live, until shutdown.
  void WatchHealth();

  // Renders `view` from `state` into a Frame (everything but sequence and sent time). With
  // `abandon` (Renderer::Render's), false when it stopped the render: no frame then. `pass`
  // (the caller's turn at render_gate_, if it has one) is given back once the picture is
  // rendered: the encode needs no turn.
  absl::StatusOr<bool> RenderFrame(const PreparedState& state, const ResolvedView& view, scene::ViewCache* cache,
                                   scene::JpegCodec* codec, v1::Frame* frame,
                                   const std::function<bool(double)>* abandon = nullptr,
                                   RenderGate::Pass* pass = nullptr);

  DaemonOptions options_;
  std::shared_ptr<scene::EmbreeDevice> device_;
  std::unique_ptr<scene::Renderer> renderer_;
  v1::Rig rig_proto_;
  std::unique_ptr<SensorIngest> ingest_;
  std::unique_ptr<Pipeline> pipeline_;
  std::unique_ptr<IngestService> ingest_service_;
  std::unique_ptr<ViewService> view_service_;
  std::unique_ptr<grpc::Server> server_;
  std::string address_;
  int port_ = 0;
  std::atomic<bool> stopping_{false};
  std::atomic<int> depth_streams_{0};
  std::int64_t started_unix_us_ = 0;
  std::thread health_thread_;
  std::mutex health_mu_;
  std::condition_variable health_wake_;  // Shutdown ends the watcher's wait

  std::mutex record_mu_;
  std::unique_ptr<RecordingWriter> recorder_;

  std::unique_ptr<RenderGate> render_gate_;
  TimingWindow ingest_times_, render_times_, encode_times_, render_wait_times_;
  mutable std::mutex viewers_mu_;
  std::map<std::uint64_t, ViewerInfo> viewers_;
  std::uint64_t next_viewer_id_ = 1;
};

std::int64_t NowUnixUs();

}  // namespace excaview::server
