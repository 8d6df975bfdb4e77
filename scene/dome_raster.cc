#include "scene/dome_raster.h"

#if defined(__SSE4_1__)
#include <immintrin.h>
#endif
// GCC and Clang compile single functions for AVX2 (target attribute) and tell at run time
// whether the CPU has it.
#if defined(__SSE4_1__) && defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define EXCAVIEW_RASTER_AVX2 1
#else
#define EXCAVIEW_RASTER_AVX2 0
#endif

#include <algorithm>
#include <cmath>
#include <limits>

#include <tbb/parallel_for.h>

namespace excaview::scene {
namespace {

constexpr int kSubpixelBits = 8;  // vertices snap to 1/256 px
constexpr float kSubpixel = 1 << kSubpixelBits;
// Pixels beyond the view this far still rasterise exactly: fixed-point coordinates stay
// below 2^22, edge-function products below 2^45.
constexpr float kGuardBandPx = 4096.0f;
constexpr float kNearM = 1e-3f;  // a pinhole's near plane: dome points closer than 1 mm are not drawn
constexpr size_t kChunkTriangles = 8192;
// Projected::outside: where a vertex lies beyond the near plane or the guard band.
constexpr std::uint32_t kOutsideNear = 1u << 0, kOutsideLeft = 1u << 1, kOutsideRight = 1u << 2,
                        kOutsideTop = 1u << 3, kOutsideBottom = 1u << 4;
constexpr std::uint32_t kOutsideBand = kOutsideLeft | kOutsideRight | kOutsideTop | kOutsideBottom;

// std::lround of a fixed-point coordinate inside the guard band, inline: lround is a library
// call, and every vertex of a dense mesh is snapped. In double a float plus a half is exact
// (but for values under 2^-30, whose sum rounds to no other integer), so truncating the sum
// rounds halves away from zero as lround does.
inline std::int32_t RoundToFixed(float x) {
  return static_cast<std::int32_t>(static_cast<double>(x) + (x < 0.0f ? -0.5 : 0.5));
}

#if EXCAVIEW_RASTER_AVX2
// A narrow triangle's rows in the band, eight pixels at a time: a box under 8 pixels wide
// (ScanBand's narrow32 case) is then one vector per row instead of two. The same integer
// tests and float operations as the four-wide loop (no FMA: the target leaves it out, so
// mul and add round as there), hence the same pixels and depths. Compiled for AVX2 alone
// and called only where the CPU has it: the rest of the program keeps its instruction set
// and the types it shares across files (nothing here is a template instantiated for both).
__attribute__((target("avx2"))) void NarrowRowsAvx2(const std::int64_t e_row[3], const std::int64_t step_x[3],
                                                    const std::int64_t step_y[3], int x0, int y0, int y1,
                                                    float depth_a, float depth_b, float depth_c, std::uint32_t triangle,
                                                    std::uint32_t* triangles, float* nearness, int width) {
  const __m256i lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7), zero = _mm256_setzero_si256();
  __m256i e[3], sy[3];
  for (int i = 0; i < 3; ++i) {
    e[i] = _mm256_add_epi32(_mm256_set1_epi32(static_cast<std::int32_t>(e_row[i])),
                            _mm256_mullo_epi32(lanes, _mm256_set1_epi32(static_cast<std::int32_t>(step_x[i]))));
    sy[i] = _mm256_set1_epi32(static_cast<std::int32_t>(step_y[i]));
  }
  const __m256 along = _mm256_mul_ps(_mm256_set1_ps(depth_a),
                                     _mm256_add_ps(_mm256_cvtepi32_ps(_mm256_add_epi32(_mm256_set1_epi32(x0), lanes)),
                                                   _mm256_set1_ps(0.5f)));
  const __m256i id = _mm256_set1_epi32(static_cast<int>(triangle));
  for (int y = y0; y <= y1; ++y) {
    const float row_depth = depth_b * (y + 0.5f) + depth_c;
    const size_t first = static_cast<size_t>(y) * width + x0;
    // Lanes past the box need no mask: no pixel centre outside it is inside all edges. Up
    // to 7 px past it the edge functions still fit 32 bits (corners within 2^14 of each
    // other: each product stays under 2^28.2).
    const __m256i in = _mm256_and_si256(_mm256_and_si256(_mm256_cmpgt_epi32(e[0], zero), _mm256_cmpgt_epi32(e[1], zero)),
                                        _mm256_cmpgt_epi32(e[2], zero));
    const __m256 d = _mm256_add_ps(along, _mm256_set1_ps(row_depth));
    const __m256 n = _mm256_loadu_ps(nearness + first);
    const __m256 win = _mm256_and_ps(_mm256_castsi256_ps(in), _mm256_cmp_ps(d, n, _CMP_GT_OQ));
    _mm256_storeu_ps(nearness + first, _mm256_blendv_ps(n, d, win));
    const __m256i t = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(triangles + first));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(triangles + first), _mm256_blendv_epi8(t, id, _mm256_castps_si256(win)));
    for (int i = 0; i < 3; ++i) e[i] = _mm256_add_epi32(e[i], sy[i]);
  }
}
#endif

}  // namespace

