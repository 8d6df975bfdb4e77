#include "server/pipeline.h"

#include <algorithm>
#include <cmath>
#include <cstring>

#include "scene/image_io.h"
#include "server/log.h"

namespace excaview::server {

JobThreads::JobThreads(int helpers) {
  for (int i = 0; i < helpers; ++i) threads_.emplace_back([this] { Loop(); });
}

JobThreads::~JobThreads() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  start_.notify_all();
  for (std::thread& t : threads_) t.join();
}

void JobThreads::Drain() {
  for (int k = next_.fetch_add(1); k < n_; k = next_.fetch_add(1)) (*job_)(k);
}

void JobThreads::Loop() {
  std::uint64_t seen = 0;
  while (true) {
    {
      std::unique_lock<std::mutex> lock(mu_);
      start_.wait(lock, [&] { return stop_ || batch_ != seen; });
      if (stop_) return;
      seen = batch_;
    }
    Drain();
    std::lock_guard<std::mutex> lock(mu_);
    if (--running_ == 0) done_.notify_one();
  }
}

void JobThreads::Run(int n, const std::function<void(int)>& job) {
  if (n <= 0) return;
  if (n == 1 || threads_.empty()) {
    for (int k = 0; k < n; ++k) job(k);
    return;
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    job_ = &job;
    n_ = n;
    next_.store(0);
    running_ = static_cast<int>(threads_.size());
    ++batch_;
  }
  start_.notify_all();
  Drain();
  std::unique_lock<std::mutex> lock(mu_);
  done_.wait(lock, [&] { return running_ == 0; });
  job_ = nullptr;
}

std::chrono::milliseconds FramePacingWait(std::optional<std::chrono::steady_clock::time_point> next,
                                          std::chrono::steady_clock::time_point now, double render_ms) {
  if (!next || render_ms <= 0) return std::chrono::milliseconds(0);
  const double due_ms = std::chrono::duration<double, std::milli>(*next - now).count();
  if (due_ms >= render_ms / 2) return std::chrono::milliseconds(0);
  // At most 50 ms: a render thread notices shutdown or a finished stream within about that.
  const double wait_ms = std::min(std::max(due_ms, 0.0) + render_ms / 4, 50.0);
  return std::chrono::milliseconds(static_cast<std::int64_t>(std::ceil(wait_ms)));
}

bool AbandonForNewerState(std::uint64_t rendering, std::uint64_t last_shown, std::uint64_t newest, double shaded_share) {
  return rendering == last_shown && newest > rendering && shaded_share < kAbandonBeforeShare;
}

Pipeline::Pipeline(const scene::Renderer& renderer, SensorIngest& ingest, int decode_scale, double stale_after_s,
                   std::shared_ptr<scene::EmbreeDevice> device)
    : renderer_(renderer), decode_scale_(decode_scale), stale_us_(static_cast<std::int64_t>(stale_after_s * 1e6)),
      ingest_(ingest), jobs_(std::max(1, static_cast<int>(std::thread::hardware_concurrency())) - 1) {
  if (device && renderer.rig().rgbd) {
    // Live views rasterise the mesh (so does a one-off render without a view cache, when the
    // frame has no BVH): the daemon never traces it, so it builds none.
    auto updater = scene::DepthMeshUpdater::Create(device, renderer.machine(), *renderer.rig().rgbd,
                                                   scene::DepthBvhUpdate::kNone);
    if (updater.ok()) {
      depth_ = *std::move(updater);
    } else {
      Log(LogLevel::kError, "pipeline", {{"rgbd", renderer.rig().rgbd->id}, {"error", std::string(updater.status().message())}});
    }
  }
  const auto& cameras = renderer.rig().cameras;
  for (const scene::RigCamera& cam : cameras) {
    // Until a camera sends its first image its part of the dome is black.
    images_.push_back(cv::Mat::zeros(cam.model.height(), cam.model.width(), CV_8UC3));
  }
  decoded_from_.resize(cameras.size());
  image_capture_.assign(cameras.size(), 0);
}

Pipeline::~Pipeline() { Stop(); }

void Pipeline::Start() {
  stop_ = false;
  thread_ = std::thread([this] { Run(); });
}

void Pipeline::Stop() {
  stop_ = true;
  ingest_.WakeAll();
  Wake();  // under the lock, as for an interrupt: a waiter cannot miss the flag
  if (thread_.joinable()) thread_.join();
}

std::shared_ptr<const PreparedState> Pipeline::Latest() const {
  std::lock_guard<std::mutex> lock(mu_);
  return latest_;
}

Pipeline::Outlook Pipeline::LatestAndNext() const {
  std::lock_guard<std::mutex> lock(mu_);
  Outlook out{latest_, std::nullopt};
  if (busy_ && state_ms_ > 0) {
    out.next = busy_since_ + std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                                 std::chrono::duration<double, std::milli>(state_ms_));
  }
  return out;
}

