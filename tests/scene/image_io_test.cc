// JPEG encoding in slices: one stream any decoder reads, the same pixels as one piece; scaled
// decoding and the header alone.
#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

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

// Where the scan data begins (the SOS marker), 0 if there is none.
size_t StartOfScan(const std::vector<std::uint8_t>& j) {
  for (size_t i = 0; i + 1 < j.size(); ++i)
    if (j[i] == 0xFF && j[i + 1] == 0xDA) return i;
  return 0;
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

// A camera-like picture: smooth gradients over the whole frame with some detail on top (a
// checkerboard of 32 px squares, thin lines and a disc), so that a scaled decode that dropped
// or misplaced the fine content shows.
cv::Mat SmoothImageWithDetail(cv::Size size) {
  const int w = size.width, h = size.height;
  cv::Mat rgb(size, CV_8UC3);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const double u = static_cast<double>(x) / w, v = static_cast<double>(y) / h;
      const bool dark = ((x / 32) + (y / 32)) % 2 == 0 && x > w / 2 && y > h / 2;
      const int detail = dark ? -50 : 0;
      rgb.at<cv::Vec3b>(y, x) = cv::Vec3b(cv::saturate_cast<std::uint8_t>(40 + 180 * u + detail),
                                          cv::saturate_cast<std::uint8_t>(60 + 120 * v + 40 * std::sin(6 * u) + detail),
                                          cv::saturate_cast<std::uint8_t>(200 - 150 * u * v + detail));
    }
  }
  for (int i = 0; i < 8; ++i) cv::line(rgb, {64 + 48 * i, 40}, {64 + 48 * i, h / 2 - 40}, cv::Scalar(255, 255, 255), 3);
  cv::circle(rgb, {w / 4, 3 * h / 4}, h / 8, cv::Scalar(20, 200, 20), cv::FILLED);
  return rgb;
}

TEST(JpegDecode, ScaledDecodeIsTheAreaAverageOfTheFullDecode) {
  JpegCodec codec;
  // Square as the cameras are, and a wide one so that width and height cannot trade places.
  for (const cv::Size size : {cv::Size(1024, 1024), cv::Size(1024, 768)}) {
    const cv::Mat source = SmoothImageWithDetail(size);
    std::vector<std::uint8_t> jpeg;
    ASSERT_TRUE(codec.Encode(source, 90, &jpeg).ok());
    auto full = codec.Decode(jpeg.data(), jpeg.size(), 1);
    ASSERT_TRUE(full.ok()) << full.status();
    ASSERT_EQ(full->size(), size);
    EXPECT_EQ(full->type(), CV_8UC3);
    // The picture that went in, channels in their order: measured at most 3.3 levels in the
    // mean (the chroma subsampling at the coloured edges); swapped channels differ by tens.
    cv::Mat error;
    cv::absdiff(*full, source, error);
    const cv::Scalar mean_error = cv::mean(error);
    for (int c = 0; c < 3; ++c) EXPECT_LT(mean_error[c], 6.0) << "channel " << c;
    for (int denom : {2, 4, 8}) {
      SCOPED_TRACE(testing::Message() << size << " at 1/" << denom);
      auto scaled = codec.Decode(jpeg.data(), jpeg.size(), denom);
      ASSERT_TRUE(scaled.ok()) << scaled.status();
      ASSERT_EQ(scaled->size(), cv::Size(size.width / denom, size.height / denom));
      EXPECT_EQ(scaled->type(), CV_8UC3);
      // The scaled inverse DCT is close to averaging the full decode over n x n blocks
      // (measured: at most 1.5 levels in the mean per channel at any scale).
      cv::Mat area, diff;
      cv::resize(*full, area, scaled->size(), 0, 0, cv::INTER_AREA);
      cv::absdiff(*scaled, area, diff);
      const cv::Scalar mean = cv::mean(diff);
      for (int c = 0; c < 3; ++c) EXPECT_LT(mean[c], 3.0) << "channel " << c;
    }
  }
}

TEST(JpegDecode, ReadSizeTakesTheHeaderAlone) {
  JpegCodec codec;
  std::vector<std::uint8_t> jpeg;
  ASSERT_TRUE(codec.Encode(TestImage(1000, 600), 85, &jpeg).ok());
  auto size = codec.ReadSize(jpeg.data(), jpeg.size());
  ASSERT_TRUE(size.ok()) << size.status();
  EXPECT_EQ(*size, std::make_pair(1000, 600));
  // The scan data is not read: the header and a few bytes past it give the size, and so does
  // the whole stream with its scan data overwritten, which does not decode.
  const size_t sos = StartOfScan(jpeg);
  ASSERT_GT(sos, 0u);
  EXPECT_EQ(*codec.ReadSize(jpeg.data(), sos + 64), std::make_pair(1000, 600));
  std::vector<std::uint8_t> damaged = jpeg;
  std::fill(damaged.begin() + static_cast<long>(sos) + 20, damaged.end(), 0xFF);
  EXPECT_EQ(*codec.ReadSize(damaged.data(), damaged.size()), std::make_pair(1000, 600));
  EXPECT_FALSE(codec.Decode(damaged.data(), damaged.size()).ok());
}

TEST(JpegDecode, BadScaleAndTruncatedDataAreErrors) {
  using ::testing::HasSubstr;
  JpegCodec codec;
  std::vector<std::uint8_t> jpeg;
  ASSERT_TRUE(codec.Encode(TestImage(256, 256), 85, &jpeg).ok());
  for (int denom : {0, 3, 16, -2}) {
    auto bad = codec.Decode(jpeg.data(), jpeg.size(), denom);
    EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument) << denom;
    EXPECT_THAT(bad.status().message(), HasSubstr("scale must be 1, 2, 4 or 8, got " + std::to_string(denom)));
  }
  // Cut inside the header, before or after the frame header (SOF) that holds the size:
  // neither the size nor the pixels.
  const size_t sos = StartOfScan(jpeg);
  ASSERT_GT(sos, 0u);
  for (size_t cut : {size_t{2}, size_t{20}, size_t{150}, sos}) {
    SCOPED_TRACE(testing::Message() << "cut at " << cut << " of " << jpeg.size());
    auto no_size = codec.ReadSize(jpeg.data(), cut);
    EXPECT_EQ(no_size.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(no_size.status().message(), HasSubstr("not a JPEG"));
    auto no_pixels = codec.Decode(jpeg.data(), cut);
    EXPECT_EQ(no_pixels.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(no_pixels.status().message(), HasSubstr("not a JPEG"));
  }
  EXPECT_THAT(codec.ReadSize(jpeg.data(), 0).status().message(), HasSubstr("empty"));
  EXPECT_THAT(codec.Decode(jpeg.data(), 0).status().message(), HasSubstr("empty"));
  // Cut in the scan data: the header is whole, the pixels are not.
  auto half = codec.Decode(jpeg.data(), jpeg.size() / 2);
  EXPECT_EQ(half.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(half.status().message(), HasSubstr("JPEG decode failed: Premature end of JPEG file"));
  EXPECT_EQ(*codec.ReadSize(jpeg.data(), jpeg.size() / 2), std::make_pair(256, 256));
  // The codec is still usable after the errors.
  EXPECT_TRUE(codec.Decode(jpeg.data(), jpeg.size()).ok());
}

}  // namespace
}  // namespace excaview::scene