bool DomeRaster::CpuHasAvx2() {
#if EXCAVIEW_RASTER_AVX2
  static const bool has = __builtin_cpu_supports("avx2");
  return has;
#else
  return false;
#endif
}

inline DomeRaster::Projected DomeRaster::Project(const Eigen::Vector3f& p) const {
  Projected q{0.0f, 0.0f, 0.0f, 0, 0, 0u};
  if (pinhole_) {
    const float inv_z = 1.0f / p.z();
    q.u = focal_ * p.x() * inv_z + cx_;
    q.v = focal_ * p.y() * inv_z + cy_;
    q.nearness = inv_z;  // affine in the image for a pinhole
  } else {
    q.u = p.x() / metres_per_pixel_ + cx_;
    q.v = p.y() / metres_per_pixel_ + cy_;
    q.nearness = -p.z();
  }
  const float g = kGuardBandPx;
  // Behind the eye the image is meaningless; such triangles are clipped.
  q.outside = (p.z() < (pinhole_ ? kNearM : 0.0f) ? kOutsideNear : 0u) | (q.u < -g ? kOutsideLeft : 0u) |
              (q.u > width_ + g ? kOutsideRight : 0u) | (q.v < -g ? kOutsideTop : 0u) |
              (q.v > height_ + g ? kOutsideBottom : 0u);
  // Fixed point holds only the guard band.
  if (q.outside == 0) {
    q.x = RoundToFixed(q.u * kSubpixel);
    q.y = RoundToFixed(q.v * kSubpixel);
  }
  return q;
}

bool DomeRaster::Covers(const Setup& s, int x, int y) {
  const std::int64_t px = static_cast<std::int64_t>(x) * 256 + 128, py = static_cast<std::int64_t>(y) * 256 + 128;
  for (int i = 0; i < 3; ++i) {
    const int j = (i + 1) % 3;
    const std::int64_t dx = s.x[j] - s.x[i], dy = s.y[j] - s.y[i];
    const bool tie_inside = dy > 0 || (dy == 0 && dx < 0);
    if (dx * (py - s.y[i]) - dy * (px - s.x[i]) + (tie_inside ? 1 : 0) <= 0) return false;
  }
  return true;
}

void DomeRaster::AddSetup(const Eigen::Vector3f p[3], std::uint32_t triangle, bool front_only, ChunkOutput* out) const {
  Projected q[3];
  for (int i = 0; i < 3; ++i) {
    q[i] = Project(p[i]);
    // A clipped piece's corners lie on the guard band's planes, where rounding may put them a
    // hair outside: snap them all the same.
    q[i].x = RoundToFixed(q[i].u * kSubpixel);
    q[i].y = RoundToFixed(q[i].v * kSubpixel);
  }
  const Projected* c[3] = {&q[0], &q[1], &q[2]};
  AddProjected(c, triangle, front_only, out);
}

