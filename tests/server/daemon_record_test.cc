// A daemon started with a recording path keeps the machine's stream: the real daemon on a
// loopback port, fed over the machine API, then the file read back with RecordingReader.
#include <filesystem>
#include <string>
#include <vector>

#include <unistd.h>

#include <google/protobuf/util/message_differencer.h>
#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "excaview/v1/excaview.grpc.pb.h"
#include "scene/image_io.h"
#include "server/daemon.h"
#include "server/log.h"
#include "server/recording.h"

namespace excaview::server {
namespace {

namespace fs = std::filesystem;
using google::protobuf::util::MessageDifferencer;

const std::string kRig = std::string(EXCAVIEW_ASSETS_DIR) + "/sim_rig/rig_512.yaml";

// One image per camera of the rig's size, a flat colour that tells the frames apart, and
// every required joint in the middle of its range; `capture` 0 leaves the times to the daemon.
v1::SensorFrame ValidFrame(const v1::Rig& rig, std::uint64_t sequence, std::int64_t capture) {
  scene::JpegCodec codec;
  v1::SensorFrame f;
  f.set_sequence(sequence);
  for (const v1::RigCamera& camera : rig.cameras()) {
    const cv::Mat rgb(camera.height(), camera.width(), CV_8UC3, cv::Scalar(10 * sequence, 200, 30));
    std::vector<std::uint8_t> jpeg;
    EXPECT_TRUE(codec.Encode(rgb, 80, &jpeg).ok());
    v1::CameraImage* image = f.add_images();
    image->set_camera_id(camera.id());
    image->set_capture_unix_us(capture);
    image->set_jpeg(jpeg.data(), jpeg.size());
  }
  f.mutable_joints()->set_capture_unix_us(capture);
  for (const v1::RigJoint& joint : rig.joints()) {
    if (joint.required()) (*f.mutable_joints()->mutable_positions())[joint.name()] = 0.5 * (joint.lower() + joint.upper());
  }
  return f;
}

TEST(DaemonRecording, HoldsTheMachineStreamInOrderWithTheRigAndTheAcks) {
  SetLogQuiet(true);
  const fs::path path = fs::path(::testing::TempDir()) / ("daemon_record_test_" + std::to_string(::getpid()) + ".exvrec");
  fs::remove(path);
  DaemonOptions options;
  options.listen = "127.0.0.1:0";
  options.rig_path = kRig;
  options.record_path = path;
  const std::int64_t before_start = NowUnixUs();
  auto daemon = Daemon::Start(options);
  ASSERT_TRUE(daemon.ok()) << daemon.status();

  auto channel = grpc::CreateChannel((*daemon)->address(), grpc::InsecureChannelCredentials());
  auto ingest = v1::MachineIngest::NewStub(channel);
  v1::Rig rig;
  {
    grpc::ClientContext context;
    ASSERT_TRUE(ingest->GetRig(&context, v1::GetRigRequest(), &rig).ok());
  }
  ASSERT_GT(rig.cameras_size(), 0);

  // Four good frames with two bad ones among them; the last good one leaves its capture
  // times at 0 (the daemon's receive time, which is after the others').
  const std::int64_t t0 = NowUnixUs() - 10'000'000;
  std::vector<v1::SensorFrame> sent;
  sent.push_back(ValidFrame(rig, 1, t0));
  sent.push_back(ValidFrame(rig, 2, t0 + 66'666));
  {
    v1::SensorFrame unknown_camera;
    unknown_camera.set_sequence(3);
    v1::CameraImage* image = unknown_camera.add_images();
    image->set_camera_id("roof");
    image->set_capture_unix_us(t0 + 100'000);
    image->set_jpeg(sent[0].images(0).jpeg());
    sent.push_back(unknown_camera);
  }
  sent.push_back(ValidFrame(rig, 4, t0 + 133'333));
  sent.push_back(ValidFrame(rig, 5, t0));  // every part older than the last accepted
  sent.push_back(ValidFrame(rig, 6, 0));
  const v1::AckResult want_result[] = {v1::ACK_RESULT_ACCEPTED, v1::ACK_RESULT_ACCEPTED, v1::ACK_RESULT_REJECTED,
                                       v1::ACK_RESULT_ACCEPTED, v1::ACK_RESULT_REJECTED, v1::ACK_RESULT_ACCEPTED};

  std::vector<v1::SensorFrameAck> acks;
  {
    grpc::ClientContext context;
    auto stream = ingest->StreamSensorFrames(&context);
    for (size_t i = 0; i < sent.size(); ++i) {
      ASSERT_TRUE(stream->Write(sent[i]));
      v1::SensorFrameAck ack;
      ASSERT_TRUE(stream->Read(&ack));
      EXPECT_EQ(ack.sequence(), sent[i].sequence());
      EXPECT_EQ(ack.result(), want_result[i]) << "frame " << sent[i].sequence();
      acks.push_back(ack);
    }
    stream->WritesDone();
    v1::SensorFrameAck extra;
    EXPECT_FALSE(stream->Read(&extra));
    EXPECT_TRUE(stream->Finish().ok());
  }
  // Shutdown closes the recording: index and footer written.
  (*daemon)->Shutdown();
  const std::int64_t after_stop = NowUnixUs();
  daemon->reset();

  auto reader = RecordingReader::Open(path);
  ASSERT_TRUE(reader.ok()) << reader.status();
  EXPECT_FALSE((*reader)->truncated()) << "the daemon did not close the recording";
  const v1::RecordingHeader& header = (*reader)->header();
  EXPECT_TRUE(MessageDifferencer::Equals(header.rig(), rig)) << header.rig().ShortDebugString();
  EXPECT_EQ(header.writer().rfind("excaview-server", 0), 0u) << header.writer();
  EXPECT_GE(header.created_unix_us(), before_start);
  EXPECT_LE(header.created_unix_us(), after_stop);

  // Every message the machine sent, in order, each with the ack it got: a replay sees what the
  // live daemon saw, rejections included.
  ASSERT_EQ((*reader)->size(), sent.size());
  size_t accepted = 0;
  for (size_t i = 0; i < sent.size(); ++i) {
    SCOPED_TRACE(testing::Message() << "frame " << sent[i].sequence());
    auto rec = (*reader)->Read(i);
    ASSERT_TRUE(rec.ok()) << rec.status();
    EXPECT_EQ((*reader)->index()[i].sequence(), sent[i].sequence());
    EXPECT_TRUE(MessageDifferencer::Equals(rec->ack(), acks[i])) << rec->ack().ShortDebugString();
    EXPECT_EQ(rec->received_unix_us(), acks[i].received_unix_us());
    accepted += rec->ack().result() == v1::ACK_RESULT_ACCEPTED;

    v1::SensorFrame want = sent[i];
    // Capture times left at 0 are stored as the receive time the daemon used for them.
    for (v1::CameraImage& image : *want.mutable_images())
      if (image.capture_unix_us() == 0) image.set_capture_unix_us(acks[i].received_unix_us());
    if (want.has_joints() && want.joints().capture_unix_us() == 0)
      want.mutable_joints()->set_capture_unix_us(acks[i].received_unix_us());
    // The image bytes too: the ingest moves them out of the message it accepts.
    EXPECT_TRUE(MessageDifferencer::Equals(rec->frame(), want));
  }
  EXPECT_EQ(accepted, 4u);
  EXPECT_EQ((*reader)->Read(sent.size()).status().code(), absl::StatusCode::kOutOfRange);
  fs::remove(path);
}

}  // namespace
}  // namespace excaview::server
