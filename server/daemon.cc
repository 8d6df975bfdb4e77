#include "server/daemon.h"

#include <sys/resource.h>
#include <unistd.h>

#include <cmath>

#include <cstring>

#include <condition_variable>
#include <optional>
#include <thread>

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>
#include <opencv2/imgproc.hpp>
#include <tbb/task_arena.h>
#include <tbb/task_scheduler_observer.h>

#include "absl/strings/str_cat.h"
#include "server/log.h"

namespace excaview::server {

std::int64_t NowUnixUs() {
  return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
}

namespace {

grpc::Status ToGrpc(const absl::Status& s) {
  if (s.ok()) return grpc::Status::OK;
  return grpc::Status(static_cast<grpc::StatusCode>(s.code()), std::string(s.message()));
}

void FillTiming(const TimingStats& t, v1::TimingSummary* out) {
  out->set_count(t.count);
  out->set_mean_ms(t.mean_ms);
  out->set_p50_ms(t.p50_ms);
  out->set_p99_ms(t.p99_ms);
  out->set_max_ms(t.max_ms);
}

// A visible mark on frames whose content is not live.
void DrawStaleMark(cv::Mat* rgb) {
  const double scale = std::max(0.6, rgb->cols / 900.0);
  const int thickness = std::max(2, static_cast<int>(scale * 2));
  int baseline = 0;
  const cv::Size text = cv::getTextSize("STALE", cv::FONT_HERSHEY_SIMPLEX, scale, thickness, &baseline);
  const cv::Point origin(12, 12 + text.height);
  cv::rectangle(*rgb, cv::Point(4, 4), cv::Point(20 + text.width, 20 + text.height + baseline), cv::Scalar(200, 0, 0), cv::FILLED);
  cv::putText(*rgb, "STALE", origin, cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(255, 255, 255), thickness, cv::LINE_AA);
}

// The pipeline's newest state in place of `state` where it is newer: a render that waited for
// its turn (RenderGate) draws what is newest when it starts, not what was when it asked.
void TakeNewerState(const Pipeline& pipeline, std::shared_ptr<const PreparedState>* state) {
  if (auto newer = pipeline.Latest(); newer && newer->sequence > (*state)->sequence) *state = std::move(newer);
}

// The health service's entry that follows whether there is live sensor data.
constexpr char kOperatorViewService[] = "excaview.v1.OperatorView";

}  // namespace

// ---------------------------------------------------------------------------------------------
// Machine side.
class Daemon::IngestService final : public v1::MachineIngest::Service {
 public:
  explicit IngestService(Daemon* d) : d_(d) {}

  grpc::Status GetRig(grpc::ServerContext*, const v1::GetRigRequest*, v1::Rig* rig) override {
    *rig = d_->rig_proto_;
    return grpc::Status::OK;
  }