void DomeRaster::AddProjected(const Projected* c[3], std::uint32_t triangle, bool front_only, ChunkOutput* out) const {
  Setup s;
  for (int i = 0; i < 3; ++i) {
    s.x[i] = c[i]->x;
    s.y[i] = c[i]->y;
  }
  // Pixel x covers its centre at x * 256 + 128; the bounds first, since most triangles of a
  // dense mesh seen from afar have no pixel centre in their box.
  const std::int32_t min_x = std::min({s.x[0], s.x[1], s.x[2]}), max_x = std::max({s.x[0], s.x[1], s.x[2]});
  const std::int32_t min_y = std::min({s.y[0], s.y[1], s.y[2]}), max_y = std::max({s.y[0], s.y[1], s.y[2]});
  // ceil((lo - 128) / 256) and floor((hi - 128) / 256) in integers (>> rounds down).
  s.x0 = std::max(0, (min_x - 128 + 255) >> kSubpixelBits);
  s.x1 = std::min(width_ - 1, (max_x - 128) >> kSubpixelBits);
  s.y0 = std::max(0, (min_y - 128 + 255) >> kSubpixelBits);
  s.y1 = std::min(height_ - 1, (max_y - 128) >> kSubpixelBits);
  if (s.x0 > s.x1 || s.y0 > s.y1) return;
  const std::int64_t area2 = static_cast<std::int64_t>(s.x[1] - s.x[0]) * (s.y[2] - s.y[0]) -
                             static_cast<std::int64_t>(s.x[2] - s.x[0]) * (s.y[1] - s.y[0]);
  if (area2 == 0) return;  // seen edge-on: covers no pixel centre
  // Counter-clockwise seen from the eye is clockwise in the image, whose y runs down: a
  // negative area.
  if (front_only && area2 > 0) return;
  int order[3] = {0, 1, 2};
  if (area2 < 0) {  // both faces count: turn every triangle the same way round
    std::swap(s.x[1], s.x[2]);
    std::swap(s.y[1], s.y[2]);
    std::swap(order[1], order[2]);
  }
  // A triangle whose box holds a few pixel centres often covers none of them, and one that
  // does covers one or two: test those here (the same edge functions and tie rule as
  // ScanBand) and keep the covered centres with the nearness interpolated there.
  const bool few_centres = (s.x1 - s.x0 + 1) * (s.y1 - s.y0 + 1) <= kSplatMaxCentres;
  if (few_centres && !reference_scan_ && max_x - min_x <= kSplatMaxExtent && max_y - min_y <= kSplatMaxExtent) {
    // Relative to corner 0 every term stays below 2^26.
    std::int32_t dx[3], dy[3], tie[3], rx[3], ry[3];
    for (int i = 0; i < 3; ++i) {
      const int j = (i + 1) % 3;
      dx[i] = s.x[j] - s.x[i];
      dy[i] = s.y[j] - s.y[i];
      tie[i] = dy[i] > 0 || (dy[i] == 0 && dx[i] < 0) ? 1 : 0;
      rx[i] = s.x[i] - s.x[0];
      ry[i] = s.y[i] - s.y[0];
    }
    // Edge i's function at a point is twice the area it spans with that edge: the weight of
    // the corner opposite, times twice the triangle's area. Nearness is affine in the image,
    // so weighting the corners' values this way gives it exactly at the point.
    const float n0 = c[order[0]]->nearness, n1 = c[order[1]]->nearness, n2 = c[order[2]]->nearness;
    const float inv_area2 = 1.0f / static_cast<float>(area2 < 0 ? -area2 : area2);
#if defined(__SSE4_1__)
    // The box's centres in the four lanes, without a branch per centre: whether a tiny
    // triangle covers one is a coin toss the branch predictor loses. Lane l is centre
    // (x0 + l % w, y0 + l / w) of a box w wide.
    alignas(16) static constexpr std::int32_t kLaneX[5][4] = {{}, {0, 0, 0, 0}, {0, 1, 0, 1}, {0, 1, 2, 0}, {0, 1, 2, 3}};
    alignas(16) static constexpr std::int32_t kLaneY[5][4] = {{}, {0, 1, 2, 3}, {0, 0, 1, 1}, {0, 0, 0, 1}, {0, 0, 0, 0}};
    const int w = s.x1 - s.x0 + 1, centres = w * (s.y1 - s.y0 + 1);
    const __m128i lx = _mm_load_si128(reinterpret_cast<const __m128i*>(kLaneX[w]));
    const __m128i ly = _mm_load_si128(reinterpret_cast<const __m128i*>(kLaneY[w]));
    const __m128i px = _mm_add_epi32(_mm_slli_epi32(lx, kSubpixelBits), _mm_set1_epi32(s.x0 * 256 + 128 - s.x[0]));
    const __m128i py = _mm_add_epi32(_mm_slli_epi32(ly, kSubpixelBits), _mm_set1_epi32(s.y0 * 256 + 128 - s.y[0]));
    __m128i e[3];
    __m128i inside = _mm_cmpgt_epi32(_mm_set1_epi32(centres), _mm_setr_epi32(0, 1, 2, 3));
    for (int i = 0; i < 3; ++i) {
      e[i] = _mm_sub_epi32(_mm_mullo_epi32(_mm_set1_epi32(dx[i]), _mm_sub_epi32(py, _mm_set1_epi32(ry[i]))),
                           _mm_mullo_epi32(_mm_set1_epi32(dy[i]), _mm_sub_epi32(px, _mm_set1_epi32(rx[i]))));
      inside = _mm_and_si128(inside, _mm_cmpgt_epi32(_mm_add_epi32(e[i], _mm_set1_epi32(tie[i])), _mm_setzero_si128()));
    }
    int mask = _mm_movemask_ps(_mm_castsi128_ps(inside));
    if (mask == 0) return;
    alignas(16) float nearness[4];
    _mm_store_ps(nearness, _mm_mul_ps(_mm_add_ps(_mm_add_ps(_mm_mul_ps(_mm_cvtepi32_ps(e[1]), _mm_set1_ps(n0)),
                                                            _mm_mul_ps(_mm_cvtepi32_ps(e[2]), _mm_set1_ps(n1))),
                                                 _mm_mul_ps(_mm_cvtepi32_ps(e[0]), _mm_set1_ps(n2))),
                                      _mm_set1_ps(inv_area2)));
    for (; mask != 0; mask &= mask - 1) {
      const int l = __builtin_ctz(static_cast<unsigned>(mask));
      out->splats.push_back({s.x0 + kLaneX[w][l], s.y0 + kLaneY[w][l], nearness[l], triangle});
    }
#else
    for (int y = s.y0; y <= s.y1; ++y) {
      const std::int32_t py = y * 256 + 128 - s.y[0];
      for (int x = s.x0; x <= s.x1; ++x) {
        const std::int32_t px = x * 256 + 128 - s.x[0];
        std::int32_t e[3];
        for (int i = 0; i < 3; ++i) e[i] = dx[i] * (py - ry[i]) - dy[i] * (px - rx[i]);
        if (e[0] + tie[0] <= 0 || e[1] + tie[1] <= 0 || e[2] + tie[2] <= 0) continue;
        const float nearness = (static_cast<float>(e[1]) * n0 + static_cast<float>(e[2]) * n1 + static_cast<float>(e[0]) * n2) * inv_area2;
        out->splats.push_back({x, y, nearness, triangle});
      }
    }
#endif
    return;
  }
  if (few_centres) {
    bool covers = false;
    for (int y = s.y0; y <= s.y1 && !covers; ++y) {
      for (int x = s.x0; x <= s.x1 && !covers; ++x) covers = Covers(s, x, y);
    }
    if (!covers) return;
  }
  const Projected& a0 = *c[order[0]];
  const Projected& a1 = *c[order[1]];
  const Projected& a2 = *c[order[2]];
  // nearness = a u + b v + c through the three corners.
  const double du1 = a1.u - a0.u, dv1 = a1.v - a0.v, du2 = a2.u - a0.u, dv2 = a2.v - a0.v;
  const double det = du1 * dv2 - du2 * dv1;
  if (std::abs(det) < 1e-12) return;
  const double dn1 = a1.nearness - a0.nearness, dn2 = a2.nearness - a0.nearness;
  const double a = (dn1 * dv2 - dn2 * dv1) / det;
  const double b = (du1 * dn2 - du2 * dn1) / det;
  s.depth_a = static_cast<float>(a);
  s.depth_b = static_cast<float>(b);
  s.depth_c = static_cast<float>(a0.nearness - a * a0.u - b * a0.v);
  s.triangle = triangle;
  out->setups.push_back(s);
}

