// Calibration scenes for the simulator: ArUco markers lying on the ground around the machine,
// seen by the rig's fisheyes with known true poses (excaview-calib extrinsics), and printed
// patterns as textures for the other calibration procedures.
//
// What this module promises:
//  - MarkerDecal draws a layout marker with OpenCV's bit pattern, one texel per bit, inside a
//    white margin one bit wide, at the layout's place, size and yaw (calib/ground_markers.h):
//    the simulated cameras see what the layout describes. The site's ground filters it by each
//    pixel's footprint (sim/planar_texture.h), so its edges are anti-aliased.
//  - SimMarkerLayout is a layout around the simulated machine on flat ground, clear of the pit,
//    the cloth and the obstacles, that every simulated camera sees several markers of, and
//    neighbouring cameras share markers of; SimCalibrationPose is a joint pose with the arm
//    raised so that it hides none of them.
//  - BoardDecals lays a marker board (calib/hand_eye.h) face up on the ground: its markers
//    without margins over one white backing, so neighbouring markers closer than a margin do
//    not paint over each other. SimHandEyeBoard, SimHandEyeBoardPose and SimHandEyePoses are a
//    board in front of the machine and arm poses (swing, boom and arm all varied) at each of
//    which the simulated arm RGB-D sensor sees the whole board.
#pragma once

#include <vector>

#include "calib/ground_markers.h"
#include "calib/hand_eye.h"
#include "scene/machine_model.h"
#include "sim/planar_texture.h"
#include "sim/site.h"

namespace excaview::sim {

// Albedo of the printed black and white.
constexpr float kPrintBlack = 0.05f;
constexpr float kPrintWhite = 0.90f;

// `margin_bits`: the white margin drawn around the marker, in bits.
GroundDecal MarkerDecal(const calib::ArucoDictionary& dictionary, const calib::GroundMarker& marker,
                        int margin_bits = 2);
// One decal per layout marker; appended to SiteSpec::decals.
std::vector<GroundDecal> LayoutDecals(const calib::MarkerLayout& layout);

calib::MarkerLayout SimMarkerLayout();
scene::JointAngles SimCalibrationPose();

// The board lying face up with its frame at `base_from_board` (a turn about the vertical and a
// shift on the ground; anything else is not flat on the ground and aborts), with a white
// backing that reaches `margin_m` beyond its markers. Markers first: the first decal wins.
std::vector<GroundDecal> BoardDecals(const calib::MarkerBoard& board, const Eigen::Isometry3d& base_from_board,
                                     double margin_m);

calib::MarkerBoard SimHandEyeBoard();
Eigen::Isometry3d SimHandEyeBoardPose();
std::vector<scene::JointAngles> SimHandEyePoses();

}  // namespace excaview::sim
