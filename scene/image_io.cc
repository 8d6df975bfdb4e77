#include "scene/image_io.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iterator>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <tbb/parallel_for.h>
#include <turbojpeg.h>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"

namespace excaview::scene {

JpegCodec::JpegCodec() : compressor_(tjInitCompress()), decompressor_(tjInitDecompress()) {}

JpegCodec::~JpegCodec() {
  if (compressor_) tjDestroy(static_cast<tjhandle>(compressor_));
  if (decompressor_) tjDestroy(static_cast<tjhandle>(decompressor_));
  for (void* h : slice_compressors_) tjDestroy(static_cast<tjhandle>(h));
}

namespace {

// The places in a baseline JPEG (as tjCompress2 writes it) that joining slices needs: where
// the SOS marker starts, where its entropy-coded data start (after the SOS header), where
// SOF0's height field is. False if the stream is not laid out so.
struct JpegLayout {
  size_t sof_height = 0, sos = 0, data = 0;
};
bool FindLayout(const std::vector<std::uint8_t>& j, JpegLayout* out) {
  if (j.size() < 4 || j[0] != 0xFF || j[1] != 0xD8 || j[j.size() - 2] != 0xFF || j[j.size() - 1] != 0xD9) return false;
  size_t p = 2;
  bool sof = false;
  while (p + 4 <= j.size()) {
    if (j[p] != 0xFF) return false;
    const std::uint8_t marker = j[p + 1];
    const size_t length = (static_cast<size_t>(j[p + 2]) << 8) | j[p + 3];
    if (length < 2 || p + 2 + length > j.size()) return false;
    if (marker == 0xC0) {  // SOF0: length, precision, height, width, ...
      if (length < 8) return false;
      out->sof_height = p + 5;
      sof = true;
    } else if (marker == 0xDD || (marker >= 0xC1 && marker <= 0xCF && marker != 0xC4 && marker != 0xC8 && marker != 0xCC)) {
      return false;  // already with restarts, or not baseline: not ours to join
    } else if (marker == 0xDA) {
      out->sos = p;
      out->data = p + 2 + length;
      return sof;
    }
    p += 2 + length;
  }
  return false;
}

}  // namespace

absl::Status JpegCodec::EncodeRows(void* handle, const cv::Mat& rgb, int y0, int y1, int quality,
                                   std::vector<std::uint8_t>* out) {
  const unsigned long bound = tjBufSize(rgb.cols, y1 - y0, TJSAMP_420);
  out->resize(bound);
  unsigned char* buffer = out->data();
  unsigned long size = bound;
  if (tjCompress2(static_cast<tjhandle>(handle), rgb.ptr<std::uint8_t>(y0), rgb.cols, static_cast<int>(rgb.step),
                  y1 - y0, TJPF_RGB, &buffer, &size, TJSAMP_420, quality, TJFLAG_NOREALLOC | TJFLAG_FASTDCT) != 0) {
    return absl::InternalError(absl::StrCat("JPEG encode failed: ", tjGetErrorStr2(static_cast<tjhandle>(handle))));
  }
  out->resize(size);
  return absl::OkStatus();
}

absl::Status JpegCodec::Encode(const cv::Mat& rgb, int quality, std::vector<std::uint8_t>* out, int slices) {
  if (rgb.type() != CV_8UC3 || rgb.empty()) return absl::InvalidArgumentError("JPEG encode needs a non-empty RGB8 image");
  if (quality < 1 || quality > 100) return absl::InvalidArgumentError(absl::StrCat("JPEG quality must be 1..100, got ", quality));
  // 4:2:0: an MCU is 16 x 16 pixels. Every slice but the last has the same number of MCU
  // rows, so that the restart interval (in MCUs, at most 65535) is one slice.
  constexpr int kMcu = 16;
  const int mcu_rows = (rgb.rows + kMcu - 1) / kMcu, mcus_per_row = (rgb.cols + kMcu - 1) / kMcu;
  // Bands of at least 4 MCU rows: each band pays an encoder's set-up and headers, and a
  // many-core machine would otherwise cut a frame into single rows.
  constexpr int kMinRowsPerSlice = 4;
  slices = std::clamp(slices, 1, std::max(1, mcu_rows / kMinRowsPerSlice));
  const int rows_per_slice = (mcu_rows + slices - 1) / slices;
  slices = (mcu_rows + rows_per_slice - 1) / rows_per_slice;
  const long interval = static_cast<long>(rows_per_slice) * mcus_per_row;
  if (slices == 1 || interval > 0xFFFF) return EncodeRows(compressor_, rgb, 0, rgb.rows, quality, out);

  while (static_cast<int>(slice_compressors_.size()) < slices - 1) {
    tjhandle h = tjInitCompress();
    if (h == nullptr) return absl::InternalError(absl::StrCat("JPEG encoder: ", tjGetErrorStr2(nullptr)));
    slice_compressors_.push_back(h);
  }
  slice_bytes_.resize(static_cast<size_t>(slices));
  std::vector<absl::Status> status(static_cast<size_t>(slices));
  tbb::parallel_for(0, slices, [&](int i) {
    const int y0 = i * rows_per_slice * kMcu, y1 = std::min(rgb.rows, (i + 1) * rows_per_slice * kMcu);
    status[i] = EncodeRows(i == 0 ? compressor_ : slice_compressors_[static_cast<size_t>(i - 1)], rgb, y0, y1, quality,
                           &slice_bytes_[static_cast<size_t>(i)]);
  });
  for (const absl::Status& st : status) {
    if (!st.ok()) return st;
  }
  // The slices' headers must agree but for the height (the same quality and size give the
  // same tables); anything else and the image is encoded in one piece.
  std::vector<JpegLayout> layout(static_cast<size_t>(slices));
  for (int i = 0; i < slices; ++i) {
    const std::vector<std::uint8_t>& b = slice_bytes_[static_cast<size_t>(i)];
    if (!FindLayout(b, &layout[static_cast<size_t>(i)])) return EncodeRows(compressor_, rgb, 0, rgb.rows, quality, out);
    const JpegLayout& l = layout[static_cast<size_t>(i)];
    const std::vector<std::uint8_t>& first = slice_bytes_[0];
    const JpegLayout& l0 = layout[0];
    if (l.data != l0.data || l.sof_height != l0.sof_height ||
        !std::equal(b.begin(), b.begin() + static_cast<std::ptrdiff_t>(l.sof_height), first.begin()) ||
        !std::equal(b.begin() + static_cast<std::ptrdiff_t>(l.sof_height + 2), b.begin() + static_cast<std::ptrdiff_t>(l.data),
                    first.begin() + static_cast<std::ptrdiff_t>(l0.sof_height + 2))) {
      return EncodeRows(compressor_, rgb, 0, rgb.rows, quality, out);
    }
  }
  // The first slice's header with the whole height and a DRI segment before SOS, then each
  // slice's entropy-coded data (without its EOI), RST0, RST1, ... between them, and EOI.
  const std::vector<std::uint8_t>& first = slice_bytes_[0];
  size_t total = layout[0].data + 6 + 2;
  for (int i = 0; i < slices; ++i) total += slice_bytes_[static_cast<size_t>(i)].size() - layout[static_cast<size_t>(i)].data;
  out->clear();
  out->reserve(total);
  out->insert(out->end(), first.begin(), first.begin() + static_cast<std::ptrdiff_t>(layout[0].sos));
  (*out)[layout[0].sof_height] = static_cast<std::uint8_t>(rgb.rows >> 8);
  (*out)[layout[0].sof_height + 1] = static_cast<std::uint8_t>(rgb.rows & 0xFF);
  const std::uint8_t dri[6] = {0xFF, 0xDD, 0x00, 0x04, static_cast<std::uint8_t>(interval >> 8),
                               static_cast<std::uint8_t>(interval & 0xFF)};
  out->insert(out->end(), dri, dri + 6);
  out->insert(out->end(), first.begin() + static_cast<std::ptrdiff_t>(layout[0].sos),
              first.begin() + static_cast<std::ptrdiff_t>(layout[0].data));
  for (int i = 0; i < slices; ++i) {
    const std::vector<std::uint8_t>& b = slice_bytes_[static_cast<size_t>(i)];
    if (i > 0) {
      out->push_back(0xFF);
      out->push_back(static_cast<std::uint8_t>(0xD0 + (i - 1) % 8));
    }
    out->insert(out->end(), b.begin() + static_cast<std::ptrdiff_t>(layout[static_cast<size_t>(i)].data), b.end() - 2);
  }
  out->push_back(0xFF);
  out->push_back(0xD9);
  return absl::OkStatus();
}

absl::StatusOr<cv::Mat> JpegCodec::Decode(const std::uint8_t* data, size_t size, int scale_denom) {
  if (scale_denom != 1 && scale_denom != 2 && scale_denom != 4 && scale_denom != 8)
    return absl::InvalidArgumentError(absl::StrCat("JPEG decode scale must be 1, 2, 4 or 8, got ", scale_denom));
  const absl::StatusOr<std::pair<int, int>> full = ReadSize(data, size);
  if (!full.ok()) return full.status();
  auto* handle = static_cast<tjhandle>(decompressor_);
  const int w = TJSCALED(full->first, (tjscalingfactor{1, scale_denom}));
  const int h = TJSCALED(full->second, (tjscalingfactor{1, scale_denom}));
  cv::Mat rgb(h, w, CV_8UC3);
  if (tjDecompress2(handle, data, static_cast<unsigned long>(size), rgb.data, w, static_cast<int>(rgb.step), h,
                    TJPF_RGB, TJFLAG_FASTDCT) != 0) {
    return absl::InvalidArgumentError(absl::StrCat("JPEG decode failed: ", tjGetErrorStr2(handle)));
  }
  return rgb;
}

absl::StatusOr<std::pair<int, int>> JpegCodec::ReadSize(const std::uint8_t* data, size_t size) {
  int width = 0, height = 0, subsamp = 0, colorspace = 0;
  auto* handle = static_cast<tjhandle>(decompressor_);
  if (size == 0 || tjDecompressHeader3(handle, data, static_cast<unsigned long>(size), &width, &height, &subsamp, &colorspace) != 0) {
    return absl::InvalidArgumentError(absl::StrCat("not a JPEG: ", size == 0 ? "empty" : tjGetErrorStr2(handle)));
  }
  // A stream cut before its frame header reads as one that holds only tables: TurboJPEG
  // reports success and a size of 0 x 0.
  if (width <= 0 || height <= 0) return absl::InvalidArgumentError("not a JPEG: the data ends before the image size");
  return std::make_pair(width, height);
}

absl::Status WriteImage(const std::filesystem::path& path, const cv::Mat& rgb, int jpeg_quality) {
  const std::string ext = absl::AsciiStrToLower(path.extension().string());
  if (ext == ".jpg" || ext == ".jpeg") {
    JpegCodec codec;
    std::vector<std::uint8_t> bytes;
    if (auto s = codec.Encode(rgb, jpeg_quality, &bytes); !s.ok()) return s;
    std::ofstream f(path, std::ios::binary);
    f.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
    if (!f) return absl::PermissionDeniedError(absl::StrCat("cannot write ", path.string()));
    return absl::OkStatus();
  }
  if (ext == ".png") {
    cv::Mat bgr;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    if (!cv::imwrite(path.string(), bgr)) return absl::PermissionDeniedError(absl::StrCat("cannot write ", path.string()));
    return absl::OkStatus();
  }
  return absl::InvalidArgumentError(absl::StrCat("unknown image extension '", ext, "' for ", path.string(), " (use .png or .jpg)"));
}

absl::StatusOr<cv::Mat> ReadImage(const std::filesystem::path& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return absl::NotFoundError(absl::StrCat("cannot read image ", path.string()));
  const std::vector<std::uint8_t> bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  if (bytes.size() >= 3 && bytes[0] == 0xFF && bytes[1] == 0xD8) {
    JpegCodec codec;
    auto rgb = codec.Decode(bytes.data(), bytes.size());
    if (!rgb.ok()) return absl::InvalidArgumentError(absl::StrCat(path.string(), ": ", rgb.status().message()));
    return rgb;
  }
  cv::Mat bgr = cv::imdecode(bytes, cv::IMREAD_COLOR);
  if (bgr.empty()) return absl::InvalidArgumentError(absl::StrCat(path.string(), ": not a readable image"));
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return rgb;
}

}  // namespace excaview::scene