void DomeRaster::AddClipped(const Eigen::Vector3f p[3], std::uint32_t triangle, bool front_only, ChunkOutput* out) const {
  // Planes (n . p + d >= 0 inside) in the view frame: in front of the eye and inside the guard
  // band on each side.
  struct Plane { Eigen::Vector3f n; float d; };
  const float g = kGuardBandPx;
  Plane planes[5];
  int num_planes = 0;
  if (pinhole_) {
    planes[num_planes++] = {{0, 0, 1}, -kNearM};
    planes[num_planes++] = {{focal_, 0, cx_ + g}, 0};              // u >= -g
    planes[num_planes++] = {{-focal_, 0, width_ + g - cx_}, 0};    // u <= width + g
    planes[num_planes++] = {{0, focal_, cy_ + g}, 0};              // v >= -g
    planes[num_planes++] = {{0, -focal_, height_ + g - cy_}, 0};   // v <= height + g
  } else {
    planes[num_planes++] = {{0, 0, 1}, 0};
    planes[num_planes++] = {{1, 0, 0}, (cx_ + g) * metres_per_pixel_};
    planes[num_planes++] = {{-1, 0, 0}, (width_ + g - cx_) * metres_per_pixel_};
    planes[num_planes++] = {{0, 1, 0}, (cy_ + g) * metres_per_pixel_};
    planes[num_planes++] = {{0, -1, 0}, (height_ + g - cy_) * metres_per_pixel_};
  }
  Eigen::Vector3f poly[3 + 5], next[3 + 5];
  int n = 3;
  for (int i = 0; i < 3; ++i) poly[i] = p[i];
  for (int k = 0; k < num_planes && n > 0; ++k) {
    int m = 0;
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector3f& a = poly[i];
      const Eigen::Vector3f& b = poly[(i + 1) % n];
      const float da = planes[k].n.dot(a) + planes[k].d, db = planes[k].n.dot(b) + planes[k].d;
      if (da >= 0) next[m++] = a;
      if ((da >= 0) != (db >= 0)) next[m++] = a + (b - a) * (da / (da - db));
    }
    n = m;
    std::copy(next, next + n, poly);
  }
  for (int i = 1; i + 1 < n; ++i) {
    const Eigen::Vector3f piece[3] = {poly[0], poly[i], poly[i + 1]};
    AddSetup(piece, triangle, front_only, out);
  }
}

