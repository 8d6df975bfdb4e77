// Images as a real camera's stream delivers them: the simulator's exact pixels plus Gaussian
// noise, then a JPEG round trip.
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

namespace excaview::sim {

// Gaussian pixel noise (sigma in grey levels, from `seed`) and a JPEG round trip at `quality`.
// The channel order is kept.
inline cv::Mat NoisyJpeg(const cv::Mat& image, double sigma, int quality, unsigned seed) {
  cv::Mat noise(image.size(), CV_32FC3);
  cv::theRNG().state = seed;
  cv::randn(noise, 0.0, sigma);
  cv::Mat noisy;
  image.convertTo(noisy, CV_32FC3);
  noisy += noise;
  noisy.convertTo(noisy, CV_8UC3);
  std::vector<std::uint8_t> jpeg;
  cv::imencode(".jpg", noisy, jpeg, {cv::IMWRITE_JPEG_QUALITY, quality});
  return cv::imdecode(jpeg, cv::IMREAD_COLOR);
}

}  // namespace excaview::sim
