#include "scene/image_io.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iterator>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <turbojpeg.h>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"

namespace excaview::scene {

JpegCodec::JpegCodec() : compressor_(tjInitCompress()), decompressor_(tjInitDecompress()) {}

JpegCodec::~JpegCodec() {
  if (compressor_) tjDestroy(static_cast<tjhandle>(compressor_));
  if (decompressor_) tjDestroy(static_cast<tjhandle>(decompressor_));
}

absl::Status JpegCodec::Encode(const cv::Mat& rgb, int quality, std::vector<std::uint8_t>* out) {
  if (rgb.type() != CV_8UC3 || rgb.empty()) return absl::InvalidArgumentError("JPEG encode needs a non-empty RGB8 image");
  if (quality < 1 || quality > 100) return absl::InvalidArgumentError(absl::StrCat("JPEG quality must be 1..100, got ", quality));
  const unsigned long bound = tjBufSize(rgb.cols, rgb.rows, TJSAMP_420);
  out->resize(bound);
  unsigned char* buffer = out->data();
  unsigned long size = bound;
  if (tjCompress2(static_cast<tjhandle>(compressor_), rgb.data, rgb.cols, static_cast<int>(rgb.step),
                  rgb.rows, TJPF_RGB, &buffer, &size, TJSAMP_420, quality,
                  TJFLAG_NOREALLOC | TJFLAG_FASTDCT) != 0) {
    return absl::InternalError(absl::StrCat("JPEG encode failed: ", tjGetErrorStr2(static_cast<tjhandle>(compressor_))));
  }
  out->resize(size);
  return absl::OkStatus();
}

absl::StatusOr<cv::Mat> JpegCodec::Decode(const std::uint8_t* data, size_t size, int scale_denom) {
  if (scale_denom != 1 && scale_denom != 2 && scale_denom != 4 && scale_denom != 8)
    return absl::InvalidArgumentError(absl::StrCat("JPEG decode scale must be 1, 2, 4 or 8, got ", scale_denom));
  int width = 0, height = 0, subsamp = 0, colorspace = 0;
  auto* handle = static_cast<tjhandle>(decompressor_);
  if (size == 0 || tjDecompressHeader3(handle, data, static_cast<unsigned long>(size), &width, &height, &subsamp, &colorspace) != 0) {
    return absl::InvalidArgumentError(absl::StrCat("not a decodable JPEG: ", size == 0 ? "empty" : tjGetErrorStr2(handle)));
  }
  const int w = TJSCALED(width, (tjscalingfactor{1, scale_denom}));
  const int h = TJSCALED(height, (tjscalingfactor{1, scale_denom}));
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
