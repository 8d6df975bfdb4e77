// The daemon for real on a loopback port: a replayed simulated machine feeds it over the
// machine API, operator clients view over the operator API.
#include "server/daemon.h"

#include <cstdio>
#include <fstream>
#include <future>
#include <optional>
#include <thread>

#include <unistd.h>

#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "excaview/v1/excaview.grpc.pb.h"
#include "scene/image_io.h"
#include "server/log.h"
#include "server/recording.h"
#include "server/replayer.h"
#include "server/rig_proto.h"
#include "scene/depth_mesh.h"
#include "scene/rgbd_sensor.h"
#include "sim/simulator.h"

namespace excaview::server {
namespace {

using namespace std::chrono_literals;

const std::string kRig = std::string(EXCAVIEW_ASSETS_DIR) + "/sim_rig/rig_512.yaml";
constexpr int kFrames = 6;
constexpr double kStartS = 7.0, kFps = 15.0;

// Renders a short digging sequence of the 512 px rig into a recording, once per test process.
// ctest runs each test in its own process, two at a time, so the file name carries the pid: a
// shared name let one process read the file while another was rewriting it.
std::string MakeRecording() {
  static const std::string path = [] {
    const std::string p =
        ::testing::TempDir() + "/daemon_test_" + std::to_string(::getpid()) + ".exvrec";
    auto device = *scene::EmbreeDevice::Create();
    auto rig = *scene::ReadRig(kRig);
    auto sim = *sim::Simulator::Create(rig, device);
    v1::RecordingHeader header;
    *header.mutable_rig() = RigToProto(rig, sim->machine());
    auto writer = *RecordingWriter::Create(p, header);
    scene::JpegCodec codec;
    const std::int64_t t0 = NowUnixUs();
    for (int i = 0; i < kFrames; ++i) {
      const double t = kStartS + i / kFps;
      const scene::JointAngles angles = sim::DiggingCycle::At(t);
      const std::int64_t capture = t0 + static_cast<std::int64_t>((t - kStartS) * 1e6);
      auto images = *sim->RenderCameras(angles);
      v1::RecordedFrame rec;
      rec.set_received_unix_us(capture);
      v1::SensorFrame* f = rec.mutable_frame();
      f->set_sequence(i + 1);
      for (size_t c = 0; c < images.size(); ++c) {
        std::vector<std::uint8_t> jpeg;
        EXPECT_TRUE(codec.Encode(images[c], 92, &jpeg).ok());
        v1::CameraImage* im = f->add_images();
        im->set_camera_id(rig.cameras[c].id);
        im->set_capture_unix_us(capture);
        im->set_jpeg(jpeg.data(), jpeg.size());
      }
      f->mutable_joints()->set_capture_unix_us(capture);
      for (const auto& [name, value] : angles) (*f->mutable_joints()->mutable_positions())[name] = value;
      if (rig.rgbd) {
        auto rgbd = *sim->RenderRgbd(*rig.rgbd, angles, sim::DepthNoiseModel::Exact(), capture);
        v1::RgbdImage* part = f->add_rgbd();
        part->set_sensor_id(rig.rgbd->id);
        part->set_capture_unix_us(capture);
        part->set_width(rgbd.depth_mm.cols);
        part->set_height(rgbd.depth_mm.rows);
        part->set_depth_mm(rgbd.depth_mm.data, rgbd.depth_mm.total() * 2);
        std::vector<std::uint8_t> colour;
        EXPECT_TRUE(codec.Encode(rgbd.rgb, 90, &colour).ok());
        part->set_colour_jpeg(colour.data(), colour.size());
      }
      EXPECT_TRUE(writer->Append(rec).ok());
    }
    EXPECT_TRUE(writer->Close().ok());
    return p;
  }();
  struct RemoveAtExit {
    std::string path;
    ~RemoveAtExit() { std::remove(path.c_str()); }
  };
  static const RemoveAtExit remove_at_exit{path};
  return path;
}

std::shared_ptr<grpc::Channel> Connect(const std::string& address) {
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(-1);
  args.SetMaxSendMessageSize(-1);
  return grpc::CreateCustomChannel(address, grpc::InsecureChannelCredentials(), args);
}

cv::Mat DecodeFrame(const v1::Frame& f) {
  scene::JpegCodec codec;
  auto rgb = codec.Decode(reinterpret_cast<const std::uint8_t*>(f.jpeg().data()), f.jpeg().size());
  return rgb.ok() ? *rgb : cv::Mat();
}

// A viewer on its own thread, keeping its newest frames.
class Viewer {
 public:
  Viewer(const std::shared_ptr<grpc::Channel>& channel, const v1::ViewRequest& request)
      : stub_(v1::OperatorView::NewStub(channel)) {
    stream_ = stub_->StreamView(&context_);
    stream_->Write(request);
    thread_ = std::thread([this] {
      v1::Frame f;
      while (stream_->Read(&f)) {
        std::lock_guard<std::mutex> lock(mu_);
        frames_.push_back(f);
        if (frames_.size() > 8) frames_.erase(frames_.begin());
        ++count_;
      }
      status_ = stream_->Finish();
      done_ = true;
    });
  }
  ~Viewer() {
    context_.TryCancel();
    thread_.join();
  }
  int count() {
    std::lock_guard<std::mutex> lock(mu_);
    return count_;
  }
  std::vector<v1::Frame> frames() {
    std::lock_guard<std::mutex> lock(mu_);
    return frames_;
  }
  bool WaitFor(int n, std::chrono::milliseconds timeout) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    while (count() < n && !done_ && std::chrono::steady_clock::now() < end) std::this_thread::sleep_for(20ms);
    return count() >= n;
  }
  void Cancel() { context_.TryCancel(); }
  bool done() const { return done_; }
  grpc::Status status() const { return status_; }