  grpc::Status StreamSensorFrames(grpc::ServerContext* context,
                                  grpc::ServerReaderWriter<v1::SensorFrameAck, v1::SensorFrame>* stream) override {
    if (d_->stopping_) return grpc::Status(grpc::StatusCode::UNAVAILABLE, "daemon shutting down");
    std::uint64_t generation;
    {
      // One live ingest stream: a reconnecting machine replaces the old (maybe dead) one.
      std::lock_guard<std::mutex> lock(mu_);
      if (active_ != nullptr) active_->TryCancel();
      active_ = context;
      generation = ++generation_;
    }
    d_->ingest_->BeginStream();
    d_->ingest_->SetConnected(true);
    Log(LogLevel::kInfo, "ingest", {{"event", "machine connected"}, {"peer", context->peer()}});
    v1::SensorFrame frame;
    std::uint64_t frames = 0;
    while (!d_->stopping_ && stream->Read(&frame)) {
      const std::int64_t now = NowUnixUs();
      const auto t0 = std::chrono::steady_clock::now();
      std::optional<v1::SensorFrame> copy;
      if (d_->recorder_) copy = frame;  // Accept moves the image bytes out
      v1::SensorFrameAck ack = d_->ingest_->Accept(&frame, now);
      d_->ingest_times_.Add(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
      if (copy) Record(std::move(*copy), ack, now);
      ++frames;
      if (!stream->Write(ack)) break;
    }
    bool replaced;
    {
      std::lock_guard<std::mutex> lock(mu_);
      replaced = generation != generation_;
      if (!replaced) active_ = nullptr;
    }
    if (!replaced) d_->ingest_->SetConnected(false);
    Log(LogLevel::kInfo, "ingest", {{"event", replaced ? "machine stream replaced" : "machine disconnected"},
                                    {"peer", context->peer()}, {"frames", std::to_string(frames)}});
    if (d_->stopping_) return grpc::Status(grpc::StatusCode::UNAVAILABLE, "daemon shutting down");
    // The newer stream cancelled this one (TryCancel above): its client sees CANCELLED
    // whatever is returned here, as a stream blocked in Read cannot be ended any other way.
    if (replaced) return grpc::Status::CANCELLED;
    return grpc::Status::OK;
  }

 private:
  void Record(v1::SensorFrame frame, const v1::SensorFrameAck& ack, std::int64_t now) {
    // Capture times left at 0 became the receive time: store what the daemon used.
    for (v1::CameraImage& image : *frame.mutable_images())
      if (image.capture_unix_us() == 0) image.set_capture_unix_us(now);
    if (frame.has_joints() && frame.joints().capture_unix_us() == 0) frame.mutable_joints()->set_capture_unix_us(now);
    for (v1::RgbdImage& rgbd : *frame.mutable_rgbd())
      if (rgbd.capture_unix_us() == 0) rgbd.set_capture_unix_us(now);
    v1::RecordedFrame rec;
    rec.set_received_unix_us(now);
    *rec.mutable_frame() = std::move(frame);
    *rec.mutable_ack() = ack;
    std::lock_guard<std::mutex> lock(d_->record_mu_);
    if (auto s = d_->recorder_->Append(rec); !s.ok()) {
      Log(LogLevel::kError, "record", {{"error", std::string(s.message())}});
    }
  }

  Daemon* d_;
  std::mutex mu_;
  grpc::ServerContext* active_ = nullptr;
  std::uint64_t generation_ = 0;
};

// ---------------------------------------------------------------------------------------------
// Operator side.
class Daemon::ViewService final : public v1::OperatorView::WithCallbackMethod_StreamView<v1::OperatorView::Service> {
 public:
  explicit ViewService(Daemon* d) : d_(d) {}

  grpc::Status Snapshot(grpc::ServerContext*, const v1::ViewRequest* request, v1::Frame* frame) override {
    auto view = ResolveViewRequest(*request, d_->options_.view_limits);
    if (!view.ok()) return ToGrpc(view.status());
    auto state = d_->pipeline_->Latest();
    if (!state) return grpc::Status(grpc::StatusCode::UNAVAILABLE, "no sensor data has been prepared yet");
    scene::JpegCodec codec;
    RenderGate::Pass pass = d_->render_gate_->Enter();
    TakeNewerState(*d_->pipeline_, &state);
    if (auto s = d_->RenderFrame(*state, *view, nullptr, &codec, frame, nullptr, &pass); !s.ok()) return ToGrpc(s.status());
    frame->set_sequence(1);
    frame->set_sent_unix_us(NowUnixUs());
    return grpc::Status::OK;
  }

