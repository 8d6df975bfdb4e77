// Fidelity of the renderer against the simulator's ground truth (seed 000 §3.3.2 and more).
//
// All measures are taken in one bird's-eye view (orthographic, top down) at one instant of
// the digging cycle:
//  - arm-occluded area A: pixels where the conventional image shows the arm instead of the
//    ground (conventional render from the real camera images differs from the same render from
//    images in which the arm is invisible);
//  - recoverable R: pixels of A whose ground point at least one camera sees past the true
//    machine (ray against the real visual meshes);
//  - restored: pixels of A that the proposed image shows as an unobstructed camera would (it
//    matches the proposed render from arm-free images, and is not black);
//  - remnants: pixels of A where the proposed image still shows the arm;
//  - NCC of proposed and true image over flat ground that every camera seeing it sees without
//    an obstacle in the way and outside A.
#pragma once

#include <opencv2/core.hpp>

#include "absl/status/statusor.h"
#include "scene/renderer.h"
#include "sim/simulator.h"

namespace excaview::sim {

struct FidelityOptions {
  double time_s = 4.0;
  int size_px = 800;
  double metres_per_pixel = 0.02;
  // Two renders "differ" at a pixel when a channel differs by more than this (0..255).
  int difference_threshold = 40;
  // The proposed render to judge; kConventional turns arm removal off (for the test that
  // must fail then).
  scene::RenderMode judged_mode = scene::RenderMode::kProposed;
  // The dome's ground is flat: where the true ground is a pit no dome method can restore it
  // (that is the RGB-D mesh's job), so pit pixels are left out of A unless this is false.
  bool exclude_pit = true;
  // How the renders take the dome's colours (kTexture needs a renderer built with one).
  scene::DomeSampling dome = scene::DomeSampling::kCameras;
};

struct FidelityReport {
  long occluded_px = 0;      // |A|
  long recoverable_px = 0;   // |R|
  long restored_px = 0;      // restored within A
  long restored_recoverable_px = 0;  // restored within R
  long remnant_px = 0;
  double recovered_share_of_occluded = 0.0;     // restored / A  (the paper's 69.4 % measure)
  double recovered_share_of_recoverable = 0.0;  // restored in R / R
  double remnant_share = 0.0;                   // remnants / A
  long ncc_px = 0;
  double ncc = 0.0;
  // Adds another instant's counts (shares are recomputed; images and NCC are kept).
  void Accumulate(const FidelityReport& other);
  void UpdateShares();
  // Images for inspection.
  cv::Mat conventional, proposed, truth, occluded_mask;
};

absl::StatusOr<FidelityReport> EvaluateFidelity(const Simulator& sim, const scene::Renderer& renderer,
                                                const FidelityOptions& options);

// Normalised cross-correlation of the grey values of two RGB8 images over `mask` (CV_8U != 0).
double MaskedNcc(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask, long* count);

}  // namespace excaview::sim
