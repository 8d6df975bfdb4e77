// Recording files: what the writer puts where (checked against the bytes, not only through the
// reader), and what the reader makes of files that end early, are damaged or are no recording.
#include "server/recording.h"
#include "server/replayer.h"

#include <cstring>
#include <fstream>
#include <random>
#include <sstream>
#include <string>

#include <gmock/gmock.h>
#include <google/protobuf/io/coded_stream.h>
#include <google/protobuf/io/zero_copy_stream_impl_lite.h>
#include <google/protobuf/util/delimited_message_util.h>
#include <google/protobuf/util/message_differencer.h>
#include <gtest/gtest.h>

namespace excaview::server {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;
using google::protobuf::util::MessageDifferencer;

fs::path TempPath(const std::string& name) {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  return fs::path(::testing::TempDir()) / (std::string(info->name()) + "_" + name);
}

std::string ReadBytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream out;
  out << in.rdbuf();
  return out.str();
}

void WriteBytes(const fs::path& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

std::string Delimited(const google::protobuf::MessageLite& message) {
  std::ostringstream out;
  google::protobuf::util::SerializeDelimitedToOstream(message, &out);
  return out.str();
}

// Bytes that are not a JPEG but behave like one for the format: binary, with zeros, and large
// enough (some above the reader's 8 KiB buffer) that records span several reads.
std::string FakeJpeg(std::mt19937* rng, size_t size) {
  std::string bytes(size, '\0');
  for (char& c : bytes) c = static_cast<char>((*rng)() & 0xff);
  return bytes;
}

constexpr std::int64_t kT0 = 1'700'000'000'000'000;  // a plausible Unix time in us

// Frame `i`: two images and joints with different capture times; every third frame has its
// joints sampled before the images, so the earliest part is not always the same kind.
v1::RecordedFrame MakeFrame(int i, std::mt19937* rng) {
  v1::RecordedFrame recorded;
  const std::int64_t t = kT0 + i * 66'667;
  recorded.set_received_unix_us(t + 40'000);
  v1::SensorFrame* frame = recorded.mutable_frame();
  frame->set_sequence(static_cast<std::uint64_t>(i + 1));
  int k = 0;
  for (const char* id : {"front", "rear"}) {
    v1::CameraImage* image = frame->add_images();
    image->set_camera_id(id);
    image->set_capture_unix_us(t + 1000 * k++);
    image->set_jpeg(FakeJpeg(rng, 3000 + 4000 * static_cast<size_t>(i)));
  }
  v1::JointState* joints = frame->mutable_joints();
  joints->set_capture_unix_us(i % 3 == 0 ? t - 500 : t + 300);
  (*joints->mutable_positions())["swing_joint"] = 0.1 * i;
  (*joints->mutable_positions())["boom_joint"] = -0.3;
  return recorded;
}

v1::RecordingHeader MakeHeader() {
  v1::RecordingHeader header;
  header.set_created_unix_us(kT0);
  header.set_writer("recording_test");
  header.set_description("six frames of fake sensor data");
  header.mutable_rig()->set_name("test_rig");
  v1::RigCamera* camera = header.mutable_rig()->add_cameras();
  camera->set_id("front");
  camera->set_width(64);
  camera->set_height(48);
  return header;
}

struct Written {
  fs::path path;
  std::vector<v1::RecordedFrame> frames;
  std::uint64_t index_offset = 0;  // from the writer's byte count before Close
};

Written WriteRecording(const fs::path& path, int frame_count) {
  Written out;
  out.path = path;
  std::mt19937 rng(7);
  auto writer = RecordingWriter::Create(path, MakeHeader());
  EXPECT_TRUE(writer.ok()) << writer.status();
  if (!writer.ok()) return out;
  for (int i = 0; i < frame_count; ++i) {
    out.frames.push_back(MakeFrame(i, &rng));
    EXPECT_TRUE((*writer)->Append(out.frames.back()).ok());
  }
  out.index_offset = (*writer)->bytes_written();
  EXPECT_TRUE((*writer)->Close().ok());
  return out;
}

// The frames' offsets as the bytes say: the header record, then one record per frame, each a
// varint length and that many bytes.
std::vector<std::uint64_t> RecordOffsets(const std::string& bytes, size_t records) {
  google::protobuf::io::ArrayInputStream stream(bytes.data(), static_cast<int>(bytes.size()));
  google::protobuf::io::CodedInputStream coded(&stream);
  std::vector<std::uint64_t> offsets;
  for (size_t r = 0; r <= records; ++r) {
    offsets.push_back(static_cast<std::uint64_t>(coded.CurrentPosition()));
    std::uint32_t size = 0;
    if (!coded.ReadVarint32(&size) || !coded.Skip(static_cast<int>(size))) break;
  }
  return offsets;  // [0] is the header's
}

TEST(RecordingTest, RoundTripKeepsHeaderFramesAndIndex) {
  const Written written = WriteRecording(TempPath("six.exvrec"), 6);
  const std::string bytes = ReadBytes(written.path);

  // Footer: the index offset, little-endian, then the tag; the index record fills the gap.
  ASSERT_GT(bytes.size(), 16u);
  EXPECT_EQ(bytes.substr(bytes.size() - 8), "EXVINDEX");
  std::uint64_t footer_offset = 0;
  google::protobuf::io::CodedInputStream::ReadLittleEndian64FromArray(
      reinterpret_cast<const std::uint8_t*>(bytes.data() + bytes.size() - 16), &footer_offset);
  EXPECT_EQ(footer_offset, written.index_offset);
  const std::vector<std::uint64_t> offsets = RecordOffsets(bytes, 7);  // header, 6 frames, index
  ASSERT_EQ(offsets.size(), 8u);
  EXPECT_EQ(offsets[7], written.index_offset);

  auto reader = RecordingReader::Open(written.path);
  ASSERT_TRUE(reader.ok()) << reader.status();
  RecordingReader& r = **reader;
  EXPECT_FALSE(r.truncated());
  EXPECT_EQ(r.header().magic(), "excaview.recording");
  EXPECT_EQ(r.header().version(), 1u);
  EXPECT_EQ(r.header().created_unix_us(), kT0);
  EXPECT_EQ(r.header().writer(), "recording_test");
  EXPECT_EQ(r.header().rig().cameras(0).width(), 64);
  ASSERT_EQ(r.size(), 6u);
  for (size_t i = 0; i < 6; ++i) {
    const v1::RecordingIndexEntry& entry = r.index()[i];
    const v1::RecordedFrame& frame = written.frames[i];
    EXPECT_EQ(entry.offset(), offsets[i + 1]) << i;
    EXPECT_EQ(entry.sequence(), i + 1);
    EXPECT_EQ(entry.received_unix_us(), frame.received_unix_us());
    // The earliest part: the joints in frames 0 and 3, the front image otherwise.
    const std::int64_t t = kT0 + static_cast<std::int64_t>(i) * 66'667;
    EXPECT_EQ(entry.capture_unix_us(), i % 3 == 0 ? t - 500 : t) << i;
  }
  // Out of order, as a player seeking around would.
  for (size_t i : {4u, 0u, 5u, 2u, 1u, 3u}) {
    auto frame = r.Read(i);
    ASSERT_TRUE(frame.ok()) << frame.status();
    EXPECT_TRUE(MessageDifferencer::Equals(*frame, written.frames[i])) << i;
  }
  auto past_end = r.Read(6);
  EXPECT_EQ(past_end.status().code(), absl::StatusCode::kOutOfRange);
}

TEST(RecordingTest, WriterCountsFramesAndBytes) {
  const fs::path path = TempPath("counts.exvrec");
  auto writer = RecordingWriter::Create(path, MakeHeader());
  ASSERT_TRUE(writer.ok()) << writer.status();
  std::mt19937 rng(1);
  ASSERT_TRUE((*writer)->Append(MakeFrame(0, &rng)).ok());
  ASSERT_TRUE((*writer)->Append(MakeFrame(1, &rng)).ok());
  EXPECT_EQ((*writer)->frames_written(), 2u);
  // Flushed per frame: what the writer counted is on disk before Close.
  EXPECT_EQ(fs::file_size(path), (*writer)->bytes_written());
  ASSERT_TRUE((*writer)->Close().ok());
  EXPECT_EQ(fs::file_size(path), (*writer)->bytes_written());
  EXPECT_TRUE((*writer)->Close().ok());
  EXPECT_EQ((*writer)->Append(MakeFrame(2, &rng)).code(), absl::StatusCode::kFailedPrecondition);
}

TEST(RecordingTest, EmptyFrameAndZeroCaptureTimesInTheIndex) {
  const fs::path path = TempPath("zero.exvrec");
  {
    auto writer = RecordingWriter::Create(path, MakeHeader());
    ASSERT_TRUE(writer.ok());
    v1::RecordedFrame empty;
    empty.set_received_unix_us(kT0 + 5);
    empty.mutable_frame()->set_sequence(9);
    ASSERT_TRUE((*writer)->Append(empty).ok());
    // A capture time left at 0 means the receive time, so it is not the earliest.
    v1::RecordedFrame partial;
    partial.set_received_unix_us(kT0 + 100);
    partial.mutable_frame()->set_sequence(10);
    partial.mutable_frame()->add_images()->set_camera_id("front");
    partial.mutable_frame()->mutable_joints()->set_capture_unix_us(kT0 + 150);
    ASSERT_TRUE((*writer)->Append(partial).ok());
  }  // the destructor closes
  auto reader = RecordingReader::Open(path);
  ASSERT_TRUE(reader.ok()) << reader.status();
  EXPECT_FALSE((*reader)->truncated());
  ASSERT_EQ((*reader)->size(), 2u);
  EXPECT_EQ((*reader)->index()[0].sequence(), 9u);
  EXPECT_EQ((*reader)->index()[0].capture_unix_us(), 0);
  EXPECT_EQ((*reader)->index()[1].capture_unix_us(), kT0 + 100);
}

TEST(RecordingTest, CutFileKeepsEveryCompleteFrame) {
  const Written written = WriteRecording(TempPath("full.exvrec"), 5);
  const std::string bytes = ReadBytes(written.path);
  const std::vector<std::uint64_t> offsets = RecordOffsets(bytes, 6);
  ASSERT_EQ(offsets.size(), 7u);
  const std::uint64_t last_frame = offsets[5];
  const std::uint64_t index = offsets[6];
  auto closed = RecordingReader::Open(written.path);
  ASSERT_TRUE(closed.ok());

  struct Cut {
    const char* where;
    std::uint64_t length;
    size_t frames;
  };
  const std::vector<Cut> cuts = {
      {"in the footer's tag", bytes.size() - 3, 5},
      {"in the footer's offset", bytes.size() - 12, 5},
      {"the whole footer", bytes.size() - 16, 5},
      {"in the index", index + 3, 5},
      {"in the index's length prefix", index + 1, 5},
      {"at the index (recorder killed between frames)", index, 5},
      {"in the last frame, near its end", index - 1, 4},
      {"in the last frame, after its length prefix", last_frame + 5, 4},
      {"in the last frame's length prefix", last_frame + 1, 4},
      {"in the second frame", offsets[2] + 700, 1},
      {"right after the header", offsets[1], 0},
  };
  for (const Cut& cut : cuts) {
    SCOPED_TRACE(cut.where);
    const fs::path path = TempPath("cut.exvrec");
    WriteBytes(path, bytes.substr(0, cut.length));
    auto reader = RecordingReader::Open(path);
    ASSERT_TRUE(reader.ok()) << reader.status();
    EXPECT_TRUE((*reader)->truncated());
    EXPECT_EQ((*reader)->header().description(), "six frames of fake sensor data");
    ASSERT_EQ((*reader)->size(), cut.frames);
    for (size_t i = 0; i < cut.frames; ++i) {
      EXPECT_TRUE(MessageDifferencer::Equals((*reader)->index()[i], (*closed)->index()[i])) << i;
      auto frame = (*reader)->Read(i);
      ASSERT_TRUE(frame.ok()) << frame.status();
      EXPECT_TRUE(MessageDifferencer::Equals(*frame, written.frames[i])) << i;
    }
  }
}

TEST(RecordingTest, DamagedFooterFallsBackToScanning) {
  const Written written = WriteRecording(TempPath("full.exvrec"), 3);
  const std::string bytes = ReadBytes(written.path);
  const size_t footer = bytes.size() - 16;
  for (const std::uint64_t bad_offset : {std::uint64_t{5}, written.index_offset - 1, std::uint64_t{1} << 40}) {
    SCOPED_TRACE(bad_offset);
    std::string damaged = bytes;
    for (int k = 0; k < 8; ++k) damaged[footer + k] = static_cast<char>((bad_offset >> (8 * k)) & 0xff);
    const fs::path path = TempPath("damaged.exvrec");
    WriteBytes(path, damaged);
    auto reader = RecordingReader::Open(path);
    ASSERT_TRUE(reader.ok()) << reader.status();
    EXPECT_TRUE((*reader)->truncated());
    ASSERT_EQ((*reader)->size(), 3u);
    auto frame = (*reader)->Read(2);
    ASSERT_TRUE(frame.ok()) << frame.status();
    EXPECT_EQ(frame->frame().sequence(), 3u);
  }
}

TEST(RecordingTest, ScanSkipsRecordKindsItDoesNotKnow) {
  std::mt19937 rng(3);
  v1::RecordingHeader header = MakeHeader();
  header.set_magic("excaview.recording");
  header.set_version(1);
  v1::RecordingRecord first, second;
  *first.mutable_frame() = MakeFrame(0, &rng);
  *second.mutable_frame() = MakeFrame(1, &rng);
  // A later version's record kind: field 15, length-delimited, "hi".
  const std::string unknown_record = std::string("\x04\x7a\x02hi", 5);
  const fs::path path = TempPath("future.exvrec");
  WriteBytes(path, Delimited(header) + Delimited(first) + unknown_record + Delimited(second));
  auto reader = RecordingReader::Open(path);
  ASSERT_TRUE(reader.ok()) << reader.status();
  EXPECT_TRUE((*reader)->truncated());
  ASSERT_EQ((*reader)->size(), 2u);
  EXPECT_EQ((*reader)->index()[1].sequence(), 2u);
  auto frame = (*reader)->Read(1);
  ASSERT_TRUE(frame.ok()) << frame.status();
  EXPECT_TRUE(MessageDifferencer::Equals(frame->frame(), second.frame().frame()));
}

TEST(RecordingTest, NotARecordingIsInvalidArgumentNamingTheFile) {
  const fs::path text = TempPath("notes.txt");
  WriteBytes(text, "hello, this is a text file and no recording at all\n");
  const fs::path empty = TempPath("empty.exvrec");
  WriteBytes(empty, "");
  v1::RecordingHeader other = MakeHeader();
  other.set_magic("other.format");
  other.set_version(1);
  const fs::path wrong_magic = TempPath("other.exvrec");
  WriteBytes(wrong_magic, Delimited(other));
  for (const fs::path& path : {text, empty, wrong_magic}) {
    auto reader = RecordingReader::Open(path);
    ASSERT_FALSE(reader.ok()) << path;
    EXPECT_EQ(reader.status().code(), absl::StatusCode::kInvalidArgument) << reader.status();
    EXPECT_THAT(reader.status().message(), HasSubstr(path.string()));
    EXPECT_THAT(reader.status().message(), HasSubstr("not an excaview recording"));
    EXPECT_THAT(reader.status().message(), HasSubstr("byte 0"));
  }
  auto reader = RecordingReader::Open(wrong_magic);
  EXPECT_THAT(reader.status().message(), HasSubstr("magic 'other.format'"));
}

TEST(RecordingTest, UnknownVersionIsRefused) {
  for (std::uint32_t version : {0u, 2u}) {
    v1::RecordingHeader header = MakeHeader();
    header.set_magic("excaview.recording");
    header.set_version(version);
    v1::RecordingRecord record;
    std::mt19937 rng(5);
    *record.mutable_frame() = MakeFrame(0, &rng);
    const fs::path path = TempPath("v" + std::to_string(version) + ".exvrec");
    WriteBytes(path, Delimited(header) + Delimited(record));
    auto reader = RecordingReader::Open(path);
    ASSERT_FALSE(reader.ok());
    EXPECT_EQ(reader.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(reader.status().message(), HasSubstr(path.string()));
    EXPECT_THAT(reader.status().message(), HasSubstr("version " + std::to_string(version)));
  }
}

TEST(RecordingTest, MissingFileIsNotFound) {
  const fs::path path = TempPath("does_not_exist.exvrec");
  auto reader = RecordingReader::Open(path);
  ASSERT_FALSE(reader.ok());
  EXPECT_EQ(reader.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(reader.status().message(), HasSubstr(path.string()));
}

TEST(RecordingTest, WriterInAMissingFolderFails) {
  const fs::path path = TempPath("no_such_dir") / "x.exvrec";
  auto writer = RecordingWriter::Create(path, MakeHeader());
  ASSERT_FALSE(writer.ok());
  EXPECT_EQ(writer.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(writer.status().message(), HasSubstr(path.string()));
}

}  // namespace

// A replayed frame's capture times go to when it was due on the wall clock as it is sent.
// A wall clock that runs 0.5 % fast (a VM's, while it is corrected) moved the capture
// latency a run measured by 60 ms when they were the start's wall time plus the schedule.
TEST(ReplayDueUnixUs, IsTheWallClockNowLessTheLatenessAndKeepsRising) {
  // 1 ms late: due 1 ms before now.
  EXPECT_EQ(ReplayDueUnixUs(5'000'000, 1'000, 0), 4'999'000);
  // On time, after the last frame's.
  EXPECT_EQ(ReplayDueUnixUs(5'066'667, 0, 4'999'000), 5'066'667);
  // The wall clock stepped back: just after the last frame's, so that the frame's capture
  // times still rise (the daemon refuses ones that do not).
  EXPECT_EQ(ReplayDueUnixUs(4'000'000, 0, 5'066'667), 5'066'668);
  EXPECT_EQ(ReplayDueUnixUs(5'066'667, 0, 5'066'667), 5'066'668);
}

}  // namespace excaview::server