  // One message per new depth mesh, newest first (latest wins: a slow reader skips meshes and
  // sees the gap in `sequence`). Sync API: the stream holds one of gRPC's threads while open.
  grpc::Status StreamDepthMeshes(grpc::ServerContext* context, const v1::DepthMeshRequest* request,
                                 grpc::ServerWriter<v1::DepthMesh>* writer) override {
    const auto& rgbd = d_->renderer_->rig().rgbd;
    if (!rgbd) return grpc::Status(grpc::StatusCode::FAILED_PRECONDITION, "the rig has no RGB-D sensor");
    for (const std::string& id : request->sensor_ids()) {
      if (id != rgbd->id) {
        return grpc::Status(grpc::StatusCode::NOT_FOUND,
                            absl::StrCat("RGB-D sensor '", id, "' is not in the rig (it has '", rgbd->id, "')"));
      }
    }
    if (!(request->max_fps() >= 0.0) || !std::isfinite(request->max_fps())) {
      return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "max_fps must be >= 0");
    }
    // Each open stream holds a thread: as many as viewers are allowed.
    if (++d_->depth_streams_ > d_->options_.max_viewers) {
      --d_->depth_streams_;
      return grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                          absl::StrCat("this daemon serves at most ", d_->options_.max_viewers, " depth mesh streams"));
    }
    struct Leave { std::atomic<int>* n; ~Leave() { --*n; } } leave{&d_->depth_streams_};
    std::uint64_t sent_mesh = 0, sequence = 0, seen_state = 0;
    auto last_sent = std::chrono::steady_clock::time_point{};
    std::vector<Eigen::Vector3f> positions;
    while (!context->IsCancelled()) {
      if (d_->stopping_) return grpc::Status(grpc::StatusCode::UNAVAILABLE, "daemon shutting down");
      auto state = d_->pipeline_->WaitNewer(seen_state, std::chrono::milliseconds(50));
      if (!state) continue;
      seen_state = state->sequence;
      if (!state->depth_mesh || state->depth_mesh_sequence == sent_mesh) continue;
      if (request->max_fps() > 0.0 &&
          std::chrono::steady_clock::now() - last_sent < std::chrono::duration<double>(1.0 / request->max_fps())) {
        continue;
      }
      const scene::DepthMesh& mesh = state->depth_mesh->mesh;
      v1::DepthMesh out;
      out.set_sensor_id(rgbd->id);
      sequence += sent_mesh == 0 ? 1 : state->depth_mesh_sequence - sent_mesh;
      out.set_sequence(sequence);
      out.set_capture_unix_us(mesh.capture_us);
      mesh.PositionsInBase(&positions);
      out.mutable_positions()->Reserve(static_cast<int>(3 * positions.size()));
      for (const Eigen::Vector3f& p : positions) {
        out.add_positions(p.x());
        out.add_positions(p.y());
        out.add_positions(p.z());
      }
      out.mutable_heights_m()->Add(mesh.height_m.begin(), mesh.height_m.end());
      if (!request->omit_colours()) {
        std::string* rgb = out.mutable_colours_rgb8();
        rgb->resize(3 * mesh.rgb.size());
        for (size_t i = 0; i < mesh.rgb.size(); ++i) std::memcpy(&(*rgb)[3 * i], mesh.rgb[i].data(), 3);
      }
      out.mutable_indices()->Add(mesh.indices.begin(), mesh.indices.end());
      sent_mesh = state->depth_mesh_sequence;
      last_sent = std::chrono::steady_clock::now();
      if (!writer->Write(out)) break;
    }
    return grpc::Status(grpc::StatusCode::CANCELLED, "the client left");
  }

  grpc::Status GetStats(grpc::ServerContext*, const v1::GetStatsRequest*, v1::Stats* stats) override {
    *stats = d_->Stats();
    return grpc::Status::OK;
  }

  grpc::ServerBidiReactor<v1::ViewRequest, v1::Frame>* StreamView(grpc::CallbackServerContext* context) override;

 private:
  Daemon* d_;
};

// Nice value of the viewers' render threads, and of TBB's worker threads once they have
// helped a render (the pipeline's own threads and the rest of the daemon run at 0). At 15 a
// state's decoding takes the cores from the renders nearly whole, so that the state is ready
// sooner; the render it holds up is then one of the older state, which a viewer abandons
// (AbandonForNewerState) instead of making the newer state's first frame wait for it.
constexpr int kRenderNice = 15;

// Lowers the priority of every TBB worker that joins the render thread's arena. A worker
// serves any arena, the pipeline's too, and a thread cannot raise its priority again without
// privileges, so the workers stay at kRenderNice for good: the pipeline decodes on its own
// threads (Pipeline's JobThreads) and only its scene preparation uses the workers.
class RenderWorkerNice final : public tbb::task_scheduler_observer {
 public:
  RenderWorkerNice() { observe(true); }
  ~RenderWorkerNice() override { observe(false); }
  void on_scheduler_entry(bool is_worker) override {
    thread_local bool lowered = false;
    if (!is_worker || lowered) return;
    lowered = true;
    setpriority(PRIO_PROCESS, static_cast<id_t>(gettid()), kRenderNice);
  }
};

