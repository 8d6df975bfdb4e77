// Image encoding and decoding at the edges: TurboJPEG for JPEG (fast, reused handles), OpenCV
// for PNG. Images inside the project are RGB8 cv::Mats (CV_8UC3, R first).
#pragma once

#include <algorithm>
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
  // With `slices` > 1 the image is encoded as up to that many bands of whole 16-row MCU rows
  // (at least 4 each) at once (TBB), and the bands' entropy-coded data are joined into one baseline JPEG with a
  // restart marker (RSTn) between them: what any decoder reads, the same pixels as the
  // image encoded in one piece (only the DC prediction restarts), and within a few hundred
  // bytes of its size (the byte stuffing moves with the bits). An image too small or too wide
  // for it is encoded in one piece.
  absl::Status Encode(const cv::Mat& rgb, int quality, std::vector<std::uint8_t>* out, int slices = 1);
  // Decodes into RGB8. `scale_denom` 1, 2, 4 or 8 decodes at 1/n size (TurboJPEG's DCT scaling).
  absl::StatusOr<cv::Mat> Decode(const std::uint8_t* data, size_t size, int scale_denom = 1);
  // Width and height from the JPEG header alone (no decoding): InvalidArgument if there is none.
  absl::StatusOr<std::pair<int, int>> ReadSize(const std::uint8_t* data, size_t size);

 private:
  // Compresses rows [y0, y1) of `rgb` into `out` with `handle`.
  static absl::Status EncodeRows(void* handle, const cv::Mat& rgb, int y0, int y1, int quality,
                                 std::vector<std::uint8_t>* out);

  void* compressor_;
  void* decompressor_;
  std::vector<void*> slice_compressors_;           // the further slices' (created on first use)
  std::vector<std::vector<std::uint8_t>> slice_bytes_;  // each slice's own JPEG
};

// Bilinear RGB sample at continuous pixel (u, v) (pixel centres at +0.5), clamped at borders.
// Inline: it runs once or twice per output pixel.
inline Eigen::Vector3f SampleBilinear(const cv::Mat& rgb, float u, float v) {
  const float x = std::max(u - 0.5f, 0.0f);
  const float y = std::max(v - 0.5f, 0.0f);
  const int x0 = std::min(static_cast<int>(x), rgb.cols - 1);
  const int y0 = std::min(static_cast<int>(y), rgb.rows - 1);
  const int x1 = std::min(x0 + 1, rgb.cols - 1);
  const int y1 = std::min(y0 + 1, rgb.rows - 1);
  const float fx = std::min(x - static_cast<float>(x0), 1.0f);
  const float fy = std::min(y - static_cast<float>(y0), 1.0f);
  const std::uint8_t* r0 = rgb.data + static_cast<size_t>(y0) * rgb.step;
  const std::uint8_t* r1 = rgb.data + static_cast<size_t>(y1) * rgb.step;
  const std::uint8_t* a = r0 + 3 * x0;
  const std::uint8_t* b = r0 + 3 * x1;
  const std::uint8_t* c = r1 + 3 * x0;
  const std::uint8_t* d = r1 + 3 * x1;
  const float w00 = (1.0f - fx) * (1.0f - fy), w10 = fx * (1.0f - fy), w01 = (1.0f - fx) * fy, w11 = fx * fy;
  return {w00 * a[0] + w10 * b[0] + w01 * c[0] + w11 * d[0],
          w00 * a[1] + w10 * b[1] + w01 * c[1] + w11 * d[1],
          w00 * a[2] + w10 * b[2] + w01 * c[2] + w11 * d[2]};
}

// Writes a 0..255 float colour as one RGB8 pixel, rounded and clamped.
inline void StoreRgb(const Eigen::Vector3f& color, std::uint8_t* out) {
  for (int ch = 0; ch < 3; ++ch) out[ch] = static_cast<std::uint8_t>(std::clamp(color[ch] + 0.5f, 0.0f, 255.0f));
}

// Writes RGB8 as .png or .jpg/.jpeg by the path's extension (quality for JPEG).
absl::Status WriteImage(const std::filesystem::path& path, const cv::Mat& rgb, int jpeg_quality = 90);
// Reads any image OpenCV reads (JPEG through TurboJPEG) into RGB8.
absl::StatusOr<cv::Mat> ReadImage(const std::filesystem::path& path);

}  // namespace excaview::scene
