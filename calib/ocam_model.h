// The Scaramuzza omnidirectional camera model, exactly as the OCamCalib toolbox defines it.
//
// The toolbox works in its own axes: a pixel is (row, column) counted from 0 at the first pixel's
// centre; a 3D ray is x along rows, y along columns, and the camera looks along -z. This struct
// keeps the toolbox's parameters untouched (so files round-trip bit for bit) and converts at its
// boundary to the project's camera frame (x right, y down, z forward) and pixel convention:
//   toolbox ray (x, y, z) = (y_cam, x_cam, -z_cam);   row = v - 0.5, column = u - 0.5.
//
// Parameter order, as in `calib_results.txt`:
//  - pol (direct polynomial, "ss"): z(rho) = a0 + a1 rho + a2 rho^2 + ... for a pixel at distance
//    rho from the centre (after undoing the affine map); gives pixel -> ray;
//  - invpol (inverse polynomial): rho(theta) = p0 + p1 theta + ... where theta = atan(z / |xy|)
//    is the ray's elevation in toolbox axes; gives ray -> pixel;
//  - centre (xc = row, yc = column); affine c, d, e:  [row - xc; col - yc] = [c d; e 1] [x'; y'];
//  - image height and width.
#pragma once

#include <cmath>
#include <cstddef>
#include <vector>

#include <Eigen/Core>

namespace excaview::calib {

// Horner's scheme with the coefficients lowest order first, the toolbox's order.
inline double EvaluatePolynomial(const std::vector<double>& coeffs, double x) {
  double value = 0.0;
  for (std::size_t i = coeffs.size(); i-- > 0;) value = value * x + coeffs[i];
  return value;
}

struct OCamModel {
  std::vector<double> pol;     // direct polynomial, lowest order first
  std::vector<double> invpol;  // inverse polynomial, lowest order first
  double xc = 0.0;             // centre row (toolbox convention)
  double yc = 0.0;             // centre column (toolbox convention)
  double c = 1.0;
  double d = 0.0;
  double e = 0.0;
  int width = 0;
  int height = 0;
  // Half field of view about the optical axis (radians). Not in the toolbox file: derived from
  // the image and the polynomials by DeriveMaxIncidence(), or set by the rig file.
  double max_incidence_rad = 0.0;

  // Toolbox world2cam with the project's axes. False outside the field of view.
  bool ImgFromCam(const Eigen::Vector3d& p, Eigen::Vector2d* pixel) const {
    // Toolbox axes: x = y_cam, y = x_cam, z = -z_cam.
    const double x = p.y();
    const double y = p.x();
    const double z = -p.z();
    const double norm = std::sqrt(x * x + y * y);
    const double len = std::sqrt(norm * norm + z * z);
    if (len <= 0.0) return false;
    // Incidence from the optical axis (-z in toolbox axes).
    const double incidence = std::atan2(norm, -z);
    if (incidence > max_incidence_rad) return false;
    double row = xc;
    double col = yc;
    if (norm > 0.0) {
      const double theta = std::atan(z / norm);
      const double rho = EvaluatePolynomial(invpol, theta);
      const double xs = x / norm * rho;
      const double ys = y / norm * rho;
      row = xs * c + ys * d + xc;
      col = xs * e + ys + yc;
    }
    *pixel = {col + 0.5, row + 0.5};
    return true;
  }

  // Toolbox cam2world with the project's axes.
  Eigen::Vector3d CamFromImg(const Eigen::Vector2d& pixel) const {
    const double row = pixel.y() - 0.5 - xc;
    const double col = pixel.x() - 0.5 - yc;
    const double inv_det = 1.0 / (c - d * e);
    const double xp = inv_det * (row - d * col);
    const double yp = inv_det * (-e * row + c * col);
    const double rho = std::sqrt(xp * xp + yp * yp);
    const double zp = EvaluatePolynomial(pol, rho);
    return Eigen::Vector3d(yp, xp, -zp).normalized();
  }

  double MaxIncidenceRad() const { return max_incidence_rad; }

  // Radius rho (toolbox pixels, after undoing the affine map) -> incidence angle from the
  // optical axis, through the direct polynomial.
  double IncidenceAtRadius(double rho) const;
  // Sets max_incidence_rad = IncidenceAtRadius(rho_max), where rho_max is the smaller of
  //  - the largest radius whose whole circle lands inside the image rectangle: the affine map
  //    turns the circle of radius rho into an ellipse reaching rho*hypot(c, d) rows and
  //    rho*hypot(e, 1) columns from the centre, and both must fit between the centre and the
  //    nearest border (for c = 1, d = e = 0 this is the inscribed circle about the centre);
  //  - the radius where the direct polynomial's ray stops turning away from the axis
  //    (d incidence / d rho > 0, i.e. rho z'(rho) - z(rho) > 0), so every in-view ray has one
  //    pixel.
  // So every ray within max_incidence_rad images inside the picture; the price is that the
  // corners of a camera whose image circle is cropped by the sensor count as out of view. A rig
  // file that wants them sets max_incidence_rad itself. 0 if the centre is not inside the image.
  void DeriveMaxIncidence();
};

}  // namespace excaview::calib
