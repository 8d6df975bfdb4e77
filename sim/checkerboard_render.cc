#include "sim/checkerboard_render.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "calib/intrinsics.h"

namespace excaview::sim {

std::vector<Eigen::Vector3d> CheckerboardCornersOnBoard(const CheckerboardTarget& target) {
  // The calibration's own object points, so the truth and the solver cannot disagree on the order.
  return calib::CheckerboardObjectPoints({target.inner_cols, target.inner_rows, target.square_m});
}

PlanarTexture CheckerboardTexture(const CheckerboardTarget& target) {
  const int m = target.margin_squares;
  const int squares_x = target.inner_cols + 1, squares_y = target.inner_rows + 1;
  cv::Mat bitmap(squares_y + 2 * m, squares_x + 2 * m, CV_32FC1, cv::Scalar(1.0f));
  for (int r = 0; r < squares_y; ++r) {
    for (int c = 0; c < squares_x; ++c) bitmap.at<float>(r + m, c + m) = (r + c) % 2 == 0 ? 0.0f : 1.0f;
  }
  return PlanarTexture(bitmap, bitmap.cols * target.square_m, bitmap.rows * target.square_m);
}

Eigen::Isometry3d CheckerboardPoseInView(const CheckerboardTarget& target, double off_axis_rad, double azimuth_rad,
                                         double distance_m, double tilt_rad, double roll_rad) {
  const Eigen::Vector3d z(std::sin(off_axis_rad) * std::cos(azimuth_rad),
                          std::sin(off_axis_rad) * std::sin(azimuth_rad), std::cos(off_axis_rad));
  // Facing the camera: the board's z (into the printed face) along the line of sight.
  const Eigen::Vector3d helper = std::abs(z.y()) < 0.9 ? Eigen::Vector3d::UnitY() : Eigen::Vector3d::UnitX();
  const Eigen::Vector3d x = helper.cross(z).normalized();
  Eigen::Matrix3d facing;
  facing << x, z.cross(x), z;
  const Eigen::Matrix3d r = facing * Eigen::AngleAxisd(roll_rad, Eigen::Vector3d::UnitZ()).toRotationMatrix() *
                            Eigen::AngleAxisd(tilt_rad, Eigen::Vector3d::UnitX()).toRotationMatrix();
  const Eigen::Vector3d centre_on_board(0.5 * (target.inner_cols - 1) * target.square_m,
                                        0.5 * (target.inner_rows - 1) * target.square_m, 0.0);
  Eigen::Isometry3d cam_from_board = Eigen::Isometry3d::Identity();
  cam_from_board.linear() = r;
  cam_from_board.translation() = distance_m * z - r * centre_on_board;
  return cam_from_board;
}

cv::Mat RenderCheckerboard(const calib::KannalaBrandtModel& model, const CheckerboardTarget& target,
                           const Eigen::Isometry3d& cam_from_board, const CheckerboardShading& shading) {
  const int width = model.width, height = model.height;
  const PlanarTexture texture = CheckerboardTexture(target);
  // Texel coordinates of the board frame's origin (the first inner corner): margin + 1 square.
  const double origin_texels = target.margin_squares + 1.0;
  const double texels_per_m = 1.0 / target.square_m;

  // Pass 1: where each pixel centre's ray meets the board, in texels (NaN: it does not).
  const Eigen::Matrix3d board_from_cam_rotation = cam_from_board.linear().transpose();
  const Eigen::Vector3d normal = cam_from_board.linear().col(2);
  const Eigen::Vector3d origin = cam_from_board.translation();
  const double plane_offset = normal.dot(origin);
  constexpr float kNone = std::numeric_limits<float>::quiet_NaN();
  cv::Mat texel_col(height, width, CV_32FC1), texel_row(height, width, CV_32FC1);
  for (int v = 0; v < height; ++v) {
    float* col_out = texel_col.ptr<float>(v);
    float* row_out = texel_row.ptr<float>(v);
    for (int u = 0; u < width; ++u) {
      const Eigen::Vector3d ray = model.CamFromImg({u + 0.5, v + 0.5});
      const double along = normal.dot(ray);
      const double distance = std::abs(along) > 1e-12 ? plane_offset / along : -1.0;
      if (!(distance > 0.0)) {
        col_out[u] = row_out[u] = kNone;
        continue;
      }
      const Eigen::Vector3d on_board = board_from_cam_rotation * (distance * ray - origin);
      col_out[u] = static_cast<float>(on_board.x() * texels_per_m + origin_texels);
      row_out[u] = static_cast<float>(on_board.y() * texels_per_m + origin_texels);
    }
  }

  // Pass 2: the footprint from the neighbours' hits (central differences, one-sided at a border
  // or where a neighbour misses), as a box whose half-sides are half the length of the pixel's
  // image along each board axis.
  const auto derivative = [](const float* prev, const float* here, const float* next) -> double {
    if (prev && next && !std::isnan(*prev) && !std::isnan(*next)) return 0.5 * (*next - *prev);
    if (next && !std::isnan(*next)) return *next - *here;
    if (prev && !std::isnan(*prev)) return *here - *prev;
    return 0.0;
  };
  cv::Mat image(height, width, CV_8UC1);
  for (int v = 0; v < height; ++v) {
    const float* cols = texel_col.ptr<float>(v);
    const float* rows = texel_row.ptr<float>(v);
    const float* cols_up = v > 0 ? texel_col.ptr<float>(v - 1) : nullptr;
    const float* rows_up = v > 0 ? texel_row.ptr<float>(v - 1) : nullptr;
    const float* cols_down = v + 1 < height ? texel_col.ptr<float>(v + 1) : nullptr;
    const float* rows_down = v + 1 < height ? texel_row.ptr<float>(v + 1) : nullptr;
    std::uint8_t* out = image.ptr<std::uint8_t>(v);
    for (int u = 0; u < width; ++u) {
      double value = shading.background;
      float paper = 0.0f;
      if (!std::isnan(cols[u])) {
        const float* left_c = u > 0 ? cols + u - 1 : nullptr;
        const float* right_c = u + 1 < width ? cols + u + 1 : nullptr;
        const float* left_r = u > 0 ? rows + u - 1 : nullptr;
        const float* right_r = u + 1 < width ? rows + u + 1 : nullptr;
        const double dcol_du = derivative(left_c, cols + u, right_c);
        const double drow_du = derivative(left_r, rows + u, right_r);
        const double dcol_dv = derivative(cols_up ? cols_up + u : nullptr, cols + u, cols_down ? cols_down + u : nullptr);
        const double drow_dv = derivative(rows_up ? rows_up + u : nullptr, rows + u, rows_down ? rows_down + u : nullptr);
        if (texture.SampleTexels(cols[u], rows[u], 0.5 * std::hypot(dcol_du, dcol_dv), 0.5 * std::hypot(drow_du, drow_dv),
                                 &paper)) {
          value = shading.black + (shading.white - shading.black) * paper;
        }
      }
      out[u] = static_cast<std::uint8_t>(std::clamp(std::lround(255.0 * value), 0L, 255L));
    }
  }
  return image;
}

}  // namespace excaview::sim
