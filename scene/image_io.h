// Image encoding and decoding at the edges: TurboJPEG for JPEG (fast, reused handles), OpenCV
// for PNG. Images inside the project are RGB8 cv::Mats (CV_8UC3, R first).
#pragma once

#include <cstdint>
#include <filesystem>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "absl/status/statusor.h"

namespace excaview::scene {

// Reusable TurboJPEG compressor/decompressor: one per thread (the handles are not thread-safe).
class JpegCodec {
 public:
  JpegCodec();
  ~JpegCodec();
  JpegCodec(const JpegCodec&) = delete;
  JpegCodec& operator=(const JpegCodec&) = delete;

  // Encodes RGB8 into `out` (resized; its capacity is kept across calls). Quality 1..100.
  absl::Status Encode(const cv::Mat& rgb, int quality, std::vector<std::uint8_t>* out);
  // Decodes into RGB8. `scale_denom` 1, 2, 4 or 8 decodes at 1/n size (TurboJPEG's DCT scaling).
  absl::StatusOr<cv::Mat> Decode(const std::uint8_t* data, size_t size, int scale_denom = 1);

 private:
  void* compressor_;
  void* decompressor_;
};

// Bilinear RGB sample at continuous pixel (u, v) (pixel centres at +0.5), clamped at borders.
Eigen::Vector3f SampleBilinear(const cv::Mat& rgb, float u, float v);

// Writes RGB8 as .png or .jpg/.jpeg by the path's extension (quality for JPEG).
absl::Status WriteImage(const std::filesystem::path& path, const cv::Mat& rgb, int jpeg_quality = 90);
// Reads any image OpenCV reads (JPEG through TurboJPEG) into RGB8.
absl::StatusOr<cv::Mat> ReadImage(const std::filesystem::path& path);

}  // namespace excaview::scene