 private:
  std::unique_ptr<v1::OperatorView::Stub> stub_;
  grpc::ClientContext context_;
  std::unique_ptr<grpc::ClientReaderWriter<v1::ViewRequest, v1::Frame>> stream_;
  std::thread thread_;
  std::mutex mu_;
  std::vector<v1::Frame> frames_;
  int count_ = 0;
  std::atomic<bool> done_{false};
  grpc::Status status_;
};

// The standard health service's answer for `service`: 1 SERVING, 2 NOT_SERVING, or minus the
// call's gRPC status code when it failed (NOT_FOUND for an unknown name).
int HealthStatus(const std::shared_ptr<grpc::Channel>& channel, const std::string& service) {
  grpc::GenericStub stub(channel);
  // grpc.health.v1.HealthCheckRequest{service} is field 1, a string; the reply's status is
  // field 1, a varint.
  std::string request_bytes;
  if (!service.empty()) {
    request_bytes.push_back('\x0a');
    request_bytes.push_back(static_cast<char>(service.size()));
    request_bytes += service;
  }
  grpc::ClientContext context;
  grpc::Slice slice(request_bytes);
  grpc::ByteBuffer request(&slice, 1), reply;
  std::promise<grpc::Status> done;
  stub.UnaryCall(&context, "/grpc.health.v1.Health/Check", grpc::StubOptions(), &request, &reply,
                 [&](grpc::Status s) { done.set_value(s); });
  const grpc::Status status = done.get_future().get();
  if (!status.ok()) return -static_cast<int>(status.error_code());
  std::vector<grpc::Slice> slices;
  if (!reply.Dump(&slices).ok()) return -static_cast<int>(grpc::StatusCode::INTERNAL);
  std::string bytes;
  for (const auto& s : slices) bytes.append(reinterpret_cast<const char*>(s.begin()), s.size());
  return bytes.size() == 2 && bytes[0] == '\x08' ? bytes[1] : -static_cast<int>(grpc::StatusCode::INTERNAL);
}

// Polls until the health entry reads `want` (a guard against a hang, not a timing check).
bool WaitForHealth(const std::shared_ptr<grpc::Channel>& channel, const std::string& service, int want) {
  for (int i = 0; i < 600; ++i) {
    if (HealthStatus(channel, service) == want) return true;
    std::this_thread::sleep_for(50ms);
  }
  return false;
}

v1::ViewRequest Preset(v1::ViewPreset preset, int w = 320, int h = 180) {
  v1::ViewRequest r;
  r.set_preset(preset);
  r.set_width(w);
  r.set_height(h);
  r.set_request_id(static_cast<std::uint64_t>(preset) + 100);
  return r;
}

class DaemonTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    SetLogQuiet(true);
    DaemonOptions options;
    options.listen = "127.0.0.1:0";
    options.rig_path = kRig;
    options.max_viewers = 4;
    options.max_image_bytes = 1 << 20;
    options.max_message_bytes = 8 << 20;
    options.view_limits.max_width = 1920;
    options.view_limits.max_height = 1080;
    auto daemon = Daemon::Start(options);
    ASSERT_TRUE(daemon.ok()) << daemon.status();
    daemon_ = std::move(*daemon);
  }
  static void TearDownTestSuite() { daemon_.reset(); }

  void StartReplay() {
    ReplayOptions replay;
    replay.recording = MakeRecording();
    replay.target = daemon_->address();
    auto r = Replayer::Start(replay);
    ASSERT_TRUE(r.ok()) << r.status();
    replayer_ = std::move(*r);
  }

  static inline std::unique_ptr<Daemon> daemon_;
  std::unique_ptr<Replayer> replayer_;
};

TEST_F(DaemonTest, TwoViewersGetDifferentFramesThatMatchTheOfflineRenderer) {
  StartReplay();
  auto channel = Connect(daemon_->address());
  Viewer top(channel, Preset(v1::VIEW_PRESET_BIRDSEYE));
  Viewer rear(channel, Preset(v1::VIEW_PRESET_REAR));
  ASSERT_TRUE(top.WaitFor(4, 60s));
  ASSERT_TRUE(rear.WaitFor(4, 60s));

  const v1::Frame a = top.frames().back(), b = rear.frames().back();
  EXPECT_EQ(a.request_id(), 101u);
  EXPECT_EQ(b.request_id(), 102u);
  const cv::Mat ra = DecodeFrame(a), rb = DecodeFrame(b);
  ASSERT_FALSE(ra.empty());
  ASSERT_FALSE(rb.empty());
  EXPECT_EQ(ra.cols, 320);
  EXPECT_EQ(ra.rows, 180);
  EXPECT_GT(cv::norm(ra, rb, cv::NORM_L1) / ra.total(), 20.0) << "two views should not look alike";
  EXPECT_FALSE(a.stale());
  ASSERT_EQ(a.cameras_size(), 4);
  for (const v1::CameraStatus& c : a.cameras()) EXPECT_EQ(c.state(), v1::CAMERA_STATE_FRESH) << c.camera_id();
  // Sequences never skip within a stream.
  auto frames = top.frames();
  for (size_t i = 1; i < frames.size(); ++i) EXPECT_EQ(frames[i].sequence(), frames[i - 1].sequence() + 1);
  // Each frame waited its turn (renders_at_once), and the wait is reported beside the render.
  const v1::Stats stats = daemon_->Stats();
  EXPECT_GT(stats.render_wait().count(), 0u);
  EXPECT_GT(stats.render().count(), 0u);

  // The same frame offline: the replay's sensor frame k is recording frame (k - 1) mod N.
  auto reader = *RecordingReader::Open(MakeRecording());
  for (const auto& [f, preset] : {std::pair{a, "birdseye"}, std::pair{b, "rear"}}) {
    auto rec = *reader->Read((f.sensor_frame_sequence() - 1) % kFrames);
    scene::JpegCodec codec;
    std::vector<cv::Mat> images;
    for (const v1::CameraImage& im : rec.frame().images()) {
      images.push_back(*codec.Decode(reinterpret_cast<const std::uint8_t*>(im.jpeg().data()), im.jpeg().size()));
    }
    scene::JointAngles angles(rec.frame().joints().positions().begin(), rec.frame().joints().positions().end());
    for (const auto& [name, value] : f.joint_positions()) EXPECT_NEAR(angles[name], value, 1e-9) << name;
    auto state = daemon_->renderer().PrepareFrame(angles, images);
    ASSERT_TRUE(state.ok());
    auto view = scene::ViewPreset(preset, 320, 180, 0.02);
    cv::Mat offline;
    daemon_->renderer().Render(**state, *view, {}, &offline);
    const cv::Mat live = DecodeFrame(f);
    cv::Mat diff;
    cv::absdiff(live, offline, diff);
    // JPEG at quality 85 on top of the same render.
    EXPECT_LT(cv::mean(diff.reshape(1))[0], 4.0) << "frame " << f.sensor_frame_sequence();
  }
  replayer_->Stop();
}

