#include "server/pipeline.h"

#include <algorithm>

#include <cstring>

#include <tbb/parallel_for.h>

#include "scene/image_io.h"
#include "server/log.h"

namespace excaview::server {

Pipeline::Pipeline(const scene::Renderer& renderer, SensorIngest& ingest, int decode_scale, double stale_after_s,
                   std::shared_ptr<scene::EmbreeDevice> device)
    : renderer_(renderer), decode_scale_(decode_scale), stale_us_(static_cast<std::int64_t>(stale_after_s * 1e6)),
      ingest_(ingest) {
  if (device && renderer.rig().rgbd) {
    auto updater = scene::DepthMeshUpdater::Create(device, renderer.machine(), *renderer.rig().rgbd);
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
  published_.notify_all();
  if (thread_.joinable()) thread_.join();
}

std::shared_ptr<const PreparedState> Pipeline::Latest() const {
  std::lock_guard<std::mutex> lock(mu_);
  return latest_;
}

std::shared_ptr<const PreparedState> Pipeline::WaitNewer(std::uint64_t seen, std::chrono::milliseconds timeout) const {
  std::unique_lock<std::mutex> lock(mu_);
  published_.wait_for(lock, timeout, [&] { return stop_.load() || (latest_ && latest_->sequence > seen); });
  if (latest_ && latest_->sequence > seen) return latest_;
  return nullptr;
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

    // Viewers' renders share the cores with this thread; in an arena of high priority the
    // worker threads take this state's decoding and preparation first, so that the sensor
    // rate holds however many viewers render.
    arena_.execute([&] { Process(snap, &sequence); });
  }
}

void Pipeline::Process(const std::shared_ptr<const SensorSnapshot>& snap, std::uint64_t* sequence) {
  const auto t0 = std::chrono::steady_clock::now();
  // Decode only cameras whose JPEG changed since the last state, in parallel.
  std::vector<int> todo;
  for (size_t c = 0; c < snap->cameras.size(); ++c) {
    if (snap->cameras[c].jpeg && snap->cameras[c].jpeg != decoded_from_[c]) todo.push_back(static_cast<int>(c));
  }
  std::vector<absl::Status> errors(todo.size());
  tbb::parallel_for(size_t{0}, todo.size(), [&](size_t k) {
    thread_local scene::JpegCodec codec;
    const int c = todo[k];
    const std::string& jpeg = *snap->cameras[c].jpeg;
    auto rgb = codec.Decode(reinterpret_cast<const std::uint8_t*>(jpeg.data()), jpeg.size(), decode_scale_);
    if (!rgb.ok()) {
      errors[k] = rgb.status();
      return;
    }
    images_[c] = *std::move(rgb);
    image_capture_[c] = snap->cameras[c].capture_unix_us;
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
  const auto t1 = std::chrono::steady_clock::now();
  if (!todo.empty()) decode_.Add(std::chrono::duration<double, std::milli>(t1 - t0).count());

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
    if (snap->rgbd.depth_mm && snap->rgbd.depth_mm != depth_from_) {
      depth_from_ = snap->rgbd.depth_mm;
      const auto d0 = std::chrono::steady_clock::now();
      if (auto s = UpdateDepthMesh(*snap); s.ok()) {
        ++depth_sequence_;
      } else {
        Log(LogLevel::kWarning, "pipeline", {{"rgbd", depth_->sensor().id}, {"error", std::string(s.message())}});
      }
      depth_mesh_.Add(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - d0).count());
    }
    // The machine's clock decides when the last good mesh is too old (the updater's rule).
    depth_mesh = depth_->Current(std::max(snap->joints_capture_unix_us, snap->rgbd.capture_unix_us));
  }

  // The mesh goes into the frame: viewers draw it in front of the dome's ground.
  const auto t2 = std::chrono::steady_clock::now();
  auto frame = renderer_.PrepareFrame(snap->joints, images_, usable, depth_mesh);
  if (!frame.ok()) {
    Log(LogLevel::kError, "pipeline", {{"error", std::string(frame.status().message())}});
    return;
  }
  prepare_.Add(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t2).count());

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
  {
    std::lock_guard<std::mutex> lock(mu_);
    latest_ = std::move(state);
  }
  published_.notify_all();
}

}  // namespace excaview::server