void DomeRaster::ScanBand(int band) {
  const int row0 = band * kBandRows, row1 = std::min(height_, row0 + kBandRows) - 1;
  for (std::uint32_t k = band_start_[band]; k < band_start_[band + 1]; ++k) {
    const Setup& s = *band_items_[k];
    const int y0 = std::max(s.y0, row0), y1 = std::min(s.y1, row1);
    // Edge i runs from corner i to corner i + 1; inside is E > 0, and on the edge itself the
    // top-left rule (E == 0 counts for edges going down, or left along a row) hands each
    // shared edge's pixels to exactly one of its two triangles. Covers() is the same test for
    // one pixel; this steps it along rows.
    std::int64_t e_row[3], step_x[3], step_y[3];
    const std::int64_t px0 = static_cast<std::int64_t>(s.x0) * 256 + 128, py0 = static_cast<std::int64_t>(y0) * 256 + 128;
    for (int i = 0; i < 3; ++i) {
      const int j = (i + 1) % 3;
      const std::int64_t dx = s.x[j] - s.x[i], dy = s.y[j] - s.y[i];
      const bool tie_inside = dy > 0 || (dy == 0 && dx < 0);
      e_row[i] = dx * (py0 - s.y[i]) - dy * (px0 - s.x[i]) + (tie_inside ? 1 : 0);
      step_x[i] = -dy * 256;
      step_y[i] = dx * 256;
    }
    // A wide triangle leaves much of its box empty: its rows are cut to the pixels inside all
    // three edges first, and only the depth test runs per pixel.
    const bool spans = !reference_scan_ && s.x1 - s.x0 + 1 >= kSpanMinWidth;
#if defined(__SSE4_1__)
    // A narrow triangle whose corners lie within 2^14 (1/256 px) of each other keeps its edge
    // functions below 2^30 over its box: they fit 32-bit lanes. Its rows are read and written
    // in whole vectors, so the last must end inside the view's row (lanes past the box keep
    // their values: the band's rows are this thread's alone).
    const bool narrow32 =
        !spans && !reference_scan_ && s.x0 + ((s.x1 - s.x0 + 4) & ~3) <= width_ &&
        std::max({s.x[0], s.x[1], s.x[2]}) - std::min({s.x[0], s.x[1], s.x[2]}) <= (1 << 14) &&
        std::max({s.y[0], s.y[1], s.y[2]}) - std::min({s.y[0], s.y[1], s.y[2]}) <= (1 << 14);
#endif
#if EXCAVIEW_RASTER_AVX2
    // Under 8 pixels wide (not spans): all its rows in one vector each, when the vector ends
    // inside the view's row.
    if (narrow32 && avx2_ && s.x0 + 8 <= width_) {
      NarrowRowsAvx2(e_row, step_x, step_y, s.x0, y0, y1, s.depth_a, s.depth_b, s.depth_c, s.triangle, triangle_.data(),
                     nearness_.data(), width_);
      continue;
    }
#endif
    for (int y = y0; y <= y1; ++y) {
      const float row_depth = s.depth_b * (y + 0.5f) + s.depth_c;
      std::uint32_t* tri = triangle_.data() + static_cast<size_t>(y) * width_;
      float* near = nearness_.data() + static_cast<size_t>(y) * width_;
      if (spans) {
        // E_i(x0 + k) = e_row[i] + k step_x[i] > 0 for k in [lo, hi], exactly.
        std::int64_t lo = 0, hi = s.x1 - s.x0;
        for (int i = 0; i < 3 && lo <= hi; ++i) {
          const std::int64_t e = e_row[i], sx = step_x[i];
          if (sx > 0) {
            if (e <= 0) lo = std::max(lo, -e / sx + 1);
          } else if (sx < 0) {
            if (e <= 0) hi = -1;
            else hi = std::min(hi, (e - 1) / -sx);
          } else if (e <= 0) {
            hi = -1;
          }
        }
        for (int i = 0; i < 3; ++i) e_row[i] += step_y[i];
        if (lo > hi) continue;
        int x = s.x0 + static_cast<int>(lo);
        const int x_end = s.x0 + static_cast<int>(hi);
#if defined(__SSE4_1__)
        // Four pixels at a time, the same float operations as one at a time.
        const __m128 da = _mm_set1_ps(s.depth_a), rd = _mm_set1_ps(row_depth), half = _mm_set1_ps(0.5f);
        const __m128i id = _mm_set1_epi32(static_cast<int>(s.triangle));
        for (; x + 3 <= x_end; x += 4) {
          const __m128 px = _mm_add_ps(_mm_cvtepi32_ps(_mm_add_epi32(_mm_set1_epi32(x), _mm_setr_epi32(0, 1, 2, 3))), half);
          const __m128 d = _mm_add_ps(_mm_mul_ps(da, px), rd);
          const __m128 n = _mm_loadu_ps(near + x);
          const __m128 win = _mm_cmpgt_ps(d, n);
          _mm_storeu_ps(near + x, _mm_blendv_ps(n, d, win));
          const __m128i t = _mm_loadu_si128(reinterpret_cast<const __m128i*>(tri + x));
          _mm_storeu_si128(reinterpret_cast<__m128i*>(tri + x), _mm_blendv_epi8(t, id, _mm_castps_si128(win)));
        }
#endif
        for (; x <= x_end; ++x) {
          const float d = s.depth_a * (x + 0.5f) + row_depth;
          if (d > near[x]) {
            near[x] = d;
            tri[x] = s.triangle;
          }
        }
        continue;
      }
#if defined(__SSE4_1__)
      if (narrow32) {
        // Four pixels at a time (the tests and float operations of the loop below): the
        // triangles of a dense mesh seen from near, a few pixels across, are most of what
        // takes this path, and a branch-free pixel loop spends its time on one pixel's tests.
        const __m128 da = _mm_set1_ps(s.depth_a), rd = _mm_set1_ps(row_depth), half = _mm_set1_ps(0.5f);
        const __m128i id = _mm_set1_epi32(static_cast<int>(s.triangle));
        const __m128i lanes = _mm_setr_epi32(0, 1, 2, 3), zero = _mm_setzero_si128();
        __m128i e[3], step4[3];
        for (int i = 0; i < 3; ++i) {
          const __m128i sx = _mm_set1_epi32(static_cast<std::int32_t>(step_x[i]));
          e[i] = _mm_add_epi32(_mm_set1_epi32(static_cast<std::int32_t>(e_row[i])), _mm_mullo_epi32(lanes, sx));
          step4[i] = _mm_slli_epi32(sx, 2);
        }
        for (int x = s.x0; x <= s.x1; x += 4) {
          // Lanes past the box need no mask: no pixel centre outside it is inside all edges.
          const __m128i xs = _mm_add_epi32(_mm_set1_epi32(x), lanes);
          __m128i in = _mm_cmpgt_epi32(e[0], zero);
          for (int i = 0; i < 3; ++i) {
            if (i > 0) in = _mm_and_si128(in, _mm_cmpgt_epi32(e[i], zero));
            e[i] = _mm_add_epi32(e[i], step4[i]);
          }
          const __m128 d = _mm_add_ps(_mm_mul_ps(da, _mm_add_ps(_mm_cvtepi32_ps(xs), half)), rd);
          const __m128 n = _mm_loadu_ps(near + x);
          const __m128 win = _mm_and_ps(_mm_castsi128_ps(in), _mm_cmpgt_ps(d, n));
          _mm_storeu_ps(near + x, _mm_blendv_ps(n, d, win));
          const __m128i t = _mm_loadu_si128(reinterpret_cast<const __m128i*>(tri + x));
          _mm_storeu_si128(reinterpret_cast<__m128i*>(tri + x), _mm_blendv_epi8(t, id, _mm_castps_si128(win)));
        }
        for (int i = 0; i < 3; ++i) e_row[i] += step_y[i];
        continue;
      }
#endif
      std::int64_t e0 = e_row[0], e1 = e_row[1], e2 = e_row[2];
      for (int x = s.x0; x <= s.x1; ++x) {
        // Without branches: most triangles are a pixel or two across, and whether a pixel is
        // inside is a coin toss the branch predictor loses.
        const float d = s.depth_a * (x + 0.5f) + row_depth;
        const bool win = (e0 > 0) & (e1 > 0) & (e2 > 0) & (d > near[x]);
        near[x] = win ? d : near[x];
        tri[x] = win ? s.triangle : tri[x];
        e0 += step_x[0];
        e1 += step_x[1];
        e2 += step_x[2];
      }
      for (int i = 0; i < 3; ++i) e_row[i] += step_y[i];
    }
  }
  for (std::uint32_t k = band_splat_start_[band]; k < band_splat_start_[band + 1]; ++k) {
    const Splat& p = band_splats_[k];
    const size_t pixel = static_cast<size_t>(p.y) * width_ + p.x;
    if (p.nearness > nearness_[pixel]) {
      nearness_[pixel] = p.nearness;
      triangle_[pixel] = p.triangle;
    }
  }
}