// max_fps is an upper bound on a viewer's frames, also for a client that changes its view
// after every frame (each change is new work for the daemon). The frames' send times are the
// daemon's own clock: whatever the machine's speed, two frames of a capped view are at least
// 1 / max_fps apart, and without the cap a small view's frames come far faster.
TEST_F(DaemonTest, MaxFpsCapsAViewerThatKeepsSteering) {
  StartReplay();
  auto stub = v1::OperatorView::NewStub(Connect(daemon_->address()));
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + 60s);  // a hang guard
  auto stream = stub->StreamView(&context);
  constexpr double kCap = 20.0;
  v1::ViewRequest request = Preset(v1::VIEW_PRESET_REAR);
  request.set_max_fps(kCap);
  ASSERT_TRUE(stream->Write(request));
  std::vector<std::int64_t> sent;
  v1::Frame frame;
  while (sent.size() < 12 && stream->Read(&frame)) {
    sent.push_back(frame.sent_unix_us());
    // Another view at once: rear and left in turn.
    request.set_preset(sent.size() % 2 ? v1::VIEW_PRESET_LEFT : v1::VIEW_PRESET_REAR);
    request.set_request_id(request.request_id() + 1);
    if (!stream->Write(request)) break;
  }
  context.TryCancel();
  stream->Finish();
  ASSERT_EQ(sent.size(), 12u);
  const std::int64_t min_gap_us = static_cast<std::int64_t>(1e6 / kCap) - 1000;  // 1 ms for the clocks
  for (size_t k = 1; k < sent.size(); ++k) EXPECT_GE(sent[k] - sent[k - 1], min_gap_us) << "frames " << k << " and " << k + 1;
  replayer_->Stop();
}

TEST_F(DaemonTest, HealthSaysServingAndReflectionListsTheServices) {
  auto channel = Connect(daemon_->address());
  grpc::GenericStub stub(channel);
  EXPECT_EQ(HealthStatus(channel, ""), 1);  // SERVING
  // ServerReflectionRequest{list_services: ""} (field 7) over the bidirectional call.
  {
    grpc::ClientContext context;
    grpc::CompletionQueue cq;
    auto call = stub.PrepareCall(&context, "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo", &cq);
    void* tag;
    bool ok;
    call->StartCall(reinterpret_cast<void*>(1));
    ASSERT_TRUE(cq.Next(&tag, &ok) && ok);
    const std::string req("\x3a\x00", 2);
    grpc::Slice slice(req);
    grpc::ByteBuffer request(&slice, 1), reply;
    call->Write(request, reinterpret_cast<void*>(2));
    ASSERT_TRUE(cq.Next(&tag, &ok) && ok);
    call->Read(&reply, reinterpret_cast<void*>(3));
    ASSERT_TRUE(cq.Next(&tag, &ok) && ok);
    std::vector<grpc::Slice> slices;
    ASSERT_TRUE(reply.Dump(&slices).ok());
    std::string bytes;
    for (const auto& s : slices) bytes.append(reinterpret_cast<const char*>(s.begin()), s.size());
    EXPECT_NE(bytes.find("excaview.v1.OperatorView"), std::string::npos);
    EXPECT_NE(bytes.find("excaview.v1.MachineIngest"), std::string::npos);
    EXPECT_NE(bytes.find("grpc.health.v1.Health"), std::string::npos);
    context.TryCancel();
    grpc::Status finished;
    call->Finish(&finished, reinterpret_cast<void*>(4));
    while (cq.Next(&tag, &ok) && tag != reinterpret_cast<void*>(4)) {
    }
    cq.Shutdown();
    while (cq.Next(&tag, &ok)) {
    }
  }
}

TEST_F(DaemonTest, OperatorViewIsServingOnlyWhileSensorDataIsLive) {
  auto channel = Connect(daemon_->address());
  constexpr int kServing = 1, kNotServing = 2;
  // No machine feeds the daemon here (an earlier test's replay in the same process has stopped,
  // or stops being live within the staleness limit).
  ASSERT_TRUE(WaitForHealth(channel, "excaview.v1.OperatorView", kNotServing));
  EXPECT_EQ(HealthStatus(channel, "excaview.v1.MachineIngest"), kServing);
  EXPECT_EQ(HealthStatus(channel, "no.such.Service"), -static_cast<int>(grpc::StatusCode::NOT_FOUND));
  StartReplay();
  EXPECT_TRUE(WaitForHealth(channel, "excaview.v1.OperatorView", kServing));
  EXPECT_EQ(HealthStatus(channel, ""), kServing);
  // The machine goes away: the data goes stale after the staleness limit (250 ms).
  replayer_->Stop();
  EXPECT_TRUE(WaitForHealth(channel, "excaview.v1.OperatorView", kNotServing));
  EXPECT_EQ(HealthStatus(channel, ""), kServing);
}

