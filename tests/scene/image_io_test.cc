// JPEG encoding in slices: one stream any decoder reads, the same pixels as one piece.
#include <cstdint>
#include <random>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "scene/image_io.h"

namespace excaview::scene {
namespace {

// Smooth gradients with noise and hard edges: entropy-coded data of every kind of block.
cv::Mat TestImage(int width, int height) {
  cv::Mat rgb(height, width, CV_8UC3);
  std::mt19937 rng(5);
  std::uniform_int_distribution<int> noise(-12, 12);
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      const bool edge = ((x / 37) + (y / 23)) % 2 == 0;
      for (int c = 0; c < 3; ++c) {
        const int v = (x * (c + 1) + y * (3 - c)) % 256 + (edge ? 40 : -40) + noise(rng);
        rgb.at<cv::Vec3b>(y, x)[c] = static_cast<std::uint8_t>(std::clamp(v, 0, 255));
      }
    }
  }
  return rgb;
}

int CountRestarts(const std::vector<std::uint8_t>& j) {
  int n = 0;
  for (size_t i = 0; i + 1 < j.size(); ++i) n += j[i] == 0xFF && j[i + 1] >= 0xD0 && j[i + 1] <= 0xD7;
  return n;
}

bool HasRestartInterval(const std::vector<std::uint8_t>& j) {
  for (size_t i = 0; i + 1 < j.size(); ++i) {
    if (j[i] == 0xFF && j[i + 1] == 0xDD) return true;
    if (j[i] == 0xFF && j[i + 1] == 0xDA) return false;  // the header ends at SOS
  }
  return false;
}

TEST(JpegSlices, SlicesDecodeToThePixelsOfOnePiece) {
  JpegCodec codec;
  // 720 rows: 45 MCU rows, slices of 23 + 22 (or 15 x 3, 9 x 5); 1080 rows end in half an MCU
  // row; 1000 x 600 has a partial MCU column too.
  for (const cv::Size size : {cv::Size(1280, 720), cv::Size(1920, 1080), cv::Size(1000, 600)}) {
    const cv::Mat rgb = TestImage(size.width, size.height);
    std::vector<std::uint8_t> whole;
    ASSERT_TRUE(codec.Encode(rgb, 85, &whole).ok());
    EXPECT_EQ(CountRestarts(whole), 0);
    const cv::Mat reference = *codec.Decode(whole.data(), whole.size());
    for (int slices : {2, 3, 5, 8}) {
      SCOPED_TRACE(testing::Message() << size << ", " << slices << " slices");
      std::vector<std::uint8_t> sliced;
      ASSERT_TRUE(codec.Encode(rgb, 85, &sliced, slices).ok());
      EXPECT_TRUE(HasRestartInterval(sliced));
      EXPECT_EQ(CountRestarts(sliced), slices - 1);
      // The same coefficients, coded with the DC prediction restarting per slice, plus the
      // markers: within a few hundred bytes of a few hundred kB (measured: -186 .. +166).
      EXPECT_LT(std::abs(static_cast<long>(sliced.size()) - static_cast<long>(whole.size())),
                static_cast<long>(whole.size() / 1000));
      auto decoded = codec.Decode(sliced.data(), sliced.size());
      ASSERT_TRUE(decoded.ok()) << decoded.status();
      ASSERT_EQ(decoded->size(), reference.size());
      EXPECT_EQ(cv::norm(*decoded, reference, cv::NORM_INF), 0.0);
      // A second decoder (OpenCV's) reads it the same (it returns BGR).
      const cv::Mat bgr = cv::imdecode(sliced, cv::IMREAD_COLOR);
      const cv::Mat bgr_reference = cv::imdecode(whole, cv::IMREAD_COLOR);
      ASSERT_EQ(bgr.size(), bgr_reference.size());
      EXPECT_EQ(cv::norm(bgr, bgr_reference, cv::NORM_INF), 0.0);
    }
  }
}

TEST(JpegSlices, BandsHoldAtLeastFourMcuRows) {
  JpegCodec codec;
  // Under 8 MCU rows: one piece, the very bytes of Encode without slices.
  const cv::Mat short_image = TestImage(200, 7 * 16);
  std::vector<std::uint8_t> whole, sliced;
  ASSERT_TRUE(codec.Encode(short_image, 90, &whole).ok());
  ASSERT_TRUE(codec.Encode(short_image, 90, &sliced, 4).ok());
  EXPECT_EQ(sliced, whole);
  // 45 MCU rows asked for 40 slices: at most 11 (45 / 4), which as equal bands are 9 of 5 rows.
  ASSERT_TRUE(codec.Encode(TestImage(320, 720), 90, &sliced, 40).ok());
  EXPECT_EQ(CountRestarts(sliced), 8);
}

TEST(JpegSlices, BadInputIsAnErrorWhateverTheSlices) {
  JpegCodec codec;
  std::vector<std::uint8_t> out;
  EXPECT_EQ(codec.Encode(cv::Mat(), 85, &out, 2).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(codec.Encode(TestImage(64, 64), 0, &out, 2).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(codec.Encode(cv::Mat(64, 64, CV_8UC1, cv::Scalar(0)), 85, &out, 2).code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace excaview::scene