size_t DomeRaster::Bytes() const {
  size_t chunks = 0;
  for (const ChunkOutput& c : chunks_) chunks += c.setups.capacity() * sizeof(Setup) + c.splats.capacity() * sizeof(Splat);
  return view_positions_.capacity() * sizeof(Eigen::Vector3f) + projected_.capacity() * sizeof(Projected) + chunks +
         band_items_.capacity() * sizeof(const Setup*) + band_splats_.capacity() * sizeof(Splat) +
         band_splat_start_.capacity() * sizeof(std::uint32_t) +
         (band_start_.capacity() + band_cursor_.capacity() + triangle_.capacity()) * sizeof(std::uint32_t) +
         nearness_.capacity() * sizeof(float);
}

void DomeRaster::Draw(const DomeMesh& dome, const VirtualCamera& view, const Eigen::Isometry3f& view_from_upper) {
  Draw(dome.positions, dome.indices, view, view_from_upper, nullptr);
}

void DomeRaster::Draw(const std::vector<Eigen::Vector3f>& positions, const std::vector<std::uint32_t>& indices,
                      const VirtualCamera& view, const Eigen::Isometry3f& view_from_mesh, const FaceRanges* faces,
                      const std::vector<std::uint32_t>* used) {
  const int old_width = width_;
  width_ = view.width;
  height_ = view.height;
  pinhole_ = view.projection == Projection::kPinhole;
  focal_ = pinhole_ ? static_cast<float>(view.FocalPx()) : 1.0f;
  metres_per_pixel_ = static_cast<float>(view.metres_per_pixel);
  cx_ = 0.5f * width_;
  cy_ = 0.5f * height_;
  const size_t pixels = static_cast<size_t>(width_) * height_;
  // Only what the last draw touched needs clearing: a mesh covering a few percent of the view
  // would otherwise pay for writing the whole view twice.
  if (triangle_.size() != pixels || nearness_.size() != pixels || old_width != width_) {
    triangle_.assign(pixels, kNoTriangle);
    nearness_.assign(pixels, -std::numeric_limits<float>::infinity());
  } else if (!bounds_.empty()) {
    const size_t n = static_cast<size_t>(bounds_.x1 - bounds_.x0 + 1);
    for (int y = bounds_.y0; y <= bounds_.y1; ++y) {
      const size_t row = static_cast<size_t>(y) * width_ + bounds_.x0;
      std::fill_n(triangle_.begin() + row, n, kNoTriangle);
      std::fill_n(nearness_.begin() + row, n, -std::numeric_limits<float>::infinity());
    }
  }
  bounds_ = PixelBounds();

  view_positions_.resize(positions.size());
  projected_.resize(positions.size());
  if (used == nullptr) {
    tbb::parallel_for(tbb::blocked_range<size_t>(0, positions.size(), 16384), [&](const tbb::blocked_range<size_t>& r) {
      for (size_t i = r.begin(); i != r.end(); ++i) {
        view_positions_[i] = view_from_mesh * positions[i];
        projected_[i] = Project(view_positions_[i]);
      }
    });
  } else {
    tbb::parallel_for(tbb::blocked_range<size_t>(0, used->size(), 16384), [&](const tbb::blocked_range<size_t>& r) {
      for (size_t k = r.begin(); k != r.end(); ++k) {
        const std::uint32_t i = (*used)[k];
        view_positions_[i] = view_from_mesh * positions[i];
        projected_[i] = Project(view_positions_[i]);
      }
    });
  }

  // Set up every triangle (in parallel, per chunk), then sort them into bands of rows.
  const size_t num_triangles = indices.size() / 3;
  const size_t chunks = (num_triangles + kChunkTriangles - 1) / kChunkTriangles;
  chunks_.resize(chunks);
  tbb::parallel_for(size_t{0}, chunks, [&](size_t chunk) {
    ChunkOutput& out = chunks_[chunk];
    out.setups.clear();
    out.splats.clear();
    const size_t t_begin = chunk * kChunkTriangles, t_end = std::min(num_triangles, (chunk + 1) * kChunkTriangles);
    // The face range holding triangle t, followed as t grows.
    size_t range = 0, range_end = std::numeric_limits<size_t>::max();
    bool front_only = false;
    if (faces != nullptr && faces->front_only.size() + 1 == faces->first.size() && !faces->front_only.empty()) {
      range = static_cast<size_t>(std::upper_bound(faces->first.begin(), faces->first.end() - 1, t_begin) - faces->first.begin());
      range = range == 0 ? 0 : range - 1;
      range_end = faces->first[range + 1];
      front_only = faces->front_only[range] != 0;
    }
    for (size_t t = t_begin; t < t_end; ++t) {
      while (t >= range_end) {
        if (++range + 1 < faces->first.size()) {
          range_end = faces->first[range + 1];
          front_only = faces->front_only[range] != 0;
        } else {
          range_end = std::numeric_limits<size_t>::max();
          front_only = false;
        }
      }
      const std::uint32_t* k = &indices[3 * t];
      const Projected* c[3] = {&projected_[k[0]], &projected_[k[1]], &projected_[k[2]]};
      const std::uint32_t all = c[0]->outside & c[1]->outside & c[2]->outside;
      const std::uint32_t any = c[0]->outside | c[1]->outside | c[2]->outside;
      if (any == 0) {
        AddProjected(c, static_cast<std::uint32_t>(t), front_only, &out);
        continue;
      }
      // All three behind the eye, or (all in front) all beyond the guard band on one side:
      // nothing to draw. Partly outside: clip.
      if (all & kOutsideNear) continue;
      if (!(any & kOutsideNear) && (all & kOutsideBand)) continue;
      const Eigen::Vector3f p[3] = {view_positions_[k[0]], view_positions_[k[1]], view_positions_[k[2]]};
      AddClipped(p, static_cast<std::uint32_t>(t), front_only, &out);
    }
  });
  // Bands list their triangles by pointer into the chunks, in chunk order (the order a tie in
  // the depth test resolves by): no merged copy of the setups.
  const int bands = (height_ + kBandRows - 1) / kBandRows;
  band_start_.assign(static_cast<size_t>(bands) + 1, 0);
  band_splat_start_.assign(static_cast<size_t>(bands) + 1, 0);
  PixelBounds b{width_, height_, -1, -1};
  for (const ChunkOutput& c : chunks_) {
    for (const Setup& s : c.setups) {
      for (int band = s.y0 / kBandRows; band <= s.y1 / kBandRows; ++band) ++band_start_[band + 1];
      b.x0 = std::min(b.x0, s.x0);
      b.y0 = std::min(b.y0, s.y0);
      b.x1 = std::max(b.x1, s.x1);
      b.y1 = std::max(b.y1, s.y1);
    }
    for (const Splat& p : c.splats) {
      ++band_splat_start_[p.y / kBandRows + 1];
      b.x0 = std::min(b.x0, p.x);
      b.y0 = std::min(b.y0, p.y);
      b.x1 = std::max(b.x1, p.x);
      b.y1 = std::max(b.y1, p.y);
    }
  }
  if (!b.empty()) bounds_ = b;
  for (int band = 0; band < bands; ++band) {
    band_start_[band + 1] += band_start_[band];
    band_splat_start_[band + 1] += band_splat_start_[band];
  }
  band_items_.resize(band_start_[bands]);
  band_splats_.resize(band_splat_start_[bands]);
  {
    std::vector<std::uint32_t>& cursor = band_cursor_;
    cursor.assign(band_start_.begin(), band_start_.end() - 1);
    for (const ChunkOutput& c : chunks_) {
      for (const Setup& s : c.setups) {
        for (int band = s.y0 / kBandRows; band <= s.y1 / kBandRows; ++band) band_items_[cursor[band]++] = &s;
      }
    }
    cursor.assign(band_splat_start_.begin(), band_splat_start_.end() - 1);
    for (const ChunkOutput& c : chunks_) {
      for (const Splat& p : c.splats) band_splats_[cursor[p.y / kBandRows]++] = p;
    }
  }
  tbb::parallel_for(0, bands, [&](int band) { ScanBand(band); });
}

}  // namespace excaview::scene
