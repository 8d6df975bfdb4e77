#include "tools/sim_record.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <system_error>
#include <thread>
#include <vector>

#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "scene/image_io.h"
#include "server/recording.h"
#include "server/rig_proto.h"
#include "sim/sim_rig.h"
#include "tools/progress.h"

namespace excaview::tools {
namespace {

namespace fs = std::filesystem;

constexpr char kWriter[] = "excaview-sim 0.1.0";
constexpr double kMaxDurationS = 3600.0;
constexpr double kMaxFps = 120.0;

absl::Status ValidateOptions(const SimRecordOptions& options) {
  if (!std::isfinite(options.start_s)) return absl::InvalidArgumentError("--start must be a finite time in seconds");
  if (!(options.duration_s > 0.0 && options.duration_s <= kMaxDurationS)) {
    return absl::InvalidArgumentError(
        absl::StrCat("--duration must be in (0, ", kMaxDurationS, "] seconds, got ", options.duration_s));
  }
  if (!(options.fps > 0.0 && options.fps <= kMaxFps)) {
    return absl::InvalidArgumentError(absl::StrCat("--fps must be in (0, ", kMaxFps, "], got ", options.fps));
  }
  if (options.jpeg_quality < 1 || options.jpeg_quality > 100) {
    return absl::InvalidArgumentError(absl::StrCat("--quality must be in 1..100, got ", options.jpeg_quality));
  }
  if (options.output.empty()) return absl::InvalidArgumentError("-o FILE is required");
  const fs::path folder = options.output.parent_path().empty() ? fs::path(".") : options.output.parent_path();
  std::error_code ec;
  if (!fs::is_directory(folder, ec)) {
    return absl::InvalidArgumentError(absl::StrCat("-o ", options.output.string(), ": folder ", folder.string(),
                                                   " does not exist"));
  }
  if (::access(folder.c_str(), W_OK) != 0) {
    return absl::InvalidArgumentError(absl::StrCat("-o ", options.output.string(), ": cannot write into ",
                                                   folder.string(), ": ", std::generic_category().message(errno)));
  }
  if (fs::is_directory(options.output, ec)) {
    return absl::InvalidArgumentError(absl::StrCat("-o ", options.output.string(), " is a folder, not a file"));
  }
  return absl::OkStatus();
}

int FrameCount(const SimRecordOptions& options) {
  // The tolerance keeps 0.4 s x 15 fps at 6 frames despite 0.4 * 15 = 6.000000000000001.
  return std::max(1, static_cast<int>(std::ceil(options.duration_s * options.fps - 1e-6)));
}

std::int64_t NowUnixUs() {
  return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// Removes the .partial file unless the recording was completed: a failed run leaves nothing
// behind, a killed one leaves only the .partial.
class PartialFile {
 public:
  explicit PartialFile(fs::path path) : path_(std::move(path)) {}
  ~PartialFile() {
    std::error_code ec;
    if (!kept_) fs::remove(path_, ec);
  }
  PartialFile(const PartialFile&) = delete;
  PartialFile& operator=(const PartialFile&) = delete;
  void Keep() { kept_ = true; }

 private:
  fs::path path_;
  bool kept_ = false;
};

// An exclusive flock on a file beside the recording, so that processes sharing the cache
// folder render each recording once. The kernel drops the lock when its holder dies, so a
// killed renderer never blocks the next one.
class RenderLock {
 public:
  static absl::StatusOr<std::unique_ptr<RenderLock>> Acquire(const fs::path& path, const std::string& program,
                                                             const std::atomic<bool>* cancel) {
    const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (fd < 0) {
      return absl::InvalidArgumentError(absl::StrCat("cannot create ", path.string(), " in the cache folder: ",
                                                     std::generic_category().message(errno)));
    }
    std::unique_ptr<RenderLock> lock(new RenderLock(fd));
    bool told = false;
    // Polled rather than blocking, so that a stop request is honoured while waiting.
    while (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
      if (errno != EWOULDBLOCK && errno != EINTR) {
        return absl::InternalError(absl::StrCat("cannot lock ", path.string(), ": ", std::generic_category().message(errno)));
      }
      if (cancel != nullptr && cancel->load()) return absl::CancelledError("stopped while waiting for the cache");
      if (!told) {
        std::fprintf(stderr, "%s: another process is rendering into the cache; waiting for it (%s)\n", program.c_str(),
                     path.c_str());
        told = true;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(250));
    }
    return lock;
  }
  ~RenderLock() { ::close(fd_); }  // closing releases the lock
  RenderLock(const RenderLock&) = delete;
  RenderLock& operator=(const RenderLock&) = delete;

 private:
  explicit RenderLock(int fd) : fd_(fd) {}
  int fd_;
};

}  // namespace

absl::StatusOr<LoadedSimulator> LoadSimulator(const fs::path& rig_path) {
  LoadedSimulator out;
  auto rig = scene::ReadRig(rig_path);
  if (!rig.ok()) return rig.status();
  out.rig = std::move(*rig);
  auto device = scene::EmbreeDevice::Create();
  if (!device.ok()) return device.status();
  out.device = std::move(*device);
  auto simulator = sim::Simulator::Create(out.rig, out.device);
  if (!simulator.ok()) return simulator.status();
  out.simulator = std::move(*simulator);
  return out;
}

absl::Status RecordSimulatedCycle(const SimRecordOptions& options, std::function<void(int done, int total)> progress) {
  if (auto s = ValidateOptions(options); !s.ok()) return s;
  const fs::path rig_path = options.rig.empty() ? sim::DefaultAssetsDir() / "sim_rig/rig.yaml" : options.rig;
  auto loaded = LoadSimulator(rig_path);
  if (!loaded.ok()) return loaded.status();
  const scene::Rig& rig = loaded->rig;
  const sim::Simulator& simulator = *loaded->simulator;
  const int total = FrameCount(options);

  // The recording's start is the epoch of every capture time: created + cycle time.
  const std::int64_t base_unix_us = NowUnixUs();
  v1::RecordingHeader header;
  header.set_created_unix_us(base_unix_us);
  *header.mutable_rig() = server::RigToProto(rig, simulator.machine());
  header.set_writer(kWriter);
  header.set_description(absl::StrCat(
      options.description, options.description.empty() ? "" : "; ",
      absl::StrFormat("simulated digging cycle, rig %s, cycle time %.3f s to %.3f s (%d frames at %g fps), "
                      "capture time = created + cycle time, JPEG quality %d",
                      rig_path.string(), options.start_s, options.start_s + (total - 1) / options.fps, total,
                      options.fps, options.jpeg_quality)));

  const fs::path partial = fs::path(options.output.string() + ".partial");
  PartialFile partial_guard(partial);  // before the writer, so that the file is closed first
  auto writer = server::RecordingWriter::Create(partial, std::move(header));
  // The folder was checked above; what fails here is still the user's output path.
  if (!writer.ok()) return absl::InvalidArgumentError(writer.status().message());

  const size_t cameras = rig.cameras.size();
  // TurboJPEG handles are not thread-safe: one codec per worker thread.
  tbb::enumerable_thread_specific<scene::JpegCodec> codecs;
  std::vector<std::vector<std::uint8_t>> jpegs(cameras);
  std::vector<absl::Status> encoded(cameras);
  if (progress) progress(0, total);
  for (int i = 0; i < total; ++i) {
    if (options.cancel != nullptr && options.cancel->load()) {
      return absl::CancelledError(absl::StrCat("recording of ", options.output.string(), " stopped after ", i, " of ",
                                               total, " frames"));
    }
    const double t = options.start_s + i / options.fps;
    const scene::JointAngles angles = sim::DiggingCycle::At(t);
    auto images = simulator.RenderCameras(angles, sim::MachineVisibility::kVisible);
    if (!images.ok()) return images.status();
    tbb::parallel_for(size_t{0}, cameras, [&](size_t c) {
      encoded[c] = codecs.local().Encode((*images)[c], options.jpeg_quality, &jpegs[c]);
    });

    const std::int64_t capture_unix_us = base_unix_us + std::llround(t * 1e6);
    v1::RecordedFrame recorded;
    recorded.set_received_unix_us(capture_unix_us);
    v1::SensorFrame* frame = recorded.mutable_frame();
    frame->set_sequence(static_cast<std::uint64_t>(i) + 1);
    for (size_t c = 0; c < cameras; ++c) {
      if (!encoded[c].ok()) {
        return absl::InternalError(absl::StrCat("frame ", i + 1, ", camera ", rig.cameras[c].id, ": ",
                                                encoded[c].message()));
      }
      v1::CameraImage* image = frame->add_images();
      image->set_camera_id(rig.cameras[c].id);
      image->set_capture_unix_us(capture_unix_us);
      image->set_jpeg(jpegs[c].data(), jpegs[c].size());
    }
    v1::JointState* joints = frame->mutable_joints();
    joints->set_capture_unix_us(capture_unix_us);
    for (const auto& [name, position] : angles) (*joints->mutable_positions())[name] = position;
    if (rig.rgbd) {
      // The arm's depth sensor, with its noise model, at the same instant (the simulated
      // sensor runs at the recording's rate).
      auto rgbd = simulator.RenderRgbd(*rig.rgbd, angles, sim::DepthNoiseModel(), capture_unix_us);
      if (!rgbd.ok()) return rgbd.status();
      std::vector<std::uint8_t> colour;
      if (auto s = codecs.local().Encode(rgbd->rgb, options.jpeg_quality, &colour); !s.ok()) return s;
      v1::RgbdImage* part = frame->add_rgbd();
      part->set_sensor_id(rig.rgbd->id);
      part->set_capture_unix_us(capture_unix_us);
      part->set_width(rgbd->depth_mm.cols);
      part->set_height(rgbd->depth_mm.rows);
      part->set_depth_mm(rgbd->depth_mm.data, rgbd->depth_mm.total() * rgbd->depth_mm.elemSize());
      part->set_colour_jpeg(colour.data(), colour.size());
    }
    if (auto s = (*writer)->Append(recorded); !s.ok()) return s;
    if (progress) progress(i + 1, total);
  }
  if (auto s = (*writer)->Close(); !s.ok()) return s;
  std::error_code ec;
  fs::rename(partial, options.output, ec);
  partial_guard.Keep();  // after a failed rename the .partial is the complete recording
  if (ec) {
    return absl::InternalError(absl::StrCat("cannot rename ", partial.string(), " to ", options.output.string(), ": ",
                                            ec.message(), " (the recording in ", partial.string(), " is complete)"));
  }
  return absl::OkStatus();
}

fs::path SimCacheDir(const fs::path& cache_dir) {
  if (!cache_dir.empty()) return cache_dir;
  if (const char* xdg = std::getenv("XDG_CACHE_HOME"); xdg && *xdg) return fs::path(xdg) / "excaview";
  if (const char* home = std::getenv("HOME"); home && *home) return fs::path(home) / ".cache" / "excaview";
  return fs::temp_directory_path() / "excaview-cache";
}

absl::StatusOr<fs::path> DefaultSimRecording(const fs::path& rig, const fs::path& cache_dir, const std::string& program,
                                             const std::atomic<bool>* cancel) {
  const fs::path dir = SimCacheDir(cache_dir);
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) return absl::InvalidArgumentError(absl::StrCat("cannot create cache folder ", dir.string(), ": ", ec.message()));
  // The name holds the rig file's name, the times and rate (the SimRecordOptions defaults)
  // and a version raised when the output changes. Not the rig's content: a rig edited in
  // place keeps its old recording until the file is deleted.
  const fs::path path = dir / absl::StrCat("sim-", rig.stem().string(), "-6s-15fps-v2.exvrec");
  if (fs::exists(path)) return path;
  auto lock = RenderLock::Acquire(fs::path(path.string() + ".lock"), program, cancel);
  if (!lock.ok()) return lock.status();
  if (fs::exists(path)) return path;  // rendered by the process we waited for
  std::fprintf(stderr, "%s: rendering the simulated digging cycle once into %s\n", program.c_str(), path.c_str());
  SimRecordOptions options;
  options.rig = rig;
  options.output = path;
  options.cancel = cancel;
  ProgressBar bar("simulating");
  if (auto s = RecordSimulatedCycle(options, [&](int done, int total) { bar.Update(done, total); }); !s.ok()) return s;
  bar.Finish();
  return path;
}

}  // namespace excaview::tools
