// Sensor recordings: SensorFrames as a machine sent them, for replay and tests. The layout is
// in proto/excaview/v1/recording.proto and docs/API.md ("Recording format"): a header record,
// one record per frame, an index record and a 16-byte footer pointing at the index.
#pragma once

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "excaview/v1/recording.pb.h"

namespace excaview::server {

// Writes a recording front to back. Close() (or the destructor) writes the index and footer;
// a file whose writer died before that is still readable (RecordingReader scans it).
class RecordingWriter {
 public:
  // Creates (truncates) `path` and writes the header; magic and version are filled in.
  static absl::StatusOr<std::unique_ptr<RecordingWriter>> Create(const std::filesystem::path& path,
                                                                 v1::RecordingHeader header);
  ~RecordingWriter();
  RecordingWriter(const RecordingWriter&) = delete;
  RecordingWriter& operator=(const RecordingWriter&) = delete;

  absl::Status Append(const v1::RecordedFrame& frame);
  // Writes the index and the footer and closes the file. Further calls do nothing.
  absl::Status Close();
  size_t frames_written() const { return index_.entries_size(); }
  std::uint64_t bytes_written() const { return offset_; }

 private:
  RecordingWriter() = default;
  std::filesystem::path path_;
  std::ofstream out_;
  std::uint64_t offset_ = 0;
  v1::RecordingIndex index_;
  bool closed_ = false;
};

// Reads a recording: the header and the index at Open, frames on demand by position.
class RecordingReader {
 public:
  // Errors (InvalidArgument unless the file cannot be opened: NotFound) name the file and the
  // byte offset: not a recording (magic), unknown version, corrupt header. A missing or
  // damaged footer/index is not an error: the frames are found by scanning, and a last frame
  // cut short is dropped. truncated() tells that the scan was used, i.e. the file was not
  // closed properly (even if no frame was lost); docs/API.md, "Reading".
  static absl::StatusOr<std::unique_ptr<RecordingReader>> Open(const std::filesystem::path& path);

  const v1::RecordingHeader& header() const { return header_; }
  size_t size() const { return index_.size(); }
  const std::vector<v1::RecordingIndexEntry>& index() const { return index_; }
  bool truncated() const { return truncated_; }
  // Frame `i` (0 <= i < size()): OutOfRange past the end, DataLoss when its record is damaged.
  // Thread-compatible: one reader per thread.
  absl::StatusOr<v1::RecordedFrame> Read(size_t i);

 private:
  RecordingReader() = default;
  std::filesystem::path path_;
  std::ifstream in_;
  std::uint64_t file_size_ = 0;
  v1::RecordingHeader header_;
  std::vector<v1::RecordingIndexEntry> index_;
  bool truncated_ = false;
};

}  // namespace excaview::server
