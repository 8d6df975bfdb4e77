// A flat printed pattern (ArUco markers, marker boards, checkerboards) as a texture that a
// renderer samples with a box filter of the pixel's footprint, so edges come out anti-aliased
// the way a camera's pixel integrates light, without supersampling.
//
// What this module promises:
//  - PlanarTexture holds a grey bitmap (0..1) of `cols` x `rows` texels, covering a rectangle of
//    width_m x height_m; row 0 is the pattern's top edge.
//  - SampleTexels returns the exact mean of the bitmap (piecewise constant per texel) over an
//    axis-aligned box, from a summed-area table: cost independent of the box size.
//  - GroundDecal places such a pattern flat on the ground (z = 0) of the simulated site; the
//    site's ground albedo takes it where it lies (sim/site.h, SiteSpec::decals).
#pragma once

#include <cmath>

#include <Eigen/Core>
#include <opencv2/core.hpp>

namespace excaview::sim {

class PlanarTexture {
 public:
  PlanarTexture() = default;
  // `bitmap`: CV_8UC1 (0..255) or CV_32FC1 (0..1); width_m, height_m > 0.
  PlanarTexture(const cv::Mat& bitmap, double width_m, double height_m);

  int cols() const { return cols_; }
  int rows() const { return rows_; }
  double width_m() const { return width_m_; }
  double height_m() const { return height_m_; }
  bool empty() const { return cols_ == 0; }

  // Mean over the box [col - half_cols, col + half_cols] x [row - half_rows, row + half_rows]
  // (texel units, the bitmap spans [0, cols] x [0, rows]), clipped to the bitmap. False if the
  // point (col, row) is outside the bitmap.
  bool SampleTexels(double col, double row, double half_cols, double half_rows, float* value) const;
  // The same in metres from the pattern's centre: `right` along its columns, `up` against its
  // rows; `footprint_m` the side of the box.
  bool SampleMetric(double right, double up, double footprint_m, float* value) const;

 private:
  double Integral(double col, double row) const;
  cv::Mat sat_;  // (rows + 1) x (cols + 1), CV_64F: sum of texels above and left of each corner
  int cols_ = 0;
  int rows_ = 0;
  double width_m_ = 0.0;
  double height_m_ = 0.0;
};

struct GroundDecal {
  PlanarTexture texture;
  Eigen::Vector2d center = Eigen::Vector2d::Zero();  // base frame
  // The pattern's rightward direction on the ground is (cos yaw, sin yaw), its upward
  // direction (-sin yaw, cos yaw): seen from above it reads as printed.
  double yaw_rad = 0.0;

  // Albedo at ground point (x, y) for a pixel footprint (metres); false outside the decal.
  bool Sample(double x, double y, double footprint_m, float* albedo) const {
    const double dx = x - center.x(), dy = y - center.y();
    const double c = std::cos(yaw_rad), s = std::sin(yaw_rad);
    return texture.SampleMetric(c * dx + s * dy, -s * dx + c * dy, footprint_m, albedo);
  }
};

}  // namespace excaview::sim
