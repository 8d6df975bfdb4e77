#include "server/recording.h"

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <optional>

#include <google/protobuf/io/coded_stream.h>
#include <google/protobuf/io/zero_copy_stream_impl.h>
#include <google/protobuf/util/delimited_message_util.h>

#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"

namespace excaview::server {
namespace {

using google::protobuf::io::CodedInputStream;
using google::protobuf::io::CodedOutputStream;

constexpr char kMagic[] = "excaview.recording";
constexpr std::uint32_t kVersion = 1;
constexpr char kFooterTag[] = "EXVINDEX";
constexpr size_t kFooterTagBytes = sizeof(kFooterTag) - 1;
constexpr std::uint64_t kFooterBytes = 8 + kFooterTagBytes;
constexpr int kMaxVarintBytes = 10;

v1::RecordingIndexEntry IndexEntryFor(const v1::RecordedFrame& recorded, std::uint64_t offset) {
  const v1::SensorFrame& frame = recorded.frame();
  v1::RecordingIndexEntry entry;
  entry.set_offset(offset);
  entry.set_sequence(frame.sequence());
  entry.set_received_unix_us(recorded.received_unix_us());
  // A capture time of 0 stands for the receive time (excaview.proto), so it counts as that and
  // not as the earliest possible time.
  std::optional<std::int64_t> earliest;
  auto take = [&](std::int64_t t) {
    if (t == 0) t = recorded.received_unix_us();
    earliest = earliest ? std::min(*earliest, t) : t;
  };
  for (const v1::CameraImage& image : frame.images()) take(image.capture_unix_us());
  if (frame.has_joints()) take(frame.joints().capture_unix_us());
  for (const v1::RgbdImage& rgbd : frame.rgbd()) take(rgbd.capture_unix_us());
  entry.set_capture_unix_us(earliest.value_or(0));
  return entry;
}

// Why a record could not be read. The scan of an unclosed file stops at either; they differ
// only in the error a seek by index reports.
enum class RecordFault { kNone, kCutShort, kUnparsable };

// Parses the length-delimited record at `offset` into `record` and sets `end` to the byte after
// it. The length prefix is checked against the file size first, so that garbage never makes the
// parser wait for gigabytes that are not there.
RecordFault ReadRecordAt(std::ifstream& in, std::uint64_t file_size, std::uint64_t offset,
                         google::protobuf::MessageLite* record, std::uint64_t* end) {
  if (offset >= file_size) return RecordFault::kCutShort;
  std::uint8_t prefix[kMaxVarintBytes];
  const auto available = static_cast<std::streamsize>(std::min<std::uint64_t>(kMaxVarintBytes, file_size - offset));
  in.clear();
  in.seekg(static_cast<std::streamoff>(offset));
  in.read(reinterpret_cast<char*>(prefix), available);
  if (in.gcount() != available) return RecordFault::kCutShort;
  CodedInputStream prefix_stream(prefix, static_cast<int>(available));
  std::uint32_t size = 0;
  if (!prefix_stream.ReadVarint32(&size)) {
    return available < kMaxVarintBytes ? RecordFault::kCutShort : RecordFault::kUnparsable;
  }
  const std::uint64_t record_end = offset + static_cast<std::uint64_t>(prefix_stream.CurrentPosition()) + size;
  if (record_end > file_size) return RecordFault::kCutShort;

  in.clear();
  in.seekg(static_cast<std::streamoff>(offset));
  google::protobuf::io::IstreamInputStream stream(&in);
  record->Clear();  // the delimited parser merges
  if (!google::protobuf::util::ParseDelimitedFromZeroCopyStream(record, &stream, nullptr)) {
    return RecordFault::kUnparsable;
  }
  *end = record_end;
  return RecordFault::kNone;
}

// An index is only trusted when every entry points between the header and the index itself, in
// file order; anything else means the file was damaged and is scanned instead.
bool IndexFits(const v1::RecordingIndex& index, std::uint64_t header_end, std::uint64_t index_offset) {
  std::uint64_t lowest = header_end;
  for (const v1::RecordingIndexEntry& entry : index.entries()) {
    if (entry.offset() < lowest || entry.offset() >= index_offset) return false;
    lowest = entry.offset() + 1;
  }
  return true;
}

std::string DescribeFault(RecordFault fault, std::uint64_t file_size) {
  return fault == RecordFault::kCutShort ? absl::StrCat("cut short (the file ends at byte ", file_size, ")")
                                         : std::string("does not parse");
}

}  // namespace

// ============================================================================================
// RecordingWriter
// ============================================================================================

absl::StatusOr<std::unique_ptr<RecordingWriter>> RecordingWriter::Create(const std::filesystem::path& path,
                                                                         v1::RecordingHeader header) {
  std::unique_ptr<RecordingWriter> writer(new RecordingWriter());
  writer->path_ = path;
  errno = 0;
  writer->out_.open(path, std::ios::binary | std::ios::trunc);
  if (!writer->out_) {
    const int error = errno;
    if (error != 0) return absl::ErrnoToStatus(error, absl::StrCat("cannot create recording ", path.string()));
    return absl::UnavailableError(absl::StrCat("cannot create recording ", path.string()));
  }
  header.set_magic(kMagic);
  header.set_version(kVersion);
  const size_t size = header.ByteSizeLong();
  if (!google::protobuf::util::SerializeDelimitedToOstream(header, &writer->out_) || !writer->out_.flush()) {
    return absl::DataLossError(absl::StrCat(path.string(), ": cannot write the header at byte 0"));
  }
  writer->offset_ = CodedOutputStream::VarintSize64(size) + size;
  return writer;
}

RecordingWriter::~RecordingWriter() { Close().IgnoreError(); }

absl::Status RecordingWriter::Append(const v1::RecordedFrame& frame) {
  if (closed_) return absl::FailedPreconditionError(absl::StrCat(path_.string(), ": Append after Close"));
  v1::RecordingRecord record;
  *record.mutable_frame() = frame;
  const size_t size = record.ByteSizeLong();
  // Flushed per frame: a recorder that dies loses only the frame it was writing.
  if (!google::protobuf::util::SerializeDelimitedToOstream(record, &out_) || !out_.flush()) {
    return absl::DataLossError(absl::StrCat(path_.string(), ": cannot write frame ", index_.entries_size(),
                                            " (sequence ", frame.frame().sequence(), ") at byte ", offset_,
                                            size > static_cast<size_t>(INT32_MAX) ? ": over 2 GiB" : ""));
  }
  *index_.add_entries() = IndexEntryFor(frame, offset_);
  offset_ += CodedOutputStream::VarintSize64(size) + size;
  return absl::OkStatus();
}

absl::Status RecordingWriter::Close() {
  if (closed_) return absl::OkStatus();
  closed_ = true;
  const std::uint64_t index_offset = offset_;
  v1::RecordingRecord record;
  *record.mutable_index() = index_;
  const size_t size = record.ByteSizeLong();
  std::uint8_t footer[kFooterBytes];
  CodedOutputStream::WriteLittleEndian64ToArray(index_offset, footer);
  std::memcpy(footer + 8, kFooterTag, kFooterTagBytes);
  const bool ok = google::protobuf::util::SerializeDelimitedToOstream(record, &out_) &&
                  out_.write(reinterpret_cast<const char*>(footer), kFooterBytes) && out_.flush();
  out_.close();
  if (!ok || out_.fail()) {
    return absl::DataLossError(absl::StrCat(path_.string(), ": cannot write the index at byte ", index_offset));
  }
  offset_ += CodedOutputStream::VarintSize64(size) + size + kFooterBytes;
  return absl::OkStatus();
}

// ============================================================================================
// RecordingReader
// ============================================================================================

absl::StatusOr<std::unique_ptr<RecordingReader>> RecordingReader::Open(const std::filesystem::path& path) {
  std::unique_ptr<RecordingReader> reader(new RecordingReader());
  reader->path_ = path;
  const std::string name = path.string();
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) {
    return absl::InvalidArgumentError(absl::StrCat(name, ": is a directory, not a recording"));
  }
  errno = 0;
  reader->in_.open(path, std::ios::binary);
  if (!reader->in_) {
    return absl::NotFoundError(absl::StrCat("cannot open recording ", name, ": ",
                                            errno != 0 ? std::strerror(errno) : "unknown error"));
  }
  reader->in_.seekg(0, std::ios::end);
  const std::uint64_t file_size = static_cast<std::uint64_t>(reader->in_.tellg());
  reader->file_size_ = file_size;

