#include "sim/planar_texture.h"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

namespace excaview::sim {

PlanarTexture::PlanarTexture(const cv::Mat& bitmap, double width_m, double height_m)
    : cols_(bitmap.cols), rows_(bitmap.rows), width_m_(width_m), height_m_(height_m) {
  cv::Mat values;
  if (bitmap.depth() == CV_8U) bitmap.convertTo(values, CV_64F, 1.0 / 255.0);
  else bitmap.convertTo(values, CV_64F);
  cv::integral(values, sat_, CV_64F);
}

double PlanarTexture::Integral(double col, double row) const {
  // The integral of a per-texel constant function is bilinear inside each texel, so bilinear
  // interpolation of the table is exact.
  col = std::clamp(col, 0.0, static_cast<double>(cols_));
  row = std::clamp(row, 0.0, static_cast<double>(rows_));
  const int c0 = std::min(static_cast<int>(col), cols_ - 1), r0 = std::min(static_cast<int>(row), rows_ - 1);
  const double fc = col - c0, fr = row - r0;
  const double* top = sat_.ptr<double>(r0);
  const double* bottom = sat_.ptr<double>(r0 + 1);
  return (1 - fr) * ((1 - fc) * top[c0] + fc * top[c0 + 1]) + fr * ((1 - fc) * bottom[c0] + fc * bottom[c0 + 1]);
}

bool PlanarTexture::SampleTexels(double col, double row, double half_cols, double half_rows, float* value) const {
  if (cols_ == 0 || !(col >= 0.0 && col <= cols_ && row >= 0.0 && row <= rows_)) return false;
  const double c0 = std::max(0.0, col - half_cols), c1 = std::min(static_cast<double>(cols_), col + half_cols);
  const double r0 = std::max(0.0, row - half_rows), r1 = std::min(static_cast<double>(rows_), row + half_rows);
  const double area = (c1 - c0) * (r1 - r0);
  if (area < 1e-9) {
    // A footprint far below a texel: the texel itself.
    const int c = std::min(static_cast<int>(col), cols_ - 1), r = std::min(static_cast<int>(row), rows_ - 1);
    *value = static_cast<float>(sat_.at<double>(r + 1, c + 1) - sat_.at<double>(r, c + 1) - sat_.at<double>(r + 1, c) +
                                sat_.at<double>(r, c));
    return true;
  }
  *value = static_cast<float>((Integral(c1, r1) - Integral(c0, r1) - Integral(c1, r0) + Integral(c0, r0)) / area);
  return true;
}

bool PlanarTexture::SampleMetric(double right, double up, double footprint_m, float* value) const {
  const double col = (right / width_m_ + 0.5) * cols_;
  const double row = (0.5 - up / height_m_) * rows_;
  return SampleTexels(col, row, 0.5 * footprint_m / width_m_ * cols_, 0.5 * footprint_m / height_m_ * rows_, value);
}

}  // namespace excaview::sim
