// Reading and writing calibration files.
//
// Every reader returns a clear error naming the file (and the line, for text formats) instead of
// a half-filled model: a truncated file, a missing field or a number that does not parse is an
// error, never a default.
#pragma once

#include <filesystem>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "calib/kannala_brandt_model.h"
#include "calib/ocam_model.h"

namespace excaview::calib {

// The OCamCalib toolbox's `calib_results.txt`: comment lines start with '#', then the direct
// polynomial (count, coefficients), inverse polynomial (count, coefficients), centre (row,
// column), affine c d e, image height and width. max_incidence_rad is derived after reading.
absl::StatusOr<OCamModel> ReadOCamCalib(const std::filesystem::path& path);
absl::Status WriteOCamCalib(const OCamModel& model, const std::filesystem::path& path);

// OpenCV FileStorage YAML with `camera_matrix` (3x3), `dist_coeffs` (4 values) and `resolution`
// (width, height), as cv::fisheye calibrations are commonly stored.
absl::StatusOr<KannalaBrandtModel> ReadOpenCvFisheyeYaml(const std::filesystem::path& path);
// Writes exactly what ReadOpenCvFisheyeYaml reads (OpenCV's pixel convention in
// camera_matrix): reading it back gives the same model. An incomplete model (no focal length
// or size) is InvalidArgument; a path that is a directory or cannot be written,
// PermissionDenied.
absl::Status WriteOpenCvFisheyeYaml(const KannalaBrandtModel& model, const std::filesystem::path& path);

// Builds an OCam model that images `fov_deg` (full angle) into a circle of `circle_radius_px`
// about the image centre (toolbox xc = height/2 - 0.5, yc = width/2 - 0.5; c = 1, d = e = 0),
// approximating the ideal equidistant lens rho = k * incidence, k = radius / (fov / 2), with the
// toolbox's two polynomials fitted the way the toolbox does:
//  - direct: z(rho) = a0 + a2 rho^2 + a3 rho^3 + ... (a1 = 0), least squares on rho in
//    [0, radius] weighted so that it minimises the ray's deviation from equidistance in pixels;
//    the lowest degree >= 4 (at most 8) that is equidistant to 0.05 px;
//  - inverse: rho(theta) by least squares on samples of the direct polynomial out to slightly
//    beyond the circle and the inscribed circle; the lowest degree with a pixel -> ray -> pixel
//    error under 0.01 px (findinvpoly's rule).
// max_incidence_rad = fov / 2. Used for the simulated rig. The arguments are the program's own
// constants: width, height > 0, 0 < fov_deg < 360 and circle_radius_px > 0, else it aborts
// with a message.
OCamModel MakeEquidistantOCam(int width, int height, double fov_deg, double circle_radius_px);

}  // namespace excaview::calib
