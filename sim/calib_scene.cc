#include "sim/calib_scene.h"

#include <opencv2/aruco.hpp>
#include <string>

#include <cstdio>
#include <cstdlib>

namespace excaview::sim {

GroundDecal MarkerDecal(const calib::ArucoDictionary& dictionary, const calib::GroundMarker& marker) {
  const cv::Ptr<cv::aruco::Dictionary> dict =
      cv::aruco::getPredefinedDictionary(static_cast<cv::aruco::PREDEFINED_DICTIONARY_NAME>(dictionary.opencv_id));
  const int cells = dictionary.bits + 2;  // the code and its black border
  cv::Mat bits;
  cv::aruco::drawMarker(dict, marker.id, cells, bits, 1);
  const int q = 2;  // the white margin, in bits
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

}  // namespace excaview::sim