// One viewer's stream. gRPC's callback API calls the On* methods on its own threads; the
// viewer's render thread renders and starts one write at a time. Finish() may come from any
// of them (a bad request, the client cancelling, shutdown) and ends the stream with its
// status even while a read is pending.
class Daemon::ViewReactor final : public grpc::ServerBidiReactor<v1::ViewRequest, v1::Frame> {
 public:
  ViewReactor(Daemon* d, grpc::CallbackServerContext* context) : d_(d) {
    {
      std::lock_guard<std::mutex> lock(d_->viewers_mu_);
      if (d_->stopping_) {
        finished_ = true;
        Finish(grpc::Status(grpc::StatusCode::UNAVAILABLE, "daemon shutting down"));
        return;
      }
      if (static_cast<int>(d_->viewers_.size()) >= d_->options_.max_viewers) {
        finished_ = true;
        Finish(grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                            absl::StrCat("this daemon serves at most ", d_->options_.max_viewers, " viewers")));
        return;
      }
      id_ = d_->next_viewer_id_++;
      ViewerInfo& info = d_->viewers_[id_];
      info.peer = context->peer();
      info.connected_unix_us = NowUnixUs();
      info.latency = latency_ = std::make_shared<TimingWindow>();
    }
    Log(LogLevel::kInfo, "view", {{"event", "viewer connected"}, {"viewer", std::to_string(id_)}, {"peer", context->peer()}});
    StartRead(&request_);
    thread_ = std::thread([this] { RenderLoop(); });
  }

  void OnReadDone(bool ok) override {
    std::lock_guard<std::mutex> lock(mu_);
    if (!ok) {  // the client half-closed (or the call ended): keep serving the last view
      reading_done_ = true;
      WakeRenderLoopLocked();
      return;
    }
    auto view = ResolveViewRequest(request_, d_->options_.view_limits);
    if (!view.ok()) {
      FinishLocked(ToGrpc(view.status()));
      return;
    }
    pending_ = *std::move(view);
    WakeRenderLoopLocked();
    StartRead(&request_);
  }

  void OnWriteDone(bool ok) override {
    std::lock_guard<std::mutex> lock(mu_);
    write_in_flight_ = false;
    if (!ok) FinishLocked(grpc::Status(grpc::StatusCode::CANCELLED, "viewer went away"));
    cv_.notify_all();
  }

  void OnCancel() override {
    std::lock_guard<std::mutex> lock(mu_);
    FinishLocked(grpc::Status(grpc::StatusCode::CANCELLED, "viewer cancelled"));
  }

  void OnDone() override {
    if (thread_.joinable()) thread_.join();  // it sees finished_ within one wait
    if (id_ != 0) {
      std::lock_guard<std::mutex> lock(d_->viewers_mu_);
      d_->viewers_.erase(id_);
      Log(LogLevel::kInfo, "view", {{"event", "viewer left"}, {"viewer", std::to_string(id_)},
                                    {"frames", std::to_string(sequence_)}, {"status", final_message_}});
    }
    delete this;
  }

 private:
  void FinishLocked(grpc::Status status) {
    if (finished_) return;
    finished_ = true;
    final_message_ = status.ok() ? "OK" : status.error_message();
    Finish(std::move(status));
    WakeRenderLoopLocked();
  }
  // The render loop waits either on cv_ or, with a view already shown, in the pipeline for
  // the next state: both have to wake for a new view, or a viewpoint that arrives while the
  // loop waits for the next state would wait for it too (up to a sensor period).
  void WakeRenderLoopLocked() {
    cv_.notify_all();
    wake_ = true;
    d_->pipeline_->Wake();
  }

  void RenderLoop() {
    // Below the pipeline and ingest threads: a view can only be as fresh as the states the
    // pipeline prepares, and with many viewers rendering flat out on few cores the pipeline
    // would otherwise get a share per thread and fall behind the sensors.
    setpriority(PRIO_PROCESS, static_cast<id_t>(gettid()), kRenderNice);
    RenderWorkerNice workers_nice;
    std::optional<ResolvedView> view;
    scene::ViewCache cache;
    scene::JpegCodec codec;
    std::uint64_t rendered_state = 0;
    double render_ms = 0;  // this view's recent render and encode time (an average)
    auto last_frame = std::chrono::steady_clock::time_point{};
    // A view taken from pending_ but not rendered goes back there, unless a newer one came.
    auto requeue = [&] {
      std::lock_guard<std::mutex> lock(mu_);
      if (!pending_) pending_ = view;
    };
    while (true) {
      bool view_changed = false;
      {
        std::unique_lock<std::mutex> lock(mu_);
        cv_.wait_for(lock, std::chrono::milliseconds(50), [&] {
          return finished_ || d_->stopping_ || (!write_in_flight_ && (pending_ || view));
        });
        wake_ = false;
        if (finished_) return;
        if (d_->stopping_) {
          FinishLocked(grpc::Status(grpc::StatusCode::UNAVAILABLE, "daemon shutting down"));
          return;
        }
        if (write_in_flight_) continue;  // one frame in flight: a slow client skips states
        if (pending_) {
          view = std::move(pending_);
          pending_.reset();
          view_changed = true;
        } else if (!view) {
          // A client that half-closes before its first request gets the end of the stream.
          if (reading_done_) FinishLocked(grpc::Status::OK);
          continue;
        }
      }
      const auto now = std::chrono::steady_clock::now();
      if (view->max_fps > 0.0) {
        const auto next = last_frame + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                           std::chrono::duration<double>(1.0 / view->max_fps));
        if (now < next) {
          // The cap holds for a steering client too: its newest view waits in pending_.
          if (view_changed) requeue();
          std::unique_lock<std::mutex> lock(mu_);
          cv_.wait_until(lock, std::min(next, now + std::chrono::milliseconds(50)),
                         [&] { return finished_ || d_->stopping_; });
          continue;
        }
      }
      // Something new to show: a state, a view, or a second of silence (while stale the
      // picture is repeated so that clients see the flag).
      std::shared_ptr<const PreparedState> state;
      if (view_changed || now - last_frame > std::chrono::seconds(1)) {
        const Pipeline::Outlook outlook = d_->pipeline_->LatestAndNext();
        state = outlook.latest;
        if (state && d_->options_.frame_pacing) {
          const auto wait = FramePacingWait(outlook.next, now, render_ms);
          if (wait.count() > 0) {
            if (auto newer = d_->pipeline_->WaitNewer(state->sequence, wait, &wake_)) state = std::move(newer);
            if (wake_) {  // a newer view, or the stream's end, came meanwhile
              requeue();
              continue;
            }
          }
        }
      } else {
        state = d_->pipeline_->WaitNewer(rendered_state, std::chrono::milliseconds(50), &wake_);
        if (wake_) continue;  // a new view goes first, with the newest state
      }
      if (!state) {
        if (view_changed) requeue();  // render it once there is a state
        // None yet: wait for the first (or a newer view) instead of spinning.
        d_->pipeline_->WaitNewer(0, std::chrono::milliseconds(50), &wake_);
        continue;
      }
      // renders_at_once renders at a time (render_gate_).
      const auto w0 = std::chrono::steady_clock::now();
      RenderGate::Pass pass = d_->render_gate_->Enter();
      d_->render_wait_times_.Add(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - w0).count());
      if (d_->stopping_) continue;  // the loop's top ends the stream, without a last render
      TakeNewerState(*d_->pipeline_, &state);
      const std::uint64_t skipped = rendered_state != 0 && state->sequence > rendered_state + 1
                                        ? state->sequence - rendered_state - 1 : 0;
      v1::Frame frame;
      const auto r0 = std::chrono::steady_clock::now();
      // Once a newer state is ready, a frame of the state shown last may stop part way.
      const std::uint64_t rendering = state->sequence, last_shown = rendered_state;
      const std::function<bool(double)> abandon = [&](double shaded) {
        return AbandonForNewerState(rendering, last_shown, d_->pipeline_->latest_sequence(), shaded);
      };
      auto rendered = d_->RenderFrame(*state, *view, &cache, &codec, &frame, rendering == last_shown ? &abandon : nullptr, &pass);
      if (!rendered.ok()) {
        std::lock_guard<std::mutex> lock(mu_);
        FinishLocked(ToGrpc(rendered.status()));
        return;
      }
      if (!*rendered) {
        {
          std::lock_guard<std::mutex> lock(d_->viewers_mu_);
          ++d_->viewers_[id_].renders_abandoned;
        }
        if (view_changed) requeue();
        continue;
      }
      const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - r0).count();
      render_ms = render_ms > 0 ? 0.8 * render_ms + 0.2 * ms : ms;
      frame.set_sequence(++sequence_);
      const std::int64_t sent = NowUnixUs();
      frame.set_sent_unix_us(sent);
      rendered_state = state->sequence;
      last_frame = std::chrono::steady_clock::now();
      latency_->Add((sent - frame.received_unix_us()) / 1000.0);
      {
        std::lock_guard<std::mutex> lock(d_->viewers_mu_);
        ViewerInfo& info = d_->viewers_[id_];
        ++info.frames_sent;
        info.frames_skipped += skipped;
        info.width = view->camera.width;
        info.height = view->camera.height;
        info.request_id = view->request_id;
      }
      std::lock_guard<std::mutex> lock(mu_);
      if (finished_) return;
      out_ = std::move(frame);
      write_in_flight_ = true;
      StartWrite(&out_);
    }
  }

  Daemon* d_;
  std::uint64_t id_ = 0;
  std::shared_ptr<TimingWindow> latency_;
  std::mutex mu_;
  std::condition_variable cv_;
  v1::ViewRequest request_;  // the read in progress
  std::optional<ResolvedView> pending_;
  bool reading_done_ = false, write_in_flight_ = false, finished_ = false;
  std::atomic<bool> wake_{false};  // set with cv_'s notifications, cleared by the loop under mu_
  std::string final_message_;
  v1::Frame out_;  // the write in progress
  std::uint64_t sequence_ = 0;
  std::thread thread_;
};