std::shared_ptr<const PreparedState> Pipeline::WaitNewer(std::uint64_t seen, std::chrono::milliseconds timeout,
                                                         const std::atomic<bool>* interrupt) const {
  std::unique_lock<std::mutex> lock(mu_);
  published_.wait_for(lock, timeout, [&] {
    return stop_.load() || (latest_ && latest_->sequence > seen) || (interrupt != nullptr && interrupt->load());
  });
  if (latest_ && latest_->sequence > seen) return latest_;
  return nullptr;
}

void Pipeline::Wake() const {
  // Under the lock: a waiter that has just found its flag clear is then inside wait_for.
  std::lock_guard<std::mutex> lock(mu_);
  published_.notify_all();
}

absl::Status Pipeline::UpdateDepthMesh(const SensorSnapshot& snap) {
  const scene::RgbdSensor& sensor = depth_->sensor();
  const int w = sensor.intrinsics.width, h = sensor.intrinsics.height;
  scene::RgbdFrame frame;
  frame.capture_us = snap.rgbd.capture_unix_us;
  // Ingest checked the byte count; the wire format is little-endian like this machine.
  frame.depth_mm.create(h, w, CV_16UC1);
  std::memcpy(frame.depth_mm.data, snap.rgbd.depth_mm->data(), static_cast<size_t>(w) * h * 2);
  if (snap.rgbd.colour_jpeg && !snap.rgbd.colour_jpeg->empty()) {
    auto rgb = depth_codec_.Decode(reinterpret_cast<const std::uint8_t*>(snap.rgbd.colour_jpeg->data()),
                                   snap.rgbd.colour_jpeg->size());
    if (!rgb.ok()) {
      ingest_.CountRejection(v1::REJECT_REASON_UNDECODABLE_IMAGE);
      return rgb.status();
    }
    frame.rgb = *std::move(rgb);
  } else {
    frame.rgb = cv::Mat(h, w, CV_8UC3, cv::Scalar(128, 128, 128));  // no colour: a neutral grey
  }
  return depth_->Update(frame, snap.joints, snap.joints_capture_unix_us);
}

void Pipeline::Run() {
  std::uint64_t seen_version = 0;
  std::uint64_t sequence = 0;
  while (!stop_) {
    std::shared_ptr<const SensorSnapshot> snap = ingest_.WaitNewer(seen_version, std::chrono::milliseconds(100));
    if (!snap) continue;
    if (seen_version != 0 && snap->version > seen_version + 1) superseded_ += snap->version - seen_version - 1;
    seen_version = snap->version;
    if (!snap->has_joints) continue;  // the arm's pose is needed before anything can be removed

    {
      std::lock_guard<std::mutex> lock(mu_);
      busy_ = true;
      busy_since_ = std::chrono::steady_clock::now();
    }
    // Viewers' renders share the cores with this thread; in an arena of high priority the
    // worker threads take this state's preparation first (the decoding runs on the
    // pipeline's own threads), so that the sensor rate holds however many viewers render.
    arena_.execute([&] { Process(snap, &sequence); });
    std::lock_guard<std::mutex> lock(mu_);
    busy_ = false;  // also when the snapshot made no state
  }
}

