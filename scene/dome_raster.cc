#include "scene/dome_raster.h"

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

}  // namespace

void DomeRaster::AddSetup(const Eigen::Vector3f p[3], std::uint32_t triangle, std::vector<Setup>* out) const {
  float u[3], v[3], nearness[3];
  for (int i = 0; i < 3; ++i) {
    if (pinhole_) {
      const float inv_z = 1.0f / p[i].z();
      u[i] = focal_ * p[i].x() * inv_z + cx_;
      v[i] = focal_ * p[i].y() * inv_z + cy_;
      nearness[i] = inv_z;  // affine in the image for a pinhole
    } else {
      u[i] = p[i].x() / metres_per_pixel_ + cx_;
      v[i] = p[i].y() / metres_per_pixel_ + cy_;
      nearness[i] = -p[i].z();
    }
  }
  Setup s;
  for (int i = 0; i < 3; ++i) {
    s.x[i] = static_cast<std::int32_t>(std::lround(u[i] * kSubpixel));
    s.y[i] = static_cast<std::int32_t>(std::lround(v[i] * kSubpixel));
  }
  const std::int64_t area2 = static_cast<std::int64_t>(s.x[1] - s.x[0]) * (s.y[2] - s.y[0]) -
                             static_cast<std::int64_t>(s.x[2] - s.x[0]) * (s.y[1] - s.y[0]);
  if (area2 == 0) return;  // seen edge-on: covers no pixel centre
  if (area2 < 0) {         // both faces count: turn every triangle the same way round
    std::swap(s.x[1], s.x[2]);
    std::swap(s.y[1], s.y[2]);
    std::swap(u[1], u[2]);
    std::swap(v[1], v[2]);
    std::swap(nearness[1], nearness[2]);
  }
  const std::int32_t min_x = std::min({s.x[0], s.x[1], s.x[2]}), max_x = std::max({s.x[0], s.x[1], s.x[2]});
  const std::int32_t min_y = std::min({s.y[0], s.y[1], s.y[2]}), max_y = std::max({s.y[0], s.y[1], s.y[2]});
  // Pixel x covers its centre at x * 256 + 128.
  const auto first = [](std::int32_t lo) { return static_cast<std::int32_t>(std::ceil((lo - 128) / kSubpixel)); };
  const auto last = [](std::int32_t hi) { return static_cast<std::int32_t>(std::floor((hi - 128) / kSubpixel)); };
  s.x0 = std::max(0, first(min_x));
  s.x1 = std::min(width_ - 1, last(max_x));
  s.y0 = std::max(0, first(min_y));
  s.y1 = std::min(height_ - 1, last(max_y));
  if (s.x0 > s.x1 || s.y0 > s.y1) return;
  // nearness = a u + b v + c through the three corners.
  const double du1 = u[1] - u[0], dv1 = v[1] - v[0], du2 = u[2] - u[0], dv2 = v[2] - v[0];
  const double det = du1 * dv2 - du2 * dv1;
  if (std::abs(det) < 1e-12) return;
  const double dn1 = nearness[1] - nearness[0], dn2 = nearness[2] - nearness[0];
  const double a = (dn1 * dv2 - dn2 * dv1) / det;
  const double b = (du1 * dn2 - du2 * dn1) / det;
  s.depth_a = static_cast<float>(a);
  s.depth_b = static_cast<float>(b);
  s.depth_c = static_cast<float>(nearness[0] - a * u[0] - b * v[0]);
  s.triangle = triangle;
  out->push_back(s);
}

void DomeRaster::AddClipped(const Eigen::Vector3f p[3], std::uint32_t triangle, std::vector<Setup>* out) const {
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
    AddSetup(piece, triangle, out);
  }
}

void DomeRaster::ScanBand(int band) {
  const int row0 = band * kBandRows, row1 = std::min(height_, row0 + kBandRows) - 1;
  for (std::uint32_t k = band_start_[band]; k < band_start_[band + 1]; ++k) {
    const Setup& s = *band_items_[k];
    const int y0 = std::max(s.y0, row0), y1 = std::min(s.y1, row1);
    // Edge i runs from corner i to corner i + 1; inside is E > 0, and on the edge itself the
    // top-left rule (E == 0 counts for edges going down, or left along a row) hands each
    // shared edge's pixels to exactly one of its two triangles.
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
    for (int y = y0; y <= y1; ++y) {
      std::int64_t e0 = e_row[0], e1 = e_row[1], e2 = e_row[2];
      const float row_depth = s.depth_b * (y + 0.5f) + s.depth_c;
      std::uint32_t* tri = triangle_.data() + static_cast<size_t>(y) * width_;
      float* near = nearness_.data() + static_cast<size_t>(y) * width_;
      for (int x = s.x0; x <= s.x1; ++x) {
        if ((e0 > 0) & (e1 > 0) & (e2 > 0)) {
          const float d = s.depth_a * (x + 0.5f) + row_depth;
          if (d > near[x]) {
            near[x] = d;
            tri[x] = s.triangle;
          }
        }
        e0 += step_x[0];
        e1 += step_x[1];
        e2 += step_x[2];
      }
      for (int i = 0; i < 3; ++i) e_row[i] += step_y[i];
    }
  }
}

