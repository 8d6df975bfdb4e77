#include "scene/dome.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"

namespace excaview::scene {
namespace {

struct Ring {
  double radius;  // distance from the swing axis
  double z;
  int count;      // vertices on the ring; 1 for the centre and the apex
};

// Ground rings for a spacing scale `s` (spacing at the centre).
std::vector<Ring> GroundRings(const DomeOptions& o, double s) {
  std::vector<Ring> rings;
  rings.push_back({0.0, 0.0, 1});
  const double rg = o.ground_radius_m;
  const double slope = (o.outer_ratio - 1.0) / rg;  // spacing(r) = s * (1 + slope * r)
  double r = 0.0;
  while (true) {
    r += s * (1.0 + slope * r);
    if (r >= rg - 0.5 * s * (1.0 + slope * rg)) break;
    const double spacing = s * (1.0 + slope * r);
    rings.push_back({r, 0.0, std::max(6, static_cast<int>(std::ceil(2.0 * M_PI * r / spacing)))});
  }
  const double spacing = s * (1.0 + slope * rg);
  rings.push_back({rg, 0.0, std::max(6, static_cast<int>(std::ceil(2.0 * M_PI * rg / spacing)))});
  return rings;
}

// Wall rings (rim excluded) for a spacing `s` along the sphere.
std::vector<Ring> WallRings(const DomeOptions& o, double s) {
  const double R = o.radius_m;
  const double rg = o.ground_radius_m;
  const double h = std::sqrt(std::max(0.0, R * R - rg * rg));
  const double phi0 = std::asin(-h / R);  // elevation of the rim seen from the sphere centre
  const int steps = std::max(2, static_cast<int>(std::ceil(R * (M_PI / 2 - phi0) / s)));
  std::vector<Ring> rings;
  for (int i = 1; i < steps; ++i) {
    const double phi = phi0 + (M_PI / 2 - phi0) * i / steps;
    const double radius = R * std::cos(phi);
    rings.push_back({radius, h + R * std::sin(phi),
                     std::max(6, static_cast<int>(std::ceil(2.0 * M_PI * radius / s)))});
  }
  rings.push_back({0.0, h + R, 1});
  return rings;
}

size_t CountVertices(const std::vector<Ring>& rings) {
  size_t n = 0;
  for (const Ring& r : rings) n += r.count;
  return n;
}

// Finds the spacing that gives about `target` vertices (count falls monotonically with spacing).
template <typename MakeRings>
double SolveSpacing(MakeRings make, double target, double lo, double hi) {
  for (int it = 0; it < 60; ++it) {
    const double mid = std::sqrt(lo * hi);
    if (static_cast<double>(CountVertices(make(mid))) > target) lo = mid; else hi = mid;
  }
  return hi;
}

// Joins ring a (first index ia, count na) to ring b by advancing along whichever ring's next
// vertex comes first in angle: a strip of triangles without slivers across the seam.
void Zip(std::uint32_t ia, int na, double phase_a, std::uint32_t ib, int nb, double phase_b,
         std::vector<std::uint32_t>* out) {
  auto angle = [](int k, int n, double phase) { return (k + phase) * 2.0 * M_PI / n; };
  if (na == 1 || nb == 1) {
    const bool a_single = na == 1;
    const std::uint32_t apex = a_single ? ia : ib;
    const std::uint32_t first = a_single ? ib : ia;
    const int n = a_single ? nb : na;
    for (int k = 0; k < n; ++k) {
      const std::uint32_t v0 = first + k;
      const std::uint32_t v1 = first + (k + 1) % n;
      out->insert(out->end(), {apex, v0, v1});
    }
    return;
  }
  int ka = 0, kb = 0;
  while (ka < na || kb < nb) {
    const double next_a = angle(ka + 1, na, phase_a);
    const double next_b = angle(kb + 1, nb, phase_b);
    const std::uint32_t a0 = ia + ka % na, b0 = ib + kb % nb;
    if (kb >= nb || (ka < na && next_a <= next_b)) {
      out->insert(out->end(), {a0, ia + (ka + 1) % na, b0});
      ++ka;
    } else {
      out->insert(out->end(), {a0, ib + (kb + 1) % nb, b0});
      ++kb;
    }
  }
}

}  // namespace

absl::StatusOr<DomeMesh> DomeMesh::Build(const DomeOptions& o) {
  if (!(o.ground_radius_m > 0.0) || !(o.radius_m >= o.ground_radius_m)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "dome: need 0 < ground_radius_m <= radius_m, got ground_radius_m=", o.ground_radius_m,
        " radius_m=", o.radius_m));
  }
  if (o.target_vertices < 1000 || o.target_vertices > 20000000) {
    return absl::InvalidArgumentError(absl::StrCat(
        "dome: target_vertices must be in [1000, 20000000], got ", o.target_vertices));
  }
  if (!(o.ground_share > 0.05 && o.ground_share < 0.99) || !(o.outer_ratio >= 1.0)) {
    return absl::InvalidArgumentError("dome: ground_share must be in (0.05, 0.99), outer_ratio >= 1");
  }

  const double ground_target = o.target_vertices * o.ground_share;
  const double s_ground = SolveSpacing([&](double s) { return GroundRings(o, s); }, ground_target,
                                       1e-4, o.ground_radius_m);
  const double s_wall = SolveSpacing([&](double s) { return WallRings(o, s); },
                                     o.target_vertices - ground_target, 1e-4, o.radius_m);
  std::vector<Ring> rings = GroundRings(o, s_ground);
  const size_t num_ground_rings = rings.size();
  for (const Ring& r : WallRings(o, s_wall)) rings.push_back(r);

  DomeMesh mesh;
  mesh.options = o;
  std::vector<std::uint32_t> first(rings.size());
  std::vector<double> phase(rings.size());
  for (size_t i = 0; i < rings.size(); ++i) {
    first[i] = static_cast<std::uint32_t>(mesh.positions.size());
    // Alternate half-step phases so neighbouring rings interleave.
    phase[i] = (i % 2) * 0.5;
    for (int k = 0; k < rings[i].count; ++k) {
      const double a = (k + phase[i]) * 2.0 * M_PI / rings[i].count;
      mesh.positions.emplace_back(static_cast<float>(rings[i].radius * std::cos(a)),
                                  static_cast<float>(rings[i].radius * std::sin(a)),
                                  static_cast<float>(rings[i].z));
    }
    if (i + 1 == num_ground_rings) mesh.num_ground_vertices = static_cast<std::uint32_t>(mesh.positions.size());
  }
  for (size_t i = 0; i + 1 < rings.size(); ++i) {
    Zip(first[i], rings[i].count, phase[i], first[i + 1], rings[i + 1].count, phase[i + 1],
        &mesh.indices);
    if (i + 2 == num_ground_rings) mesh.num_ground_triangles = static_cast<std::uint32_t>(mesh.indices.size() / 3);
  }
  return mesh;
}

}  // namespace excaview::scene