grpc::ServerBidiReactor<v1::ViewRequest, v1::Frame>* Daemon::ViewService::StreamView(grpc::CallbackServerContext* context) {
  return new ViewReactor(d_, context);
}

// ---------------------------------------------------------------------------------------------

absl::StatusOr<bool> Daemon::RenderFrame(const PreparedState& state, const ResolvedView& view, scene::ViewCache* cache,
                                         scene::JpegCodec* codec, v1::Frame* frame,
                                         const std::function<bool(double)>* abandon, RenderGate::Pass* pass) {
  const auto t0 = std::chrono::steady_clock::now();
  cv::Mat rgb;
  // Live or not is a property of the machine's stream when the frame starts, not of how long
  // the render takes: stale when no message has arrived for stale_after_s.
  const std::int64_t now = NowUnixUs();
  const std::int64_t stale_us = static_cast<std::int64_t>(options_.stale_after_s * 1e6);
  const bool stale = !SensorsLive(now);
  scene::RenderOptions options = view.options;
  options.dome = options_.dome_sampling;
  const bool rendered = renderer_->Render(*state.frame, view.camera, options, &rgb, cache, abandon);
  if (pass != nullptr) pass->Leave();
  if (!rendered) return false;
  if (stale) DrawStaleMark(&rgb);
  const auto t1 = std::chrono::steady_clock::now();
  std::vector<std::uint8_t> bytes;
  // In as many slices as the render had threads: a lone viewer's encode would otherwise
  // leave all cores but one idle between its frames.
  if (auto s = codec->Encode(rgb, view.jpeg_quality, &bytes, tbb::this_task_arena::max_concurrency()); !s.ok()) return s;
  const auto t2 = std::chrono::steady_clock::now();
  const double render_ms = std::chrono::duration<double, std::milli>(t1 - t0).count();
  const double encode_ms = std::chrono::duration<double, std::milli>(t2 - t1).count();
  render_times_.Add(render_ms);
  encode_times_.Add(encode_ms);

  frame->set_jpeg(bytes.data(), bytes.size());
  frame->set_width(rgb.cols);
  frame->set_height(rgb.rows);
  frame->set_request_id(view.request_id);
  frame->set_sensor_state_sequence(state.sequence);
  frame->set_sensor_frame_sequence(state.sensors->sensor_frame_sequence);
  frame->set_capture_unix_us(state.capture_unix_us);
  frame->set_received_unix_us(state.sensors->received_unix_us);
  frame->set_render_us(static_cast<std::int64_t>(render_ms * 1000));
  frame->set_encode_us(static_cast<std::int64_t>(encode_ms * 1000));
  for (const auto& [name, value] : state.frame->joint_angles) (*frame->mutable_joint_positions())[name] = value;
  for (size_t c = 0; c < renderer_->rig().cameras.size(); ++c) {
    v1::CameraStatus* cs = frame->add_cameras();
    cs->set_camera_id(renderer_->rig().cameras[c].id);
    if (!state.camera_present[c]) {
      cs->set_state(v1::CAMERA_STATE_MISSING);
      continue;
    }
    cs->set_capture_unix_us(state.camera_capture_unix_us[c]);
    // A camera that fell silent while the others kept sending.
    const bool fresh = !stale && state.sensors->received_unix_us - state.sensors->cameras[c].received_unix_us <= stale_us;
    cs->set_state(fresh ? v1::CAMERA_STATE_FRESH : v1::CAMERA_STATE_STALE);
  }
  frame->set_stale(stale);
  *frame->mutable_view() = ViewGeometryToProto(view.camera, state.frame->swing_rad);
  return true;
}

