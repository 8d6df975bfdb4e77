#include "sim/calib_scene.h"

#include <opencv2/aruco.hpp>
#include <string>

#include <cstdio>
#include <cstdlib>

namespace excaview::sim {

GroundDecal MarkerDecal(const calib::ArucoDictionary& dictionary, const calib::GroundMarker& marker, int margin_bits) {
  const cv::Ptr<cv::aruco::Dictionary> dict =
      cv::aruco::getPredefinedDictionary(static_cast<cv::aruco::PREDEFINED_DICTIONARY_NAME>(dictionary.opencv_id));
  const int cells = dictionary.bits + 2;  // the code and its black border
  cv::Mat bits;
  cv::aruco::drawMarker(dict, marker.id, cells, bits, 1);
  const int q = margin_bits;
  cv::Mat texels(cells + 2 * q, cells + 2 * q, CV_32F, cv::Scalar(kPrintWhite));
  for (int r = 0; r < cells; ++r) {
    for (int c = 0; c < cells; ++c) texels.at<float>(r + q, c + q) = bits.at<std::uint8_t>(r, c) > 127 ? kPrintWhite : kPrintBlack;
  }
  const double side = marker.size_m * (cells + 2 * q) / cells;
  GroundDecal decal;
  decal.texture = PlanarTexture(texels, side, side);
  decal.center = marker.center;
  decal.yaw_rad = marker.yaw_rad;
  return decal;
}

std::vector<GroundDecal> LayoutDecals(const calib::MarkerLayout& layout) {
  std::vector<GroundDecal> decals;
  for (const calib::GroundMarker& m : layout.markers) decals.push_back(MarkerDecal(layout.dictionary, m));
  return decals;
}

calib::MarkerLayout SimMarkerLayout() {
  calib::MarkerLayout layout;
  auto dict = calib::ArucoDictionaryFromName("DICT_4X4_50");
  if (!dict.ok()) {  // the program's own constant
    std::fprintf(stderr, "SimMarkerLayout: %s\n", std::string(dict.status().message()).c_str());
    std::abort();
  }
  layout.dictionary = *dict;
  // (x, y, yaw_deg): a ring 3.5 - 6 m out, clear of the crawler (|x| < 2.5, |y| < 1.5), the pit
  // (x 5.2 - 8.4, |y| < 1.3), the cloth (x 2.8 - 5.2, y 3 - 6), the person at (-3.5, 5), the
  // pipe around (-5.5, -4) and the truck (y < -6.3).
  struct Place {
    double x, y, yaw_deg;
  };
  constexpr Place kPlaces[] = {
      {4.0, 1.9, 0},    {4.0, -2.0, 15},  {6.6, 2.4, -20}, {6.6, -2.5, 30}, {9.6, 0.0, 90},
      {1.2, 3.9, 45},   {-1.3, 4.2, 0},   {-4.4, 3.6, 60}, {1.2, -4.0, -30}, {-1.3, -4.2, 10},
      {3.6, -4.4, 0},   {-5.0, 1.6, 90},  {-5.2, -1.2, -75}, {-7.2, 0.2, 0},
      {-7.5, 2.6, 20},  {-7.0, -2.2, -40}, {5.5, -4.8, 70}, {-3.0, -5.0, 0},
  };
  int id = 0;
  for (const Place& p : kPlaces) {
    calib::GroundMarker m;
    m.id = id++;
    m.center = Eigen::Vector2d(p.x, p.y);
    m.yaw_rad = p.yaw_deg * M_PI / 180.0;
    m.size_m = 1.0;
    layout.markers.push_back(m);
  }
  return layout;
}

scene::JointAngles SimCalibrationPose() {
  // Boom raised high, arm and bucket folded in: the arm stands in front of the cab, above the
  // front camera's view of the ground.
  return {{"swing_joint", 0.0}, {"boom_joint", -1.0}, {"arm_joint", 2.2}, {"bucket_joint", 1.5}};
}

std::vector<GroundDecal> BoardDecals(const calib::MarkerBoard& board, const Eigen::Isometry3d& base_from_board,
                                     double margin_m) {
  const Eigen::Matrix3d r = base_from_board.linear();
  if (std::abs(base_from_board.translation().z()) > 1e-9 || std::abs(r(2, 2) - 1.0) > 1e-9) {
    std::fprintf(stderr, "BoardDecals: the board must lie face up on the ground (z = 0)\n");
    std::abort();
  }
  const double yaw = std::atan2(r(1, 0), r(0, 0));
  std::vector<GroundDecal> decals;
  Eigen::AlignedBox2d box;
  for (const calib::GroundMarker& m : board.markers) {
    for (const Eigen::Vector3d& corner : calib::MarkerCornersInBase(m)) box.extend(corner.head<2>());
    calib::GroundMarker on_ground = m;
    on_ground.center = (base_from_board * Eigen::Vector3d(m.center.x(), m.center.y(), 0.0)).head<2>();
    on_ground.yaw_rad = m.yaw_rad + yaw;
    decals.push_back(MarkerDecal(board.dictionary, on_ground, 0));
  }
  const Eigen::Vector2d size = box.sizes() + Eigen::Vector2d::Constant(2.0 * margin_m);
  GroundDecal backing;
  backing.texture = PlanarTexture(cv::Mat(1, 1, CV_32F, cv::Scalar(kPrintWhite)), size.x(), size.y());
  backing.center = (base_from_board * Eigen::Vector3d(box.center().x(), box.center().y(), 0.0)).head<2>();
  backing.yaw_rad = yaw;
  decals.push_back(backing);
  return decals;
}

calib::MarkerBoard SimHandEyeBoard() {
  auto dict = calib::ArucoDictionaryFromName("DICT_4X4_50");
  if (!dict.ok()) {  // the program's own constant
    std::fprintf(stderr, "SimHandEyeBoard: %s\n", std::string(dict.status().message()).c_str());
    std::abort();
  }
  // 4 x 3 markers of 0.4 m (7.5 px per bit at 4 m from the sensor), 0.1 m apart: 1.9 x 1.4 m.
  return calib::MakeGridBoard(*dict, 4, 3, 0.4, 0.1, 20);
}

Eigen::Isometry3d SimHandEyeBoardPose() {
  // In front of the cab on the left, where the arm sensor looks: clear of the pit (|y| < 1.3
  // for x > 5.2) and the crawler (x < 2.5); it covers a corner of the cloth's white border; turned so that no edge is parallel to
  // the machine's axes.
  Eigen::Isometry3d base_from_board = Eigen::Isometry3d::Identity();
  base_from_board.translation() = Eigen::Vector3d(4.2, 2.0, 0.0);
  base_from_board.linear() = Eigen::AngleAxisd(20.0 * M_PI / 180.0, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  return base_from_board;
}

std::vector<scene::JointAngles> SimHandEyePoses() {
  struct Pose {
    double swing, boom, arm, bucket;
  };
  // Swing -0.2 to 0.4 rad, boom -1.1 to -0.3, arm 2.25 to 2.65: the board 2.7 - 6.2 m from the
  // sensor, all of it in the image; the bucket (which does not move the sensor) in several
  // poses, some of them in view.
  constexpr Pose kPoses[] = {
      {-0.2, -0.65, 2.55, 0.3}, {-0.2, -0.45, 2.40, 1.0}, {-0.1, -0.95, 2.55, 1.8}, {-0.1, -0.30, 2.40, 0.3},
      {0.0, -1.10, 2.65, 1.0},  {0.0, -0.55, 2.40, -0.3}, {0.0, -0.30, 2.25, 1.8},  {0.1, -0.80, 2.65, 0.3},
      {0.1, -0.45, 2.25, 1.0},  {0.2, -0.95, 2.40, 1.8},  {0.2, -0.55, 2.55, 0.3},  {0.3, -0.65, 2.40, 1.0},
      {0.3, -0.30, 2.25, -0.3}, {0.4, -0.80, 2.55, 1.8},
  };
  std::vector<scene::JointAngles> poses;
  for (const Pose& p : kPoses) {
    poses.push_back({{"swing_joint", p.swing}, {"boom_joint", p.boom}, {"arm_joint", p.arm}, {"bucket_joint", p.bucket}});
  }
  return poses;
}

}  // namespace excaview::sim
