#include "server/replayer.h"

#include <algorithm>
#include <chrono>
#include <thread>

#include <grpcpp/grpcpp.h>

#include "absl/strings/str_cat.h"
#include "excaview/v1/excaview.grpc.pb.h"
#include "server/log.h"
#include "server/recording.h"

namespace excaview::server {

std::int64_t ReplayDueUnixUs(std::int64_t now_unix_us, std::int64_t late_us, std::int64_t last_unix_us) {
  return std::max(now_unix_us - late_us, last_unix_us + 1);
}

struct Replayer::Impl {
  std::unique_ptr<RecordingReader> reader;
  std::mutex mu;
  grpc::ClientContext* context = nullptr;  // of the live stream, for Stop()
};

absl::StatusOr<std::unique_ptr<Replayer>> Replayer::Start(const ReplayOptions& options) {
  if (!(options.speed > 0.0)) return absl::InvalidArgumentError(absl::StrCat("replay speed must be > 0, got ", options.speed));
  auto reader = RecordingReader::Open(options.recording);
  if (!reader.ok()) return reader.status();
  if ((*reader)->size() == 0) return absl::InvalidArgumentError(absl::StrCat(options.recording.string(), ": no frames"));
  std::unique_ptr<Replayer> r(new Replayer());
  r->options_ = options;
  r->impl_ = std::make_shared<Impl>();
  r->impl_->reader = *std::move(reader);
  r->thread_ = std::thread([p = r.get()] { p->Run(); });
  return r;
}

Replayer::~Replayer() { Stop(); }

void Replayer::Stop() {
  stop_ = true;
  {
    std::lock_guard<std::mutex> lock(impl_->mu);
    if (impl_->context) impl_->context->TryCancel();
  }
  if (thread_.joinable()) thread_.join();
}

absl::Status Replayer::status() const {
  std::lock_guard<std::mutex> lock(mu_);
  return status_;
}

void Replayer::Run() {
  using Clock = std::chrono::steady_clock;
  RecordingReader& reader = *impl_->reader;
  grpc::ChannelArguments args;
  args.SetMaxSendMessageSize(-1);
  args.SetMaxReceiveMessageSize(-1);
  // A restarted daemon is found again within a second.
  args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, 500);
  args.SetInt(GRPC_ARG_MIN_RECONNECT_BACKOFF_MS, 500);
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, 1000);
  auto channel = grpc::CreateCustomChannel(options_.target, grpc::InsecureChannelCredentials(), args);
  auto stub = v1::MachineIngest::NewStub(channel);

  // The recording's clock mapped onto now: shift = now - first received time, growing by
  // one recording length (plus one frame interval) per loop.
  const std::int64_t first = reader.index().front().received_unix_us();
  const std::int64_t last = reader.index().back().received_unix_us();
  const std::int64_t period = reader.size() > 1 ? (last - first) / static_cast<std::int64_t>(reader.size() - 1) : 66666;
  const std::int64_t length = last - first + period;
  std::uint64_t sequence = 0;

  while (!stop_) {
    // Each stream starts the recording over on a fresh timeline; its times come after
    // everything sent before because "now" has moved on.
    std::int64_t loop_offset = 0;
    grpc::ClientContext context;
    {
      std::lock_guard<std::mutex> lock(impl_->mu);
      impl_->context = &context;
    }
    auto stream = stub->StreamSensorFrames(&context);
    std::thread acks([&] {
      v1::SensorFrameAck ack;
      while (stream->Read(&ack)) {
        if (ack.result() == v1::ACK_RESULT_ACCEPTED) ++counters_.acks_accepted;
        else ++counters_.acks_rejected;
      }
    });
    const auto wall0 = Clock::now();
    std::int64_t last_due_unix = 0;
    bool failed = false;
    while (!stop_ && !failed) {
      for (size_t i = 0; i < reader.size() && !stop_; ++i) {
        auto rec = reader.Read(i);
        if (!rec.ok()) {
          std::lock_guard<std::mutex> lock(mu_);
          status_ = rec.status();
          failed = true;
          break;
        }
        const std::int64_t t_rec = rec->received_unix_us() - first + loop_offset;  // us since replay start
        const auto due = wall0 + std::chrono::microseconds(static_cast<std::int64_t>(t_rec / options_.speed));
        std::this_thread::sleep_until(due);
        const std::int64_t now_unix = std::chrono::duration_cast<std::chrono::microseconds>(
                                          std::chrono::system_clock::now().time_since_epoch()).count();
        const std::int64_t late_us = std::chrono::duration_cast<std::chrono::microseconds>(Clock::now() - due).count();
        last_due_unix = ReplayDueUnixUs(now_unix, late_us, last_due_unix);
        v1::SensorFrame frame = std::move(*rec->mutable_frame());
        const std::int64_t shift = last_due_unix - rec->received_unix_us();
        for (v1::CameraImage& image : *frame.mutable_images())
          if (image.capture_unix_us() != 0) image.set_capture_unix_us(image.capture_unix_us() + shift);
        if (frame.has_joints() && frame.joints().capture_unix_us() != 0)
          frame.mutable_joints()->set_capture_unix_us(frame.joints().capture_unix_us() + shift);
        for (v1::RgbdImage& rgbd : *frame.mutable_rgbd())
          if (rgbd.capture_unix_us() != 0) rgbd.set_capture_unix_us(rgbd.capture_unix_us() + shift);
        frame.set_sequence(++sequence);
        if (!stream->Write(frame)) {
          failed = true;
          break;
        }
        ++counters_.frames_sent;
      }
      if (failed || !options_.loop) break;
      loop_offset += length;
      ++counters_.loops;
    }
    stream->WritesDone();
    acks.join();  // the daemon ends its side after the last ack; Finish() must not race Read()
    const grpc::Status s = stream->Finish();
    {
      std::lock_guard<std::mutex> lock(impl_->mu);
      impl_->context = nullptr;
    }
    if (stop_ || (!failed && !options_.loop)) break;
    if (!s.ok()) {
      {
        std::lock_guard<std::mutex> lock(mu_);
        status_ = absl::UnavailableError(absl::StrCat("ingest stream to ", options_.target, ": ", s.error_message()));
      }
      Log(LogLevel::kWarning, "replay", {{"error", s.error_message()}, {"action", "reconnecting in 1 s"}});
      for (int k = 0; k < 20 && !stop_; ++k) std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  }
}

}  // namespace excaview::server