v1::Stats Daemon::Stats() const {
  v1::Stats s;
  s.set_started_unix_us(started_unix_us_);
  s.set_version("0.1.0");
  s.set_window_s(10.0);
  FillTiming(pipeline_->decode_times().Summary(), s.mutable_decode());
  FillTiming(pipeline_->prepare_times().Summary(), s.mutable_occlusion());
  FillTiming(render_times_.Summary(), s.mutable_render());
  FillTiming(encode_times_.Summary(), s.mutable_encode());
  FillTiming(render_wait_times_.Summary(), s.mutable_render_wait());
  FillTiming(pipeline_->depth_mesh_times().Summary(), s.mutable_depth_mesh());
  s.set_depth_stream_count(static_cast<std::uint32_t>(depth_streams_.load()));
  s.set_machine_connected(ingest_->connected());
  s.set_ingest_fps(ingest_times_.Rate());
  s.set_prepare_fps(pipeline_->prepare_times().Rate());
  s.set_sensor_frames_received(ingest_->frames_received());
  s.set_sensor_frames_superseded(pipeline_->snapshots_superseded());
  const RejectionCounts rejections = ingest_->rejections();
  for (size_t r = 1; r < rejections.size(); ++r) {
    if (rejections[r] == 0) continue;
    v1::RejectionCount* rc = s.add_rejections();
    rc->set_reason(static_cast<v1::RejectReason>(r));
    rc->set_count(rejections[r]);
  }
  std::lock_guard<std::mutex> lock(viewers_mu_);
  s.set_viewer_count(static_cast<std::uint32_t>(viewers_.size()));
  for (const auto& [id, info] : viewers_) {
    v1::ViewerStats* v = s.add_viewers();
    v->set_viewer_id(id);
    v->set_peer(info.peer);
    v->set_connected_unix_us(info.connected_unix_us);
    v->set_width(info.width);
    v->set_height(info.height);
    v->set_request_id(info.request_id);
    v->set_fps(info.latency->Rate());
    FillTiming(info.latency->Summary(), v->mutable_latency());
    v->set_frames_sent(info.frames_sent);
    v->set_frames_skipped(info.frames_skipped);
    v->set_renders_abandoned(info.renders_abandoned);
  }
  return s;
}

