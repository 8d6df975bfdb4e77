#include "calib/ocam_model.h"

#include <algorithm>
#include <cstddef>

namespace excaview::calib {
namespace {

// Angular velocity sign of the direct polynomial's ray (rho, z(rho)) about the optical axis:
// incidence = atan2(rho, -z) grows with rho while rho z'(rho) - z(rho) > 0.
double IncidenceGrowth(const std::vector<double>& pol, double rho) {
  double dz = 0.0;
  for (std::size_t i = pol.size(); i-- > 1;) dz = dz * rho + static_cast<double>(i) * pol[i];
  return rho * dz - EvaluatePolynomial(pol, rho);
}

// The largest radius up to rho_limit over which the incidence still grows, to ~1e-9 px.
double MonotonicRadius(const std::vector<double>& pol, double rho_limit) {
  // A step of a quarter pixel cannot skip a turn that matters at pixel scale.
  constexpr double kStep = 0.25;
  if (IncidenceGrowth(pol, 0.0) <= 0.0) return 0.0;
  double good = 0.0;
  while (good < rho_limit) {
    const double next = std::min(good + kStep, rho_limit);
    if (IncidenceGrowth(pol, next) <= 0.0) {
      double bad = next;
      while (bad - good > 1e-9) {
        const double mid = 0.5 * (good + bad);
        (IncidenceGrowth(pol, mid) > 0.0 ? good : bad) = mid;
      }
      return good;
    }
    good = next;
  }
  return rho_limit;
}

}  // namespace

double OCamModel::IncidenceAtRadius(double rho) const {
  return std::atan2(rho, -EvaluatePolynomial(pol, rho));
}

void OCamModel::DeriveMaxIncidence() {
  // Distances from the centre (project pixels: the toolbox's + 0.5) to the nearest borders.
  const double row_room = std::min(xc + 0.5, height - (xc + 0.5));
  const double col_room = std::min(yc + 0.5, width - (yc + 0.5));
  if (pol.empty() || row_room <= 0.0 || col_room <= 0.0) {
    max_incidence_rad = 0.0;
    return;
  }
  // A circle of radius rho reaches rho * |row of the affine map| along each image axis.
  const double rho_in_image =
      std::min(row_room / std::hypot(c, d), col_room / std::hypot(e, 1.0));
  max_incidence_rad = IncidenceAtRadius(MonotonicRadius(pol, rho_in_image));
}

}  // namespace excaview::calib