TEST_F(DaemonTest, ANewIngestStreamReplacesTheOldOne) {
  auto channel = Connect(daemon_->address());
  auto ingest = v1::MachineIngest::NewStub(channel);
  auto reader = *RecordingReader::Open(MakeRecording());
  auto frame = [&](std::uint64_t seq) {
    v1::SensorFrame f = reader->Read(0)->frame();
    const std::int64_t now = NowUnixUs();
    for (auto& im : *f.mutable_images()) im.set_capture_unix_us(now);
    f.mutable_joints()->set_capture_unix_us(now);
    f.clear_rgbd();
    f.set_sequence(seq);
    return f;
  };
  grpc::ClientContext old_context;
  // A daemon that kept the old stream open would leave its Read below waiting: end the wait.
  old_context.set_deadline(std::chrono::system_clock::now() + 60s);
  auto old_stream = ingest->StreamSensorFrames(&old_context);
  v1::SensorFrameAck ack;
  ASSERT_TRUE(old_stream->Write(frame(1)));
  ASSERT_TRUE(old_stream->Read(&ack));
  EXPECT_EQ(ack.result(), v1::ACK_RESULT_ACCEPTED);

  grpc::ClientContext new_context;
  auto new_stream = ingest->StreamSensorFrames(&new_context);
  ASSERT_TRUE(new_stream->Write(frame(2)));
  ASSERT_TRUE(new_stream->Read(&ack));
  EXPECT_EQ(ack.result(), v1::ACK_RESULT_ACCEPTED);
  // The old stream has ended: reads fail and its status says the daemon cancelled it.
  EXPECT_FALSE(old_stream->Read(&ack));
  old_stream->WritesDone();
  const grpc::Status old_status = old_stream->Finish();
  EXPECT_EQ(old_status.error_code(), grpc::StatusCode::CANCELLED) << old_status.error_message();
  // The new one carries on.
  ASSERT_TRUE(new_stream->Write(frame(3)));
  ASSERT_TRUE(new_stream->Read(&ack));
  EXPECT_EQ(ack.result(), v1::ACK_RESULT_ACCEPTED);
  new_stream->WritesDone();
  EXPECT_TRUE(new_stream->Finish().ok());
}