absl::StatusOr<std::unique_ptr<Daemon>> Daemon::Start(const DaemonOptions& options) {
  if (options.renders_at_once < 1 || options.renders_at_once > kMaxRendersAtOnce) {
    return absl::InvalidArgumentError(absl::StrCat("renders_at_once must be 1 to ", kMaxRendersAtOnce, ", got ",
                                                   options.renders_at_once));
  }
  std::unique_ptr<Daemon> d(new Daemon());
  d->options_ = options;
  d->started_unix_us_ = NowUnixUs();
  d->render_gate_ = std::make_unique<RenderGate>(options.renders_at_once);
  auto rig = scene::ReadRig(options.rig_path);
  if (!rig.ok()) return rig.status();
  auto device = scene::EmbreeDevice::Create();
  if (!device.ok()) return device.status();
  d->device_ = *device;
  Log(LogLevel::kInfo, "daemon", {{"event", "loading rig"}, {"rig", options.rig_path.string()}});
  scene::RendererOptions renderer_options;
  renderer_options.dome_texture = options.dome_sampling == scene::DomeSampling::kTexture;
  auto renderer = scene::Renderer::Create(*rig, d->device_, renderer_options);
  if (!renderer.ok()) return renderer.status();
  d->renderer_ = *std::move(renderer);
  d->rig_proto_ = RigToProto(d->renderer_->rig(), d->renderer_->machine(), options.max_message_bytes, options.max_image_bytes);
  d->ingest_ = std::make_unique<SensorIngest>(d->renderer_->rig(), d->renderer_->machine(), options.max_image_bytes);
  d->pipeline_ = std::make_unique<Pipeline>(*d->renderer_, *d->ingest_, options.decode_scale, options.stale_after_s,
                                            d->device_);

  if (!options.record_path.empty()) {
    v1::RecordingHeader header;
    header.set_created_unix_us(NowUnixUs());
    *header.mutable_rig() = d->rig_proto_;
    header.set_writer("excaview-server 0.1.0");
    auto writer = RecordingWriter::Create(options.record_path, header);
    if (!writer.ok()) return writer.status();
    d->recorder_ = *std::move(writer);
  }

  d->ingest_service_ = std::make_unique<IngestService>(d.get());
  d->view_service_ = std::make_unique<ViewService>(d.get());
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(options.listen, grpc::InsecureServerCredentials(), &d->port_);
  builder.RegisterService(d->ingest_service_.get());
  builder.RegisterService(d->view_service_.get());
  builder.SetMaxReceiveMessageSize(static_cast<int>(std::min<std::int64_t>(options.max_message_bytes, INT32_MAX)));
  builder.SetMaxSendMessageSize(-1);
  d->server_ = builder.BuildAndStart();
  if (!d->server_ || d->port_ == 0) {
    return absl::UnavailableError(absl::StrCat("cannot listen on ", options.listen, " (address in use or not valid)"));
  }
  const size_t colon = options.listen.rfind(':');
  d->address_ = absl::StrCat(options.listen.substr(0, colon), ":", d->port_);
  d->pipeline_->Start();
  grpc::HealthCheckServiceInterface* health = d->server_->GetHealthCheckService();
  for (const char* service : {"", "excaview.v1.MachineIngest"}) health->SetServingStatus(service, true);
  d->health_thread_ = std::thread([daemon = d.get()] { daemon->WatchHealth(); });
  Log(LogLevel::kInfo, "daemon", {{"event", "listening"}, {"address", d->address_},
                                  {"cameras", std::to_string(d->renderer_->rig().cameras.size())}});
  return d;
}