size_t DomeRaster::Bytes() const {
  size_t chunks = 0;
  for (const std::vector<Setup>& c : chunk_setups_) chunks += c.capacity() * sizeof(Setup);
  return view_positions_.capacity() * sizeof(Eigen::Vector3f) + chunks +
         band_items_.capacity() * sizeof(const Setup*) +
         (band_start_.capacity() + band_cursor_.capacity() + triangle_.capacity()) * sizeof(std::uint32_t) +
         nearness_.capacity() * sizeof(float);
}

void DomeRaster::Draw(const DomeMesh& dome, const VirtualCamera& view, const Eigen::Isometry3f& view_from_upper) {
  Draw(dome.positions, dome.indices, view, view_from_upper);
}

void DomeRaster::Draw(const std::vector<Eigen::Vector3f>& positions, const std::vector<std::uint32_t>& indices,
                      const VirtualCamera& view, const Eigen::Isometry3f& view_from_mesh) {
  width_ = view.width;
  height_ = view.height;
  pinhole_ = view.projection == Projection::kPinhole;
  focal_ = pinhole_ ? static_cast<float>(view.FocalPx()) : 1.0f;
  metres_per_pixel_ = static_cast<float>(view.metres_per_pixel);
  cx_ = 0.5f * width_;
  cy_ = 0.5f * height_;
  const size_t pixels = static_cast<size_t>(width_) * height_;
  triangle_.assign(pixels, kNoTriangle);
  nearness_.assign(pixels, -std::numeric_limits<float>::infinity());

  view_positions_.resize(positions.size());
  tbb::parallel_for(tbb::blocked_range<size_t>(0, positions.size(), 16384), [&](const tbb::blocked_range<size_t>& r) {
    for (size_t i = r.begin(); i != r.end(); ++i) view_positions_[i] = view_from_mesh * positions[i];
  });

  // Set up every triangle (in parallel, per chunk), then sort them into bands of rows.
  const size_t num_triangles = indices.size() / 3;
  const size_t chunks = (num_triangles + kChunkTriangles - 1) / kChunkTriangles;
  chunk_setups_.resize(chunks);
  const float g = kGuardBandPx;
  const float u_lo = -g, u_hi = width_ + g, v_lo = -g, v_hi = height_ + g;
  tbb::parallel_for(size_t{0}, chunks, [&](size_t chunk) {
    std::vector<Setup>& out = chunk_setups_[chunk];
    out.clear();
    const size_t t_end = std::min(num_triangles, (chunk + 1) * kChunkTriangles);
    for (size_t t = chunk * kChunkTriangles; t < t_end; ++t) {
      const Eigen::Vector3f p[3] = {view_positions_[indices[3 * t]], view_positions_[indices[3 * t + 1]],
                                    view_positions_[indices[3 * t + 2]]};
      const float near = pinhole_ ? kNearM : 0.0f;
      const int behind = (p[0].z() < near) + (p[1].z() < near) + (p[2].z() < near);
      if (behind == 3) continue;
      bool inside_band = behind == 0;
      if (inside_band) {
        // Outside the guard band on one side for all three corners: nothing to draw; partly
        // outside: clip, since fixed point holds only the guard band.
        int out_lo_u = 0, out_hi_u = 0, out_lo_v = 0, out_hi_v = 0;
        for (int i = 0; i < 3; ++i) {
          const float inv = pinhole_ ? focal_ / p[i].z() : 1.0f / metres_per_pixel_;
          const float u = p[i].x() * inv + cx_, v = p[i].y() * inv + cy_;
          out_lo_u += u < u_lo; out_hi_u += u > u_hi; out_lo_v += v < v_lo; out_hi_v += v > v_hi;
        }
        if (out_lo_u == 3 || out_hi_u == 3 || out_lo_v == 3 || out_hi_v == 3) continue;
        inside_band = out_lo_u + out_hi_u + out_lo_v + out_hi_v == 0;
      }
      if (inside_band) {
        AddSetup(p, static_cast<std::uint32_t>(t), &out);
      } else {
        AddClipped(p, static_cast<std::uint32_t>(t), &out);
      }
    }
  });
  // Bands list their triangles by pointer into the chunks, in chunk order (the order a tie in
  // the depth test resolves by): no merged copy of the setups.
  const int bands = (height_ + kBandRows - 1) / kBandRows;
  band_start_.assign(static_cast<size_t>(bands) + 1, 0);
  for (const std::vector<Setup>& c : chunk_setups_) {
    for (const Setup& s : c) {
      for (int b = s.y0 / kBandRows; b <= s.y1 / kBandRows; ++b) ++band_start_[b + 1];
    }
  }
  for (int b = 0; b < bands; ++b) band_start_[b + 1] += band_start_[b];
  band_items_.resize(band_start_[bands]);
  {
    std::vector<std::uint32_t>& cursor = band_cursor_;
    cursor.assign(band_start_.begin(), band_start_.end() - 1);
    for (const std::vector<Setup>& c : chunk_setups_) {
      for (const Setup& s : c) {
        for (int b = s.y0 / kBandRows; b <= s.y1 / kBandRows; ++b) band_items_[cursor[b]++] = &s;
      }
    }
  }
  tbb::parallel_for(0, bands, [&](int band) { ScanBand(band); });
}

}  // namespace excaview::scene