TEST_F(DaemonTest, BadViewRequestsAreClearErrors) {
  auto channel = Connect(daemon_->address());
  auto stub = v1::OperatorView::NewStub(channel);
  auto snapshot = [&](const v1::ViewRequest& r) {
    grpc::ClientContext context;
    v1::Frame f;
    return stub->Snapshot(&context, r, &f);
  };
  v1::ViewRequest big = Preset(v1::VIEW_PRESET_REAR, 4000, 3000);
  EXPECT_EQ(snapshot(big).error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  v1::ViewRequest range = Preset(v1::VIEW_PRESET_REAR);
  range.mutable_depth_layers()->set_height_range_m(-1.0);
  EXPECT_EQ(snapshot(range).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  v1::ViewRequest toggle = Preset(v1::VIEW_PRESET_REAR);
  toggle.mutable_depth_layers()->set_wireframe(static_cast<v1::Toggle>(7));
  const grpc::Status bad_toggle = snapshot(toggle);
  EXPECT_EQ(bad_toggle.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(bad_toggle.error_message().find("depth_layers.wireframe"), std::string::npos) << bad_toggle.error_message();
  v1::ViewRequest fov = Preset(v1::VIEW_PRESET_REAR);
  fov.set_horizontal_fov_deg(200);
  const grpc::Status s = snapshot(fov);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(s.error_message().find("horizontal_fov_deg"), std::string::npos) << s.error_message();
  v1::ViewRequest neg;
  neg.set_width(-5);
  EXPECT_EQ(snapshot(neg).error_code(), grpc::StatusCode::INVALID_ARGUMENT);

  // A bad request on a live stream ends that stream with the error.
  v1::ViewRequest bad_quality = Preset(v1::VIEW_PRESET_LEFT);
  bad_quality.set_jpeg_quality(101);
  Viewer v(channel, bad_quality);
  for (int i = 0; i < 200 && !v.done(); ++i) std::this_thread::sleep_for(20ms);
  ASSERT_TRUE(v.done());
  EXPECT_EQ(v.status().error_code(), grpc::StatusCode::INVALID_ARGUMENT);
}

TEST_F(DaemonTest, ViewersBeyondTheLimitAreRefused) {
  auto channel = Connect(daemon_->address());
  std::vector<std::unique_ptr<Viewer>> viewers;
  for (int i = 0; i < 4; ++i) viewers.push_back(std::make_unique<Viewer>(channel, Preset(v1::VIEW_PRESET_REAR)));
  // The waits (up to 60 s each) only guard against a hang: a loaded machine takes its time.
  for (int i = 0; i < 3000 && daemon_->Stats().viewer_count() < 4; ++i) std::this_thread::sleep_for(20ms);
  ASSERT_EQ(daemon_->Stats().viewer_count(), 4u);
  Viewer extra(channel, Preset(v1::VIEW_PRESET_LEFT));
  for (int i = 0; i < 3000 && !extra.done(); ++i) std::this_thread::sleep_for(20ms);
  ASSERT_TRUE(extra.done());
  EXPECT_EQ(extra.status().error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
  EXPECT_NE(extra.status().error_message().find("at most 4 viewers"), std::string::npos);
  for (auto& v : viewers) EXPECT_FALSE(v->done());
  viewers.clear();
  for (int i = 0; i < 3000 && daemon_->Stats().viewer_count() > 0; ++i) std::this_thread::sleep_for(20ms);
  EXPECT_EQ(daemon_->Stats().viewer_count(), 0u);
}

TEST_F(DaemonTest, EmptySnapshotRequestGetsTheDefaultView) {
  // Earlier tests may have left a state behind: wait for ones from this replay.
  const auto before = daemon_->pipeline().Latest();
  const std::uint64_t seen = before ? before->sequence : 0;
  StartReplay();
  auto stub = v1::OperatorView::NewStub(Connect(daemon_->address()));
  for (int i = 0; i < 1500; ++i) {
    const auto now = daemon_->pipeline().Latest();
    if (now && now->sequence > seen + 1) break;
    std::this_thread::sleep_for(20ms);
  }
  grpc::ClientContext context;
  v1::Frame f;
  const grpc::Status s = stub->Snapshot(&context, v1::ViewRequest(), &f);
  ASSERT_TRUE(s.ok()) << s.error_message();
  EXPECT_EQ(f.width(), 1280);
  EXPECT_EQ(f.height(), 720);
  EXPECT_EQ(f.view().projection(), v1::PROJECTION_ORTHOGRAPHIC);
  EXPECT_DOUBLE_EQ(f.view().metres_per_pixel(), 0.02);
  EXPECT_EQ(DecodeFrame(f).cols, 1280);
  EXPECT_FALSE(f.stale());

  // The machine falls silent: the last state is still served, flagged and visibly marked.
  replayer_->Stop();
  std::this_thread::sleep_for(400ms);
  grpc::ClientContext again;
  v1::Frame old;
  ASSERT_TRUE(stub->Snapshot(&again, v1::ViewRequest(), &old).ok());
  EXPECT_TRUE(old.stale());
  const cv::Mat marked = DecodeFrame(old);
  const cv::Vec3b mark = marked.at<cv::Vec3b>(8, 8);  // RGB: the red STALE box
  EXPECT_GT(mark[0], 150);
  EXPECT_LT(mark[1], 80);
}

// The machine side: every kind of bad part is rejected with its reason in the ack and counted,
// the good parts of the same stream are used, and a viewer keeps getting new states.
TEST_F(DaemonTest, BadSensorInputIsRejectedWithAReasonAndViewersCarryOn) {
  auto channel = Connect(daemon_->address());
  auto ingest = v1::MachineIngest::NewStub(channel);
  {
    grpc::ClientContext context;
    v1::Rig rig;
    ASSERT_TRUE(ingest->GetRig(&context, v1::GetRigRequest(), &rig).ok());
    ASSERT_EQ(rig.cameras_size(), 4);
    EXPECT_EQ(rig.cameras(0).width(), 512);
    EXPECT_EQ(rig.swing_joint(), "swing_joint");
  }
  auto reader = *RecordingReader::Open(MakeRecording());
  Viewer viewer(channel, Preset(v1::VIEW_PRESET_REAR));

  grpc::ClientContext context;
  auto stream = ingest->StreamSensorFrames(&context);
  std::int64_t now = NowUnixUs();
  std::uint64_t seq = 0;
  auto good = [&](size_t i) {
    v1::SensorFrame f = reader->Read(i % kFrames)->frame();
    f.clear_rgbd();  // cameras and joints are what this test is about
    now += 66666;
    for (auto& im : *f.mutable_images()) im.set_capture_unix_us(now);
    f.mutable_joints()->set_capture_unix_us(now);
    f.set_sequence(++seq);
    return f;
  };
  auto send = [&](const v1::SensorFrame& f) {
    EXPECT_TRUE(stream->Write(f));
    v1::SensorFrameAck ack;
    EXPECT_TRUE(stream->Read(&ack));
    EXPECT_EQ(ack.sequence(), f.sequence());
    return ack;
  };
  auto reason_of = [](const v1::SensorFrameAck& ack) {
    return ack.rejections_size() ? ack.rejections(0).reason() : v1::REJECT_REASON_UNSPECIFIED;
  };
  EXPECT_EQ(send(good(0)).result(), v1::ACK_RESULT_ACCEPTED);
  const int before = viewer.count();

  v1::SensorFrame f = good(1);
  f.mutable_images(0)->set_jpeg("definitely not a jpeg");
  v1::SensorFrameAck ack = send(f);
  EXPECT_EQ(ack.result(), v1::ACK_RESULT_PARTIALLY_ACCEPTED);
  EXPECT_EQ(reason_of(ack), v1::REJECT_REASON_UNDECODABLE_IMAGE);
  EXPECT_EQ(ack.rejections(0).id(), "front");

  f = good(2);
  {
    std::vector<std::uint8_t> small;
    scene::JpegCodec codec;
    ASSERT_TRUE(codec.Encode(cv::Mat(64, 64, CV_8UC3, cv::Scalar(1, 2, 3)), 80, &small).ok());
    f.mutable_images(1)->set_jpeg(small.data(), small.size());
  }
  ack = send(f);
  EXPECT_EQ(reason_of(ack), v1::REJECT_REASON_SIZE_MISMATCH);
  EXPECT_NE(ack.rejections(0).message().find("64x64"), std::string::npos) << ack.rejections(0).message();

  f = good(3);
  f.mutable_images(2)->set_camera_id("roof");
  EXPECT_EQ(reason_of(send(f)), v1::REJECT_REASON_UNKNOWN_CAMERA);

  f = good(4);
  (*f.mutable_joints()->mutable_positions())["boom_joint"] = std::nan("");
  ack = send(f);
  EXPECT_EQ(reason_of(ack), v1::REJECT_REASON_JOINT_NOT_FINITE);
  EXPECT_EQ(ack.result(), v1::ACK_RESULT_PARTIALLY_ACCEPTED);  // the images still count

  f = good(5);
  (*f.mutable_joints()->mutable_positions())["arm_joint"] = 40.0;
  EXPECT_EQ(reason_of(send(f)), v1::REJECT_REASON_JOINT_OUT_OF_LIMITS);

  f = good(0);
  f.mutable_joints()->mutable_positions()->erase("bucket_joint");
  EXPECT_EQ(reason_of(send(f)), v1::REJECT_REASON_MISSING_JOINT);

  f = good(1);
  for (auto& im : *f.mutable_images()) im.set_capture_unix_us(now - 10'000'000);
  f.mutable_joints()->set_capture_unix_us(now - 10'000'000);
  ack = send(f);
  EXPECT_EQ(ack.result(), v1::ACK_RESULT_REJECTED);
  EXPECT_EQ(reason_of(ack), v1::REJECT_REASON_TIMESTAMP_BACKWARDS);

  f = good(2);
  f.mutable_images(3)->set_jpeg(std::string(2 << 20, 'x'));
  EXPECT_EQ(reason_of(send(f)), v1::REJECT_REASON_OVERSIZE);

  // Good frames keep flowing to the viewer.
  for (int i = 0; i < 6; ++i) {
    EXPECT_EQ(send(good(i)).result(), v1::ACK_RESULT_ACCEPTED);
    std::this_thread::sleep_for(60ms);
  }
  EXPECT_TRUE(viewer.WaitFor(before + 3, 30s));

  v1::Stats stats;
  {
    grpc::ClientContext sc;
    ASSERT_TRUE(v1::OperatorView::NewStub(channel)->GetStats(&sc, v1::GetStatsRequest(), &stats).ok());
  }
  std::map<v1::RejectReason, std::uint64_t> counts;
  for (const auto& rc : stats.rejections()) counts[rc.reason()] = rc.count();
  for (auto reason : {v1::REJECT_REASON_UNDECODABLE_IMAGE, v1::REJECT_REASON_SIZE_MISMATCH, v1::REJECT_REASON_UNKNOWN_CAMERA,
                      v1::REJECT_REASON_JOINT_NOT_FINITE, v1::REJECT_REASON_JOINT_OUT_OF_LIMITS,
                      v1::REJECT_REASON_MISSING_JOINT, v1::REJECT_REASON_TIMESTAMP_BACKWARDS, v1::REJECT_REASON_OVERSIZE}) {
    EXPECT_GE(counts[reason], 1u) << v1::RejectReason_Name(reason);
  }
  EXPECT_GE(stats.viewer_count(), 1u);

  // A message above the transport limit ends the stream with RESOURCE_EXHAUSTED.
  f = good(3);
  f.mutable_images(0)->set_jpeg(std::string(9 << 20, 'y'));
  stream->Write(f);
  stream->WritesDone();
  v1::SensorFrameAck drain;
  while (stream->Read(&drain)) {
  }
  EXPECT_EQ(stream->Finish().error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED);
}

// A viewer that never reads holds one frame in flight at most: the daemon's memory stays flat
// while another viewer keeps its rate.
// A camera that falls silent while the others keep sending is reported stale and left out of
// the picture: its last image is not painted on as if it were live.
TEST_F(DaemonTest, ASilentCameraIsReportedStaleAndRenderedFromTheOthers) {
  auto channel = Connect(daemon_->address());
  auto ingest = v1::MachineIngest::NewStub(channel);
  auto reader = *RecordingReader::Open(MakeRecording());
  Viewer viewer(channel, Preset(v1::VIEW_PRESET_FRONT_HIGH));
  grpc::ClientContext context;
  auto stream = ingest->StreamSensorFrames(&context);
  std::int64_t now = NowUnixUs();
  std::uint64_t seq = 0;
  // The front camera's last image is plain magenta: wherever it were still painted, it shows.
  std::vector<std::uint8_t> magenta;
  scene::JpegCodec codec;
  ASSERT_TRUE(codec.Encode(cv::Mat(512, 512, CV_8UC3, cv::Scalar(255, 0, 255)), 90, &magenta).ok());
  auto send = [&](size_t i, bool with_front) {
    v1::SensorFrame f = reader->Read(i % kFrames)->frame();
    f.clear_rgbd();
    now = std::max(now + 1000, NowUnixUs());
    if (with_front) f.mutable_images(0)->set_jpeg(magenta.data(), magenta.size());
    if (!with_front) f.mutable_images()->erase(f.mutable_images()->begin());  // rig order: front first
    for (auto& im : *f.mutable_images()) im.set_capture_unix_us(now);
    f.mutable_joints()->set_capture_unix_us(now);
    f.set_sequence(++seq);
    EXPECT_TRUE(stream->Write(f));
    v1::SensorFrameAck ack;
    EXPECT_TRUE(stream->Read(&ack));
    EXPECT_EQ(ack.result(), v1::ACK_RESULT_ACCEPTED);
  };
  send(0, true);
  ASSERT_TRUE(viewer.WaitFor(1, 30s));
  // The others go on at 15 Hz; after stale_after_s (0.25 s) the front camera is stale.
  std::optional<v1::Frame> seen;
  const auto start = std::chrono::steady_clock::now();
  for (size_t i = 1; std::chrono::steady_clock::now() - start < 5s; ++i) {
    send(i, false);
    std::this_thread::sleep_for(66ms);
    if (std::chrono::steady_clock::now() - start < 500ms) continue;
    for (const v1::Frame& f : viewer.frames()) {
      if (!f.stale() && f.cameras_size() == 4 && f.cameras(0).state() == v1::CAMERA_STATE_STALE) seen = f;
    }
    if (seen) break;
  }
  stream->WritesDone();
  ASSERT_TRUE(seen.has_value()) << "no frame reported the silent front camera as stale";
  EXPECT_EQ(seen->cameras(0).camera_id(), "front");
  for (int c = 1; c < 4; ++c) EXPECT_EQ(seen->cameras(c).state(), v1::CAMERA_STATE_FRESH) << seen->cameras(c).camera_id();

  // Offline: the front camera's last image and the others' newest, with and without front.
  auto decode = [&](const v1::CameraImage& im) {
    return *codec.Decode(reinterpret_cast<const std::uint8_t*>(im.jpeg().data()), im.jpeg().size());
  };
  const v1::SensorFrame latest = reader->Read((seen->sensor_frame_sequence() - 1) % kFrames)->frame();
  std::vector<cv::Mat> images = {*codec.Decode(magenta.data(), magenta.size())};
  for (int c = 1; c < 4; ++c) images.push_back(decode(latest.images(c)));
  scene::JointAngles angles(latest.joints().positions().begin(), latest.joints().positions().end());
  auto view = scene::ViewPreset("front-high", 320, 180);
  ASSERT_TRUE(view.ok());
  const cv::Mat live = DecodeFrame(*seen);
  double diff_without = 0.0, diff_with = 0.0;
  for (scene::CameraMask usable : {scene::CameraMask{0x0E}, scene::CameraMask{0x0F}}) {
    auto state = daemon_->renderer().PrepareFrame(angles, images, usable);
    ASSERT_TRUE(state.ok()) << state.status();
    cv::Mat offline, diff;
    daemon_->renderer().Render(**state, *view, {}, &offline);
    cv::absdiff(live, offline, diff);
    (usable == 0x0E ? diff_without : diff_with) = cv::mean(diff.reshape(1))[0];
  }
  std::printf("silent front camera: mean difference %.2f to the render without it, %.2f with it\n", diff_without,
              diff_with);
  EXPECT_LT(diff_without, 4.0);
  EXPECT_GT(diff_with, diff_without + 10.0);
}

// The arm's RGB-D sensor over the wire: depth frames go in with the joints, depth meshes come
// out in the base frame, the same mesh the library builds offline; bad RGB-D parts are
// rejected with their reason.
TEST_F(DaemonTest, DepthFramesBecomeDepthMeshesOnTheirStream) {
  const scene::Rig& rig = daemon_->renderer().rig();
  ASSERT_TRUE(rig.rgbd.has_value()) << "the 512 px simulated rig has the arm sensor";
  const scene::RgbdSensor& sensor = *rig.rgbd;
  auto channel = Connect(daemon_->address());
  auto ingest = v1::MachineIngest::NewStub(channel);
  {
    grpc::ClientContext context;
    v1::Rig proto;
    ASSERT_TRUE(ingest->GetRig(&context, v1::GetRigRequest(), &proto).ok());
    ASSERT_EQ(proto.rgbd_sensors_size(), 1);
    EXPECT_EQ(proto.rgbd_sensors(0).id(), sensor.id);
    EXPECT_EQ(proto.rgbd_sensors(0).width(), sensor.intrinsics.width);
    EXPECT_EQ(proto.rgbd_sensors(0).parent_link(), sensor.link);
  }
  auto ops = v1::OperatorView::NewStub(channel);
  {
    grpc::ClientContext context;
    v1::DepthMeshRequest bad;
    bad.add_sensor_ids("roof");
    auto reader = ops->StreamDepthMeshes(&context, bad);
    v1::DepthMesh m;
    EXPECT_FALSE(reader->Read(&m));
    EXPECT_EQ(reader->Finish().error_code(), grpc::StatusCode::NOT_FOUND);
  }

  // A depth frame of the simulated arm sensor at one instant of the recording.
  auto recording = *RecordingReader::Open(MakeRecording());
  v1::SensorFrame f = recording->Read(2)->frame();
  f.clear_rgbd();  // rendered here, to compare with the library
  const scene::JointAngles angles(f.joints().positions().begin(), f.joints().positions().end());
  auto device = *scene::EmbreeDevice::Create();
  auto sim = *sim::Simulator::Create(rig, device);
  auto rgbd = sim->RenderRgbd(sensor, angles, sim::DepthNoiseModel::Exact());
  ASSERT_TRUE(rgbd.ok()) << rgbd.status();
  const std::int64_t now = NowUnixUs();
  rgbd->capture_us = now;
  for (auto& im : *f.mutable_images()) im.set_capture_unix_us(now);
  f.mutable_joints()->set_capture_unix_us(now);
  f.set_sequence(9001);
  v1::RgbdImage* part = f.add_rgbd();
  part->set_sensor_id(sensor.id);
  part->set_capture_unix_us(now);
  part->set_width(rgbd->depth_mm.cols);
  part->set_height(rgbd->depth_mm.rows);
  part->set_depth_mm(rgbd->depth_mm.data, rgbd->depth_mm.total() * 2);
  scene::JpegCodec codec;
  std::vector<std::uint8_t> colour;
  ASSERT_TRUE(codec.Encode(rgbd->rgb, 95, &colour).ok());
  part->set_colour_jpeg(colour.data(), colour.size());

  grpc::ClientContext mesh_context;
  mesh_context.set_deadline(std::chrono::system_clock::now() + 60s);
  auto meshes = ops->StreamDepthMeshes(&mesh_context, v1::DepthMeshRequest());
  grpc::ClientContext context;
  auto stream = ingest->StreamSensorFrames(&context);
  ASSERT_TRUE(stream->Write(f));
  v1::SensorFrameAck ack;
  ASSERT_TRUE(stream->Read(&ack));
  EXPECT_EQ(ack.result(), v1::ACK_RESULT_ACCEPTED) << ack.DebugString();

  v1::DepthMesh mesh;
  ASSERT_TRUE(meshes->Read(&mesh));
  EXPECT_EQ(mesh.sensor_id(), sensor.id);
  EXPECT_EQ(mesh.sequence(), 1u);
  EXPECT_EQ(mesh.capture_unix_us(), now);
  const int vertices = mesh.heights_m_size();
  ASSERT_GT(vertices, 1000);
  EXPECT_EQ(mesh.positions_size(), 3 * vertices);
  EXPECT_EQ(static_cast<int>(mesh.colours_rgb8().size()), 3 * vertices);
  ASSERT_GT(mesh.indices_size(), 1000);
  EXPECT_EQ(mesh.indices_size() % 3, 0);
  for (std::uint32_t i : mesh.indices()) ASSERT_LT(static_cast<int>(i), vertices);

  // The same frame through the library: the same vertices in the base frame.
  auto builder = *scene::DepthMeshBuilder::Create(sensor);
  const auto valid = daemon_->renderer().machine().Validate(angles);
  ASSERT_TRUE(valid.ok());
  auto upper_from_sensor = scene::UpperFromSensor(daemon_->renderer().machine(), sensor, *valid);
  ASSERT_TRUE(upper_from_sensor.ok());
  scene::RgbdFrame offline = *rgbd;
  offline.rgb = *codec.Decode(colour.data(), colour.size());
  scene::DepthMesh expected;
  const double swing = valid->at(daemon_->renderer().machine().swing_joint());
  ASSERT_TRUE(builder.Build(offline, *upper_from_sensor, scene::MachineModel::BaseFromUpper(swing), &expected).ok());
  std::vector<Eigen::Vector3f> base;
  expected.PositionsInBase(&base);
  ASSERT_EQ(static_cast<int>(base.size()), vertices);
  EXPECT_EQ(mesh.indices_size(), static_cast<int>(expected.indices.size()));
  double worst = 0.0;
  for (int i = 0; i < vertices; ++i) {
    worst = std::max<double>(worst, (base[i] - Eigen::Vector3f(mesh.positions(3 * i), mesh.positions(3 * i + 1),
                                                              mesh.positions(3 * i + 2))).norm());
  }
  EXPECT_LT(worst, 1e-4);

  // Viewers see the mesh in their frames, each with its own layers: from above, the default
  // layers (surface and wireframe) change a good part of the view against none, and the legend
  // only the lower left corner.
  auto snapshot = [&](const v1::DepthLayers* layers) {
    v1::ViewRequest r;
    r.set_width(640);
    r.set_height(360);
    if (layers) *r.mutable_depth_layers() = *layers;
    grpc::ClientContext c;
    c.set_deadline(std::chrono::system_clock::now() + 30s);
    v1::Frame frame;
    EXPECT_TRUE(ops->Snapshot(&c, r, &frame).ok());
    return DecodeFrame(frame);
  };
  // Past the stale time first, so that all three carry the same STALE mark.
  std::this_thread::sleep_for(400ms);
  v1::DepthLayers off;
  off.set_surface(v1::TOGGLE_OFF);
  off.set_wireframe(v1::TOGGLE_OFF);
  v1::DepthLayers legend;
  legend.set_legend(v1::TOGGLE_ON);
  const cv::Mat with_mesh = snapshot(nullptr), without = snapshot(&off), with_legend = snapshot(&legend);
  ASSERT_FALSE(with_mesh.empty() || without.empty() || with_legend.empty());
  auto changed = [](const cv::Mat& a, const cv::Mat& b, const cv::Rect& where) {
    cv::Mat diff;
    cv::absdiff(a(where), b(where), diff);
    return cv::countNonZero(diff.reshape(1) > 40);
  };
  const cv::Rect all(0, 0, 640, 360), lower_left(0, 150, 160, 210);
  EXPECT_GT(changed(with_mesh, without, all), 640 * 360 / 50);
  EXPECT_GT(changed(with_legend, with_mesh, lower_left), 500);
  EXPECT_LT(changed(with_legend, with_mesh, all), changed(with_legend, with_mesh, lower_left) + 200);

  // Bad RGB-D parts: wrong size, a sensor the rig does not have.
  v1::SensorFrame g = f;
  g.set_sequence(9002);
  g.clear_images();
  g.clear_joints();
  g.mutable_rgbd(0)->set_capture_unix_us(now + 66000);
  g.mutable_rgbd(0)->set_width(320);
  ASSERT_TRUE(stream->Write(g));
  ASSERT_TRUE(stream->Read(&ack));
  ASSERT_EQ(ack.rejections_size(), 1);
  EXPECT_EQ(ack.rejections(0).reason(), v1::REJECT_REASON_SIZE_MISMATCH);
  EXPECT_NE(ack.rejections(0).message().find("320x"), std::string::npos) << ack.rejections(0).message();
  g.mutable_rgbd(0)->set_width(rgbd->depth_mm.cols);
  g.mutable_rgbd(0)->set_sensor_id("roof");
  g.set_sequence(9003);
  ASSERT_TRUE(stream->Write(g));
  ASSERT_TRUE(stream->Read(&ack));
  ASSERT_EQ(ack.rejections_size(), 1);
  EXPECT_EQ(ack.rejections(0).reason(), v1::REJECT_REASON_UNKNOWN_SENSOR);
  stream->WritesDone();
  mesh_context.TryCancel();
}

// A replayed recording keeps producing depth meshes when it loops: the replayer moves the
// RGB-D capture times along with the cameras' and joints'.
TEST_F(DaemonTest, AReplayStreamsDepthMeshesAcrossItsLoops) {
  StartReplay();
  auto ops = v1::OperatorView::NewStub(Connect(daemon_->address()));
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + 60s);
  auto meshes = ops->StreamDepthMeshes(&context, v1::DepthMeshRequest());
  v1::DepthMesh m;
  std::int64_t last_capture = 0;
  std::uint64_t last_sequence = 0;
  for (int i = 0; i < kFrames + 3; ++i) {
    ASSERT_TRUE(meshes->Read(&m)) << "mesh " << i;
    EXPECT_GT(m.sequence(), last_sequence);
    EXPECT_GT(m.capture_unix_us(), last_capture);
    EXPECT_GT(m.indices_size(), 0);
    last_sequence = m.sequence();
    last_capture = m.capture_unix_us();
  }
  context.TryCancel();
  replayer_->Stop();
}

TEST_F(DaemonTest, AViewerThatStopsReadingCostsNoMemory) {
  StartReplay();
  auto channel = Connect(daemon_->address());
  Viewer live(channel, Preset(v1::VIEW_PRESET_REAR));
  ASSERT_TRUE(live.WaitFor(2, 60s));

  auto stub = v1::OperatorView::NewStub(Connect(daemon_->address()));
  grpc::ClientContext stuck_context;
  auto stuck = stub->StreamView(&stuck_context);
  stuck->Write(Preset(v1::VIEW_PRESET_BIRDSEYE, 1280, 720));  // and never Read()
  auto rss_mb = [] {
    std::ifstream statm("/proc/self/statm");
    long pages = 0, resident = 0;
    statm >> pages >> resident;
    return resident * 4096.0 / 1e6;
  };
  // Settle first: the stuck viewer renders until gRPC's flow-control window is full, and its
  // third frame builds its view cache (about 60 MB at 1280 x 720); the shared depth-mesh
  // rasters are made on first use. Memory after that must stay flat.
  std::this_thread::sleep_for(3s);
  const double rss0 = rss_mb();
  const int live0 = live.count();
  // At least 4 s and 8 more frames of the live viewer (however slow the machine): the live
  // viewer keeps getting states while the stuck one grows nothing but gRPC's flow-control
  // window.
  std::this_thread::sleep_for(4s);
  ASSERT_TRUE(live.WaitFor(live0 + 8, 120s)) << "the live viewer stopped getting frames";
  const double rss1 = rss_mb();
  EXPECT_LT(rss1 - rss0, 40.0) << rss0 << " MB -> " << rss1 << " MB";
  stuck_context.TryCancel();
  replayer_->Stop();
}

TEST(DaemonShutdownTest, EndsStreamsWithUnavailable) {
  SetLogQuiet(true);
  DaemonOptions options;
  options.listen = "127.0.0.1:0";
  options.rig_path = kRig;
  auto daemon = Daemon::Start(options);
  ASSERT_TRUE(daemon.ok()) << daemon.status();
  ReplayOptions replay;
  replay.recording = MakeRecording();
  replay.target = (*daemon)->address();
  auto replayer = Replayer::Start(replay);
  ASSERT_TRUE(replayer.ok());
  Viewer viewer(Connect((*daemon)->address()), Preset(v1::VIEW_PRESET_LEFT));
  ASSERT_TRUE(viewer.WaitFor(1, 60s));
  // Shutdown returns after its grace (1.5 s) at most; the stream must then end, with a status
  // that tells the client why (not a hang, not a bare cancellation). The wait is only a guard
  // against a hang.
  (*daemon)->Shutdown();
  for (int i = 0; i < 1500 && !viewer.done(); ++i) std::this_thread::sleep_for(20ms);
  ASSERT_TRUE(viewer.done()) << "the viewer's stream is still open 30 s after the shutdown";
  EXPECT_EQ(viewer.status().error_code(), grpc::StatusCode::UNAVAILABLE) << viewer.status().error_message();
  (*replayer)->Stop();
}

}  // namespace
}  // namespace excaview::server