bool Daemon::SensorsLive(std::int64_t now_unix_us) const {
  if (!ingest_->connected()) return false;
  const auto latest = ingest_->Latest();
  return latest != nullptr &&
         now_unix_us - latest->received_unix_us <= static_cast<std::int64_t>(options_.stale_after_s * 1e6);
}

void Daemon::WatchHealth() {
  // Data goes stale by time passing, with no event to hook: look ten times a second, well
  // inside the default 250 ms staleness limit.
  std::optional<bool> serving;
  std::unique_lock<std::mutex> lock(health_mu_);
  while (!stopping_) {
    const bool live = pipeline_->Latest() != nullptr && SensorsLive(NowUnixUs());
    if (live != serving) {
      if (serving) Log(LogLevel::kInfo, "daemon", {{"event", live ? "live data" : "no live data"}});
      serving = live;
      server_->GetHealthCheckService()->SetServingStatus(kOperatorViewService, live);
    }
    health_wake_.wait_for(lock, std::chrono::milliseconds(100), [this] { return stopping_.load(); });
  }
}

void Daemon::Shutdown(std::chrono::milliseconds grace) {
  if (stopping_.exchange(true)) return;
  Log(LogLevel::kInfo, "daemon", {{"event", "shutting down"}});
  {
    // Under the watcher's lock: it either has not checked stopping_ yet or is waiting.
    std::lock_guard<std::mutex> lock(health_mu_);
  }
  health_wake_.notify_all();
  if (health_thread_.joinable()) health_thread_.join();
  if (server_) {
    server_->GetHealthCheckService()->Shutdown();
    // Our loops see stopping_ within ~50 ms and end their streams; the deadline cancels the rest.
    server_->Shutdown(std::chrono::system_clock::now() + grace);
  }
  if (pipeline_) pipeline_->Stop();
  std::lock_guard<std::mutex> lock(record_mu_);
  if (recorder_) {
    if (auto s = recorder_->Close(); !s.ok()) Log(LogLevel::kError, "record", {{"error", std::string(s.message())}});
  }
}

Daemon::~Daemon() { Shutdown(); }

}  // namespace excaview::server