  std::uint64_t header_end = 0;
  const RecordFault header_fault = ReadRecordAt(reader->in_, file_size, 0, &reader->header_, &header_end);
  if (header_fault != RecordFault::kNone) {
    return absl::InvalidArgumentError(
        absl::StrCat(name, ": not an excaview recording (byte 0: ",
                     file_size == 0 ? "the file is empty"
                                    : absl::StrCat("the header record ", DescribeFault(header_fault, file_size)),
                     ")"));
  }
  const v1::RecordingHeader& header = reader->header_;
  if (header.magic() != kMagic) {
    constexpr size_t kShown = 40;
    return absl::InvalidArgumentError(absl::StrCat(
        name, ": not an excaview recording (byte 0: magic '", absl::CHexEscape(header.magic().substr(0, kShown)),
        header.magic().size() > kShown ? "..." : "", "', expected '", kMagic, "')"));
  }
  if (header.version() != kVersion) {
    return absl::InvalidArgumentError(absl::StrCat(name, ": recording version ", header.version(),
                                                   " (header at byte 0) is not supported; this reader knows version ",
                                                   kVersion));
  }

  // A closed file: the footer points at an index that ends right before the footer.
  if (file_size >= header_end + kFooterBytes) {
    std::uint8_t footer[kFooterBytes];
    reader->in_.clear();
    reader->in_.seekg(static_cast<std::streamoff>(file_size - kFooterBytes));
    reader->in_.read(reinterpret_cast<char*>(footer), kFooterBytes);
    std::uint64_t index_offset = 0;
    CodedInputStream::ReadLittleEndian64FromArray(footer, &index_offset);
    v1::RecordingRecord record;
    std::uint64_t index_end = 0;
    if (reader->in_.gcount() == static_cast<std::streamsize>(kFooterBytes) &&
        std::memcmp(footer + 8, kFooterTag, kFooterTagBytes) == 0 && index_offset >= header_end &&
        index_offset < file_size - kFooterBytes &&
        ReadRecordAt(reader->in_, file_size, index_offset, &record, &index_end) == RecordFault::kNone &&
        index_end == file_size - kFooterBytes && record.has_index() &&
        IndexFits(record.index(), header_end, index_offset)) {
      reader->index_.assign(record.index().entries().begin(), record.index().entries().end());
      return reader;
    }
  }