void Pipeline::Process(const std::shared_ptr<const SensorSnapshot>& snap, std::uint64_t* sequence) {
  const auto t0 = std::chrono::steady_clock::now();
  // Decode only cameras whose JPEG changed since the last state; the machine is posed (the
  // occlusion pass) and a new depth frame becomes its mesh at the same time, on the pipeline's
  // own threads: neither needs the images.
  std::vector<int> todo;
  for (size_t c = 0; c < snap->cameras.size(); ++c) {
    if (snap->cameras[c].jpeg && snap->cameras[c].jpeg != decoded_from_[c]) todo.push_back(static_cast<int>(c));
  }
  const bool new_depth = depth_ && snap->rgbd.depth_mm && snap->rgbd.depth_mm != depth_from_;
  if (new_depth) depth_from_ = snap->rgbd.depth_mm;
  std::vector<absl::Status> errors(todo.size());
  std::vector<std::chrono::steady_clock::time_point> decoded_at(todo.size());
  absl::Status depth_status;
  double depth_ms = 0, pose_ms = 0;
  absl::StatusOr<std::shared_ptr<scene::FrameState>> posed = absl::UnknownError("not posed");
  // Posing is job 0 and the depth frame job 1: one job among few, either would otherwise end
  // the batch alone. Jobs go out in order and the calling thread (in the pipeline's arena)
  // starts on them while the helpers are still waking, so job 0, with the occlusion pass's
  // parallel loop, is most often its own.
  const int first_camera = new_depth ? 2 : 1;
  jobs_.Run(first_camera + static_cast<int>(todo.size()), [&](int job) {
    if (job == 0) {
      const auto p0 = std::chrono::steady_clock::now();
      posed = renderer_.PoseFrame(snap->joints);
      pose_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - p0).count();
      return;
    }
    if (job < first_camera) {
      const auto d0 = std::chrono::steady_clock::now();
      depth_status = UpdateDepthMesh(*snap);
      depth_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - d0).count();
      return;
    }
    thread_local scene::JpegCodec codec;
    const int k = job - first_camera, c = todo[k];
    const std::string& jpeg = *snap->cameras[c].jpeg;
    auto rgb = codec.Decode(reinterpret_cast<const std::uint8_t*>(jpeg.data()), jpeg.size(), decode_scale_);
    if (rgb.ok()) {
      images_[c] = *std::move(rgb);
      image_capture_[c] = snap->cameras[c].capture_unix_us;
    } else {
      errors[k] = rgb.status();
    }
    decoded_at[k] = std::chrono::steady_clock::now();
  });
  for (size_t k = 0; k < todo.size(); ++k) {
    const int c = todo[k];
    decoded_from_[c] = snap->cameras[c].jpeg;  // a corrupt JPEG is not retried
    if (!errors[k].ok()) {
      ingest_.CountRejection(v1::REJECT_REASON_UNDECODABLE_IMAGE);
      Log(LogLevel::kWarning, "pipeline", {{"camera", renderer_.rig().cameras[c].id},
                                           {"error", std::string(errors[k].message())}});
    }
  }
  if (!todo.empty()) {
    // Until the last camera's image was done.
    const auto t1 = *std::max_element(decoded_at.begin(), decoded_at.end());
    decode_.Add(std::chrono::duration<double, std::milli>(t1 - t0).count());
  }
  if (new_depth) {
    if (depth_status.ok()) {
      ++depth_sequence_;
    } else {
      Log(LogLevel::kWarning, "pipeline", {{"rgbd", depth_->sensor().id}, {"error", std::string(depth_status.message())}});
    }
    depth_mesh_.Add(depth_ms);
  }

  // cv::Mat headers share pixels: the frame keeps these buffers alive after images_ moves
  // on to newer decodes (Decode allocates fresh ones).
  scene::CameraMask usable = 0;
  for (size_t c = 0; c < images_.size() && c < static_cast<size_t>(scene::kMaxCameras); ++c) {
    const bool live = snap->cameras[c].jpeg && decoded_from_[c] == snap->cameras[c].jpeg && image_capture_[c] != 0 &&
                      snap->received_unix_us - snap->cameras[c].received_unix_us <= stale_us_;
    if (live) usable |= static_cast<scene::CameraMask>(1u << c);
  }
  std::shared_ptr<const scene::DepthMeshFrame> depth_mesh;
  if (depth_) {
    // The machine's clock decides when the last good mesh is too old (the updater's rule).
    depth_mesh = depth_->Current(std::max(snap->joints_capture_unix_us, snap->rgbd.capture_unix_us));
  }

  // The mesh goes into the frame: viewers draw it in front of the dome's ground.
  if (!posed.ok()) {
    Log(LogLevel::kError, "pipeline", {{"error", std::string(posed.status().message())}});
    return;
  }
  auto frame = renderer_.FinishFrame(*std::move(posed), images_, usable, depth_mesh);
  if (!frame.ok()) {
    Log(LogLevel::kError, "pipeline", {{"error", std::string(frame.status().message())}});
    return;
  }
  prepare_.Add(pose_ms);

  auto state = std::make_shared<PreparedState>();
  state->depth_mesh = std::move(depth_mesh);
  state->depth_mesh_sequence = depth_sequence_;
  state->sequence = ++*sequence;
  state->frame = *std::move(frame);
  state->sensors = snap;
  state->capture_unix_us = snap->joints_capture_unix_us;
  for (size_t c = 0; c < images_.size(); ++c) {
    state->camera_present.push_back(decoded_from_[c] != nullptr && image_capture_[c] != 0);
    state->camera_capture_unix_us.push_back(image_capture_[c]);
    if (image_capture_[c] != 0) state->capture_unix_us = std::min(state->capture_unix_us, image_capture_[c]);
  }
  std::shared_ptr<const PreparedState> previous;  // freed after the lock: it can hold much memory
  {
    std::lock_guard<std::mutex> lock(mu_);
    previous = std::move(latest_);
    latest_ = std::move(state);
    latest_sequence_.store(latest_->sequence, std::memory_order_relaxed);
    busy_ = false;
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - busy_since_).count();
    state_ms_ = state_ms_ > 0 ? 0.9 * state_ms_ + 0.1 * ms : ms;
  }
  published_.notify_all();
}

}  // namespace excaview::server