  // Not closed (or its end damaged): every complete frame record from the header on counts,
  // up to the first record that is cut short or does not parse.
  reader->truncated_ = true;
  v1::RecordingRecord record;
  std::uint64_t offset = header_end;
  while (offset < file_size) {
    std::uint64_t end = 0;
    if (ReadRecordAt(reader->in_, file_size, offset, &record, &end) != RecordFault::kNone) break;
    // The index of a file whose footer alone was cut: only the footer follows.
    if (record.has_index()) break;
    if (record.has_frame()) reader->index_.push_back(IndexEntryFor(record.frame(), offset));
    offset = end;
  }
  return reader;
}

absl::StatusOr<v1::RecordedFrame> RecordingReader::Read(size_t i) {
  if (i >= index_.size()) {
    return absl::OutOfRangeError(absl::StrCat(path_.string(), ": frame ", i, " asked for, the recording has ",
                                              index_.size()));
  }
  const std::uint64_t offset = index_[i].offset();
  v1::RecordingRecord record;
  std::uint64_t end = 0;
  const RecordFault fault = ReadRecordAt(in_, file_size_, offset, &record, &end);
  if (fault != RecordFault::kNone) {
    return absl::DataLossError(absl::StrCat(path_.string(), ": frame ", i, " at byte ", offset, " ",
                                            DescribeFault(fault, file_size_)));
  }
  if (!record.has_frame()) {
    return absl::DataLossError(absl::StrCat(path_.string(), ": the index points frame ", i, " at byte ", offset,
                                            ", which holds no frame record"));
  }
  if (record.frame().frame().sequence() != index_[i].sequence()) {
    return absl::DataLossError(absl::StrCat(path_.string(), ": frame ", i, " at byte ", offset, " has sequence ",
                                            record.frame().frame().sequence(), ", the index says ",
                                            index_[i].sequence()));
  }
  return std::move(*record.mutable_frame());
}

}  // namespace excaview::server
