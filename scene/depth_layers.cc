#include "scene/depth_layers.h"

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <thread>
#include <cmath>
#include <cstdio>
#include <limits>

#include <opencv2/imgproc.hpp>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include "scene/pixel_rays.h"

namespace excaview::scene {
namespace {

// The ray's crossing of the plane through p0, p1, p2: distance and Embree's barycentric
// coordinates (point = (1 - b1 - b2) p0 + b1 p1 + b2 p2), not limited to the triangle, so a
// neighbour pixel's ray gives the coordinates' rate of change across the screen. False when
// the ray runs parallel to the plane.
bool CrossPlane(const Eigen::Vector3f& p0, const Eigen::Vector3f& p1, const Eigen::Vector3f& p2,
                const Eigen::Vector3f& o, const Eigen::Vector3f& d, float* t, float* b1, float* b2) {
  const Eigen::Vector3f e1 = p1 - p0, e2 = p2 - p0;
  const Eigen::Vector3f pvec = d.cross(e2);
  const float det = e1.dot(pvec);
  if (std::abs(det) < 1e-12f) return false;
  const float inv = 1.0f / det;
  const Eigen::Vector3f tvec = o - p0;
  const Eigen::Vector3f qvec = tvec.cross(e1);
  *b1 = tvec.dot(pvec) * inv;
  *b2 = d.dot(qvec) * inv;
  *t = e2.dot(qvec) * inv;
  return true;
}

// A triangle's plane seen from a view, as ratios of linear forms over a pixel centre's offset
// w = (u, v, 1) from the view's centre (view frame, the raster's): the barycentric coordinates
// where the pixel's ray crosses the plane are b1 = (f1 . w) / (d . w) and b2 = (f2 . w) / (d .
// w), and the distance along the ray (ft . w) / (d . w), times |(u, v, focal)| for a pinhole.
// Set once per triangle, this leaves a pixel, and its neighbours (w + x or y), a few
// multiply-adds and a division instead of a ray in the mesh frame and its plane crossing.
struct PlaneForms {
  float f1[3], f2[3], ft[3], d[3];

  // False for a degenerate triangle, or an orthographic view edge-on to its plane.
  bool Set(const Eigen::Vector3f& p0, const Eigen::Vector3f& p1, const Eigen::Vector3f& p2, bool pinhole, float focal,
           float mpp) {
    if (pinhole) {
      // The ray's points s D, D = (u, v, focal), meet the plane n . p = c at s = c / (n . D),
      // where b1 = ((e2 x p0) . D) / (n . D) and b2 = ((p0 x e1) . D) / (n . D). In this form
      // no term is much larger than the result (the general one, below, subtracts terms
      // about distance / triangle size times larger and needs double), so floats do: the
      // edges of nearby corners subtract exactly.
      const Eigen::Vector3f e1 = p1 - p0, e2 = p2 - p0;
      const Eigen::Vector3f n = e1.cross(e2);
      const float nn = n.squaredNorm();
      if (!(nn > 0.0f) || !std::isfinite(nn)) return false;
      const Eigen::Vector3f a[2] = {e2.cross(p0), p0.cross(e1)};
      float* f[2] = {f1, f2};
      for (int i = 0; i < 2; ++i) {
        f[i][0] = a[i].x();
        f[i][1] = a[i].y();
        f[i][2] = a[i].z() * focal;
      }
      d[0] = n.x();
      d[1] = n.y();
      d[2] = n.z() * focal;
      ft[0] = ft[1] = 0.0f;
      ft[2] = n.dot(p0);
      return true;
    }
    // In double: these forms subtract terms about (distance / triangle size) times larger
    // than their result.
    const Eigen::Vector3d q0 = p0.cast<double>();
    const Eigen::Vector3d e1 = p1.cast<double>() - q0, e2 = p2.cast<double>() - q0;
    const Eigen::Vector3d n = e1.cross(e2);
    const double nn = n.squaredNorm();
    if (!(nn > 0.0) || !std::isfinite(nn)) return false;
    // (point - q0) . k_i / nn is b_i on the plane.
    const Eigen::Vector3d k[2] = {e2.cross(n), n.cross(e1)};
    float* f[2] = {f1, f2};
    const double c = n.dot(q0);
    const double inv_nn = 1.0 / nn;
    // The ray's points O + s z, O = (u mpp, v mpp, 0): s = (c - n . O) / n.z.
    if (n.z() == 0.0) return false;
    const double inv_nz = 1.0 / n.z();
    for (int i = 0; i < 2; ++i) {
      const Eigen::Vector3d b = (k[i] - n * (k[i].z() * inv_nz)) * inv_nn;
      f[i][0] = static_cast<float>(b.x() * mpp);
      f[i][1] = static_cast<float>(b.y() * mpp);
      f[i][2] = static_cast<float>((c * k[i].z() * inv_nz - q0.dot(k[i])) * inv_nn);
    }
    d[0] = d[1] = 0.0f;
    d[2] = 1.0f;
    ft[0] = static_cast<float>(-mpp * n.x() * inv_nz);
    ft[1] = static_cast<float>(-mpp * n.y() * inv_nz);
    ft[2] = static_cast<float>(c * inv_nz);
    return true;
  }
};

// Premultiplied "over": the source colour (0..255) at coverage `a` (0..1) over (r, g, b,
// alpha). Three floats, not an Eigen vector: a pixel's colour then stays in registers (as a
// Vector3f it went through the stack between every step).
inline void Over(const std::array<std::uint8_t, 3>& colour, float a, float* r, float* g, float* b, float* alpha) {
  *r = static_cast<float>(colour[0]) * a + *r * (1.0f - a);
  *g = static_cast<float>(colour[1]) * a + *g * (1.0f - a);
  *b = static_cast<float>(colour[2]) * a + *b * (1.0f - a);
  *alpha = a + *alpha * (1.0f - a);
}

// Coverage of a pixel `distance_px` from the centre line of a stroke `width_px` wide: a box
// filter one pixel wide, so the stroke's edges are anti-aliased.
inline float Coverage(float distance_px, float half_width_px) {
  return std::clamp(half_width_px + 0.5f - distance_px, 0.0f, 1.0f);
}

// What a raster draw of a mesh in blocks builds per view (BlockGrids, DrawList), kept with
// the raster so that it is allocated once per core, not per viewer.
struct BlockScratch {
  std::vector<Eigen::Vector2f> sample_px;
  std::vector<std::uint8_t> sample_state;
  std::vector<float> block_side;
  std::vector<std::int8_t> block_grid;
  std::vector<std::uint32_t> indices, used;
  std::vector<std::uint8_t> triangle_grid;
};

struct LeasedRaster {
  DomeRaster raster;
  BlockScratch blocks;
};

// The rasters that draw depth meshes, shared by every view: a daemon calls Draw from one thread
// per viewer, and a raster of a 1280 x 720 view holds about 15 MB. At most as many draw at once
// as there are cores (the draw itself is parallel, more would only queue inside TBB), so that
// many rasters exist, however many viewers there are.
class RasterLease {
 public:
  RasterLease() {
    Pool& pool = GetPool();
    std::unique_lock<std::mutex> lock(pool.mu);
    pool.freed.wait(lock, [&] { return !pool.idle.empty() || pool.created < pool.limit; });
    if (pool.idle.empty()) {
      ++pool.created;
      raster_ = std::make_unique<LeasedRaster>();
    } else {
      raster_ = std::move(pool.idle.back());
      pool.idle.pop_back();
    }
  }
  ~RasterLease() {
    Pool& pool = GetPool();
    {
      std::lock_guard<std::mutex> lock(pool.mu);
      pool.idle.push_back(std::move(raster_));
    }
    pool.freed.notify_one();
  }
  RasterLease(const RasterLease&) = delete;
  RasterLease& operator=(const RasterLease&) = delete;
  DomeRaster& raster() { return raster_->raster; }
  BlockScratch& blocks() { return raster_->blocks; }

 private:
  struct Pool {
    std::mutex mu;
    std::condition_variable freed;
    std::vector<std::unique_ptr<LeasedRaster>> idle;
    unsigned created = 0;
    unsigned limit = std::max(1u, std::thread::hardware_concurrency());
  };
  static Pool& GetPool() {
    static Pool* pool = new Pool();  // never destroyed: leases may end during static destruction
    return *pool;
  }
  std::unique_ptr<LeasedRaster> raster_;
};

// A view's projection of points in its frame (x right, y down, z ahead) to pixel positions, as
// the choice of grids samples the mesh (the raster itself snaps to fixed point).
struct ViewProjection {
  explicit ViewProjection(const VirtualCamera& view)
      : pinhole(view.projection == Projection::kPinhole), focal(pinhole ? static_cast<float>(view.FocalPx()) : 0.0f),
        inv_mpp(pinhole ? 0.0f : static_cast<float>(1.0 / view.metres_per_pixel)), cx(0.5f * view.width),
        cy(0.5f * view.height) {}
  // False for a point behind a pinhole's near plane.
  bool Project(const Eigen::Vector3f& p, Eigen::Vector2f* px) const {
    if (!pinhole) {
      *px = Eigen::Vector2f(p.x() * inv_mpp + cx, p.y() * inv_mpp + cy);
      return true;
    }
    if (p.z() < kNearM) return false;
    *px = Eigen::Vector2f(focal * p.x() / p.z() + cx, focal * p.y() / p.z() + cy);
    return true;
  }
  static constexpr float kNearM = 1e-3f;
  bool pinhole;
  float focal, inv_mpp, cx, cy;
};

// The grid each block of `mesh` is drawn with in `view` (DepthMeshBlocks), into
// scratch->block_grid: -1 for a block wholly outside the view, else the coarsest grid, not
// finer than `min_grid`, whose triangles' sides stay within `max_px` there. A block's side is
// the longest of the full grid's sides per step over the coarsest grid's kept triangles in it
// (their sides over the steps of the full grid they span): the longest, not a percentile, as
// the block is small enough to be judged whole, and kept triangles only, so that a depth jump
// (the bucket over the ground) does not count as a long side. A triangle reaching behind the
// eye takes the full grid.
void BlockGrids(const DepthMesh& mesh, const VirtualCamera& view, const Eigen::Isometry3f& view_from_mesh, int min_grid,
                float max_px, BlockScratch* scratch) {
  const DepthMeshBlocks& blocks = mesh.blocks;
  const ViewProjection proj(view);
  const bool pinhole = proj.pinhole;
  const float focal = proj.focal, inv_mpp = proj.inv_mpp, cx = proj.cx, cy = proj.cy;
  const float w = static_cast<float>(view.width), h = static_cast<float>(view.height);
  const DepthMeshLevel& sampled = mesh.coarser.back();
  enum : std::uint8_t { kNone = 0, kSeen = 1, kBehind = 2 };
  const size_t nv = sampled.positions_in_upper.size();
  scratch->sample_px.resize(nv);
  scratch->sample_state.resize(nv);
  for (size_t v = 0; v < nv; ++v) {
    std::uint8_t state = kNone;
    if (sampled.valid[v]) {
      state = proj.Project(view_from_mesh * sampled.positions_in_upper[v], &scratch->sample_px[v]) ? kSeen : kBehind;
    }
    scratch->sample_state[v] = state;
  }
  const size_t n = static_cast<size_t>(blocks.cols) * blocks.rows;
  scratch->block_side.assign(n, -1.0f);
  const int stride = sampled.stride, gcols = sampled.cols, grows = sampled.rows;
  const double inv_gcols = 1.0 / gcols;
  // The full grid's column (row) of the sampled grid's column (row) g: a multiple of its
  // stride, or the last.
  auto full_col = [&](int g) { return g == gcols - 1 ? mesh.cols - 1 : g * stride; };
  auto full_row = [&](int g) { return g == grows - 1 ? mesh.rows - 1 : g * stride; };
  for (size_t t = 0; t < sampled.indices.size(); t += 3) {
    const std::uint32_t* v = &sampled.indices[t];
    // v[0] is its quad's top-left corner (the header comment of depth_mesh.h).
    const int gj = static_cast<int>((v[0] + 0.5) * inv_gcols), gi = static_cast<int>(v[0]) - gj * gcols;
    const int i0 = full_col(gi), j0 = full_row(gj);
    const float dx = static_cast<float>(full_col(gi + 1) - i0), dy = static_cast<float>(full_row(gj + 1) - j0);
    float side = 0.0f;
    for (int e = 0; e < 3; ++e) {
      const std::uint32_t a = v[e], b = v[(e + 1) % 3];
      if (scratch->sample_state[a] == kBehind || scratch->sample_state[b] == kBehind) {
        side = std::numeric_limits<float>::infinity();
        break;
      }
      // Corners one row apart (a vertical side), one column apart, or both (the diagonal).
      const std::uint32_t d = a > b ? a - b : b - a;
      const float steps = d == 1 ? dx : d == static_cast<std::uint32_t>(gcols) ? dy : std::max(dx, dy);
      if (!(steps > 0.0f)) continue;
      side = std::max(side, (scratch->sample_px[a] - scratch->sample_px[b]).norm() / steps);
    }
    float& block = scratch->block_side[static_cast<size_t>(j0 / DepthMeshBlocks::kQuads) * blocks.cols +
                                       i0 / DepthMeshBlocks::kQuads];
    block = std::max(block, side);
  }
  const int grids = static_cast<int>(mesh.coarser.size());
  scratch->block_grid.resize(n);
  for (size_t b = 0; b < n; ++b) {
    const Eigen::AlignedBox3f& box = blocks.bounds[b];
    // Outside when all eight corners lie beyond one of the view's planes (a pixel of margin).
    bool outside = box.isEmpty();
    if (!outside) {
      unsigned all = 0x3F;
      for (int c = 0; c < 8; ++c) {
        const Eigen::Vector3f p = view_from_mesh * box.corner(static_cast<Eigen::AlignedBox3f::CornerType>(c));
        unsigned out = 0;
        if (pinhole) {
          out |= (focal * p.x() < -(cx + 1.0f) * p.z()) ? 1u : 0u;
          out |= (focal * p.x() > (w - cx + 1.0f) * p.z()) ? 2u : 0u;
          out |= (focal * p.y() < -(cy + 1.0f) * p.z()) ? 4u : 0u;
          out |= (focal * p.y() > (h - cy + 1.0f) * p.z()) ? 8u : 0u;
          out |= p.z() < ViewProjection::kNearM ? 16u : 0u;
        } else {
          const float u = p.x() * inv_mpp + cx, v = p.y() * inv_mpp + cy;
          out |= (u < -1.0f ? 1u : 0u) | (u > w + 1.0f ? 2u : 0u) | (v < -1.0f ? 4u : 0u) | (v > h + 1.0f ? 8u : 0u);
          out |= p.z() < 0.0f ? 16u : 0u;
        }
        all &= out;
      }
      outside = all != 0;
    }
    if (outside) {
      scratch->block_grid[b] = -1;
      continue;
    }
    float side = scratch->block_side[b];
    if (side < 0.0f) {
      // No triangle of the coarsest grid to judge by (a depth jump or a hole cuts them all,
      // while finer triangles are kept): its neighbours' longest side.
      const int bx = static_cast<int>(b % static_cast<size_t>(blocks.cols)), by = static_cast<int>(b / static_cast<size_t>(blocks.cols));
      for (int y = std::max(0, by - 1); y <= std::min(blocks.rows - 1, by + 1); ++y) {
        for (int x = std::max(0, bx - 1); x <= std::min(blocks.cols - 1, bx + 1); ++x) {
          side = std::max(side, scratch->block_side[static_cast<size_t>(y) * blocks.cols + x]);
        }
      }
    }
    int grid = 0;
    if (side >= 0.0f && std::isfinite(side)) {
      while (grid < grids && side * static_cast<float>(mesh.coarser[static_cast<size_t>(grid)].stride) <= max_px) ++grid;
    } else if (side < 0.0f) {
      grid = min_grid;  // nothing sampled near it either
    }
    scratch->block_grid[b] = static_cast<std::int8_t>(std::max(grid, min_grid));
  }
}

// The triangles to draw for scratch->block_grid, into scratch->indices (full-grid vertex
// indices), the grid of each into scratch->triangle_grid and the vertices they use into
// scratch->used. Each drawn block adds its own triangles in its grid and, along each edge
// whose neighbour is drawn finer, that neighbour's strip along the edge in its own grid (the
// seam's cover, DepthMeshBlocks). Returns the coarsest grid drawn (-1: none).
int DrawList(const DepthMesh& mesh, BlockScratch* scratch) {
  const DepthMeshBlocks& blocks = mesh.blocks;
  constexpr int kQ = DepthMeshBlocks::kQuads;
  scratch->indices.clear();
  scratch->triangle_grid.clear();
  scratch->used.clear();
  int coarsest = -1;
  auto add = [&](int grid, int block, DepthMeshBlocks::Part part) {
    const size_t count = mesh.AppendBlock(grid, block, part, &scratch->indices);
    scratch->triangle_grid.insert(scratch->triangle_grid.end(), count, static_cast<std::uint8_t>(grid));
  };
  for (int by = 0; by < blocks.rows; ++by) {
    for (int bx = 0; bx < blocks.cols; ++bx) {
      const int b = by * blocks.cols + bx;
      const int grid = scratch->block_grid[static_cast<size_t>(b)];
      if (grid < 0) continue;
      coarsest = std::max(coarsest, grid);
      add(grid, b, DepthMeshBlocks::kOwn);
      struct Side {
        int x, y;
        DepthMeshBlocks::Part facing;
      };
      const Side sides[4] = {{bx, by - 1, DepthMeshBlocks::kBottom},
                             {bx, by + 1, DepthMeshBlocks::kTop},
                             {bx - 1, by, DepthMeshBlocks::kRight},
                             {bx + 1, by, DepthMeshBlocks::kLeft}};
      for (const Side& side : sides) {
        if (side.x < 0 || side.y < 0 || side.x >= blocks.cols || side.y >= blocks.rows) continue;
        const int nb = side.y * blocks.cols + side.x;
        const int other = scratch->block_grid[static_cast<size_t>(nb)];
        if (other >= 0 && other < grid) add(grid, nb, side.facing);
      }
      // The block's vertices on its grid: every 2^grid-th column and row, and the last. A
      // seam strip's vertices lie in the finer neighbour, on its grid too. Its right column
      // (bottom row) is left to the neighbour there when that one is drawn on the same grid
      // or a finer one, whose vertices along the edge include these: each vertex is then
      // projected once (the neighbour's own right column or bottom row goes on the same way,
      // down to the mesh's last).
      auto drawn_no_coarser = [&](int x, int y) {
        if (x >= blocks.cols || y >= blocks.rows) return false;
        const int other = scratch->block_grid[static_cast<size_t>(y) * blocks.cols + x];
        return other >= 0 && other <= grid;
      };
      const int stride = 1 << grid;
      const int i0 = kQ * bx, i1 = std::min(i0 + kQ, mesh.cols - 1);
      const int j0 = kQ * by, j1 = std::min(j0 + kQ, mesh.rows - 1);
      const int i_last = drawn_no_coarser(bx + 1, by) ? i1 - 1 : i1;
      const int j_last = drawn_no_coarser(bx, by + 1) ? j1 - 1 : j1;
      for (int j = j0; j <= j_last; j = j == j1 ? j1 + 1 : std::min(j + stride, j1)) {
        const std::uint32_t row = static_cast<std::uint32_t>(j) * static_cast<std::uint32_t>(mesh.cols);
        for (int i = i0; i <= i_last; i = i == i1 ? i1 + 1 : std::min(i + stride, i1)) {
          scratch->used.push_back(row + static_cast<std::uint32_t>(i));
        }
      }
    }
  }
  return coarsest;
}

}  // namespace

std::array<std::uint8_t, 3> HeightColour(float height_m, float range_m) {
  // Stops at s = -1, -0.5, 0, 0.5, 1 (see the header).
  static constexpr float kStops[5][3] = {{0, 0, 255}, {0, 255, 255}, {0, 255, 0}, {255, 255, 0}, {255, 0, 0}};
  float s = range_m > 0.0f ? height_m / range_m : 0.0f;
  if (!(s == s)) s = 0.0f;  // NaN: the ground's colour
  s = std::clamp(s, -1.0f, 1.0f);
  const float x = (s + 1.0f) * 2.0f;  // 0..4
  const int i = std::min(3, static_cast<int>(x));
  const float f = x - static_cast<float>(i);
  std::array<std::uint8_t, 3> rgb;
  for (int ch = 0; ch < 3; ++ch) {
    // Rounded by adding a half and truncating (the values lie in 0..255): lround is a call,
    // and a wireframe pixel asks for its colour.
    rgb[ch] = static_cast<std::uint8_t>(kStops[i][ch] + f * (kStops[i + 1][ch] - kStops[i][ch]) + 0.5f);
  }
  return rgb;
}

void DrawHeightLegend(float range_m, cv::Mat* rgb) {
  if (rgb->empty() || rgb->rows < 60 || rgb->cols < 60) return;  // no room for a readable scale
  const int bar_h = std::min(160, rgb->rows / 2);
  const int bar_w = std::max(8, bar_h / 10);
  const int margin = std::max(6, rgb->rows / 60);
  const double font = 0.35 + 0.1 * bar_h / 160.0;
  const int label_w = static_cast<int>(std::lround(60 * font / 0.45));
  const int x0 = margin + 4, y1 = rgb->rows - margin - 4, y0 = y1 - bar_h;
  // A dark box behind the scale keeps it readable over any image.
  const cv::Rect box(margin, y0 - 18, bar_w + label_w + 12, bar_h + 26);
  cv::Mat roi = (*rgb)(box & cv::Rect(0, 0, rgb->cols, rgb->rows));
  roi *= 0.35;
  for (int y = y0; y <= y1; ++y) {
    const float s = 1.0f - 2.0f * static_cast<float>(y - y0) / static_cast<float>(bar_h);
    const auto c = HeightColour(s * range_m, range_m);
    cv::line(*rgb, {x0, y}, {x0 + bar_w - 1, y}, cv::Scalar(c[0], c[1], c[2]));
  }
  const cv::Scalar white(255, 255, 255);
  char text[32];
  const float values[3] = {range_m, 0.0f, -range_m};
  for (int k = 0; k < 3; ++k) {
    const int y = y0 + k * bar_h / 2;
    std::snprintf(text, sizeof text, "%+.1f m", static_cast<double>(values[k]));
    if (k == 1) std::snprintf(text, sizeof text, " 0 m");
    cv::putText(*rgb, text, {x0 + bar_w + 6, y + 4}, cv::FONT_HERSHEY_SIMPLEX, font, white, 1, cv::LINE_AA);
  }
  cv::putText(*rgb, "height", {x0, y0 - 6}, cv::FONT_HERSHEY_SIMPLEX, font, white, 1, cv::LINE_AA);
}

float DepthGridSidePx(const DepthMesh& mesh, const VirtualCamera& view, const Eigen::Isometry3f& view_from_mesh) {
  if (mesh.cols < 2 || mesh.rows < 2) return -1.0f;
  const ViewProjection proj(view);
  auto project = [&](size_t k, Eigen::Vector2f* px) {
    return mesh.valid[k] && proj.Project(view_from_mesh * mesh.positions_in_upper[k], px);
  };
  // Every 8th vertex of the full grid each way that lands in the view, with its neighbours 8
  // vertices right, down and along the quads' diagonal: the longest of those sides per step of
  // the full grid. About 1 200 points for a 640 x 480 frame at step 2.
  const int si = std::min(8, mesh.cols - 1), sj = std::min(8, mesh.rows - 1);
  std::vector<float> sides;
  sides.reserve(static_cast<size_t>(mesh.cols / si + 1) * (mesh.rows / sj + 1));
  const size_t cols = static_cast<size_t>(mesh.cols);
  for (int j = 0; j + sj < mesh.rows; j += sj) {
    for (int i = 0; i + si < mesh.cols; i += si) {
      const size_t k = static_cast<size_t>(j) * cols + i;
      Eigen::Vector2f p0, p1;
      if (!project(k, &p0) || p0.x() < 0.0f || p0.y() < 0.0f || p0.x() >= view.width || p0.y() >= view.height) continue;
      float side = -1.0f;
      if (project(k + si, &p1)) side = std::max(side, (p1 - p0).norm() / si);
      if (project(k + sj * cols, &p1)) side = std::max(side, (p1 - p0).norm() / sj);
      if (project(k + sj * cols + si, &p1)) side = std::max(side, (p1 - p0).norm() / std::max(si, sj));
      if (side >= 0.0f) sides.push_back(side);
    }
  }
  if (sides.empty()) return -1.0f;
  const size_t nth = std::min(sides.size() - 1, sides.size() * 9 / 10);
  std::nth_element(sides.begin(), sides.begin() + static_cast<std::ptrdiff_t>(nth), sides.end());
  return sides[nth];
}

int DepthGridLevel(const DepthMesh& mesh, float side_px, float max_px) {
  // Too little of the mesh in view to tell (side_px < 0): the full grid is safe.
  if (!(max_px > 0.0f) || !(side_px >= 0.0f)) return 0;
  const int levels = static_cast<int>(mesh.coarser.size());
  int level = 0;
  while (level < levels && side_px * static_cast<float>(mesh.coarser[level].stride) <= max_px) ++level;
  return level;
}

int DepthGridLevel(const DepthMesh& mesh, const VirtualCamera& view, const Eigen::Isometry3f& view_from_mesh,
                   float max_px) {
  if (!(max_px > 0.0f) || mesh.coarser.empty()) return 0;
  return DepthGridLevel(mesh, DepthGridSidePx(mesh, view, view_from_mesh), max_px);
}

bool DepthLayerImage::Key::Same(const Key& o) const {
  return frame == o.frame && capture_us == o.capture_us && upper_from_mesh == o.upper_from_mesh &&
         upper_from_view == o.upper_from_view && view.projection == o.view.projection && view.width == o.view.width &&
         view.height == o.view.height && view.horizontal_fov_deg == o.view.horizontal_fov_deg &&
         view.metres_per_pixel == o.view.metres_per_pixel && style == o.style && method == o.method;
}

void DepthLayerImage::Draw(const DepthMeshFrame& depth, const Eigen::Isometry3f& upper_from_mesh,
                           const VirtualCamera& view, const Eigen::Isometry3d& upper_from_view,
                           const DepthLayerStyle& style, Method method) {
  if (!depth.traceable()) method = Method::kRaster;
  Key key;
  key.frame = &depth;
  key.capture_us = depth.mesh.capture_us;
  key.upper_from_mesh = upper_from_mesh.matrix();
  key.upper_from_view = upper_from_view.matrix();
  key.view = view;
  key.style = style;
  key.method = method;
  if (key.Same(key_)) return;
  key_ = key;
  const int old_width = width_;
  width_ = view.width;
  height_ = view.height;
  const size_t pixels = static_cast<size_t>(width_) * height_;
  // The mesh covers a few percent of a live view: clear only what the last draw wrote.
  if (rgba_.size() != pixels || distance_.size() != pixels || old_width != width_) {
    rgba_.assign(pixels, 0u);
    distance_.assign(pixels, std::numeric_limits<float>::infinity());
  } else if (!written_.empty()) {
    const size_t n = static_cast<size_t>(written_.x1 - written_.x0 + 1);
    for (int y = written_.y0; y <= written_.y1; ++y) {
      const size_t row = static_cast<size_t>(y) * width_ + written_.x0;
      std::fill_n(rgba_.begin() + row, n, 0u);
      std::fill_n(distance_.begin() + row, n, std::numeric_limits<float>::infinity());
    }
  }
  written_ = DomeRaster::PixelBounds();
  drawn_ = false;
  level_ = 0;
  finest_level_ = 0;
  colour_level_ = 0;
  const DepthMesh& mesh = depth.mesh;
  const unsigned layers = style.layers & (kDepthSurface | kDepthWireframe | kDepthPoints);
  if (layers == 0 || mesh.triangle_count() == 0) return;
  const Eigen::Isometry3f view_from_mesh = upper_from_view.inverse().cast<float>() * upper_from_mesh;
  // The triangles are chosen block by block (DepthMeshBlocks) when the raster draws coarser
  // grids; otherwise they are the full grid's.
  const bool by_blocks = method == Method::kRaster && !mesh.coarser.empty() &&
                         mesh.blocks.grids.size() == mesh.coarser.size() + 1 && style.shape_grid_max_px > 0.0f;
  if (by_blocks && style.colour_grid_max_px > 0.0f) {
    colour_level_ = DepthGridLevel(mesh, DepthGridSidePx(mesh, view, view_from_mesh), style.colour_grid_max_px);
  }
  // The surface's colours: a triangle's own corners when it belongs to the colour grid, else
  // (a coarser one) looked up in the colour grid at the point's place in the full grid (the
  // last column and row of a coarser grid are nearer than a stride to the one before; the
  // lookup takes them a stride apart, off by at most half a vertex along the mesh's edge).
  const DepthMeshLevel* colour_grid = colour_level_ > 0 ? &mesh.coarser[static_cast<size_t>(colour_level_ - 1)] : nullptr;
  const int colour_cols = colour_grid ? colour_grid->cols : mesh.cols;
  const int colour_rows = colour_grid ? colour_grid->rows : mesh.rows;
  const float colour_per_full = colour_grid ? 1.0f / static_cast<float>(colour_grid->stride) : 1.0f;
  const std::array<std::uint8_t, 3>* colour_rgb = colour_grid ? colour_grid->rgb.data() : mesh.rgb.data();
  const std::uint8_t* colour_valid = colour_grid ? colour_grid->valid.data() : mesh.valid.data();
  // Triangles name full-grid vertices, whichever grid they belong to (every grid's vertices
  // are full-grid ones, with their positions and heights); the colours of a grid's vertices
  // are its own, at (i >> grid, j >> grid), or its last column or row.
  const float* vertex_height = mesh.height_m.data();
  struct GridColours {
    const std::array<std::uint8_t, 3>* rgb;
    int cols, rows;
  };
  std::array<GridColours, 1 + DepthMesh::kMaxCoarser> grid_colours;
  grid_colours[0] = {mesh.rgb.data(), mesh.cols, mesh.rows};
  for (size_t l = 0; l < mesh.coarser.size() && l < DepthMesh::kMaxCoarser; ++l) {
    grid_colours[l + 1] = {mesh.coarser[l].rgb.data(), mesh.coarser[l].cols, mesh.coarser[l].rows};
  }
  // The colour of full-grid vertex v, at column and row g, in grid `grid`.
  auto vertex_rgb = [&](int grid, std::uint32_t v, const Eigen::Vector2f& g) -> const std::array<std::uint8_t, 3>* {
    const GridColours& c = grid_colours[static_cast<size_t>(grid)];
    if (grid == 0) return &c.rgb[v];
    const int i = static_cast<int>(g.x()), j = static_cast<int>(g.y());
    const int gi = i == mesh.cols - 1 ? c.cols - 1 : i >> grid, gj = j == mesh.rows - 1 ? c.rows - 1 : j >> grid;
    return &c.rgb[static_cast<size_t>(gj) * c.cols + gi];
  };

  const PixelRays rays(view, upper_from_view);
  const Eigen::Isometry3f mesh_from_upper = upper_from_mesh.inverse();
  const Eigen::Matrix3f mesh_rot = mesh_from_upper.linear();
  // One pixel to the right and one down in the mesh frame: a pinhole's direction before
  // normalising, an orthographic ray's origin.
  const Eigen::Matrix3f mesh_from_view_rot = mesh_rot * rays.rot;
  const float pixel_m = rays.pinhole ? 1.0f : rays.mpp;
  const Eigen::Vector3f pixel_step_in_mesh[2] = {pixel_m * mesh_from_view_rot.col(0), pixel_m * mesh_from_view_rot.col(1)};
  // Scratch shared by all views (see Bytes()), held only for this call.
  RasterLease lease;
  DomeRaster& raster = lease.raster();
  const std::vector<Eigen::Vector3f>& view_positions = raster.view_positions();
  const std::vector<std::uint32_t>* indices_drawn = &mesh.indices;
  const std::uint8_t* triangle_grid = nullptr;  // null: all of the full grid
  // The pixels to look at: for the raster only those it can have drawn, else the whole view.
  DomeRaster::PixelBounds scan{0, 0, width_ - 1, height_ - 1};
  if (method == Method::kRaster) {
    if (by_blocks) {
      BlockScratch& blocks = lease.blocks();
      BlockGrids(mesh, view, view_from_mesh, colour_level_, style.shape_grid_max_px, &blocks);
      level_ = std::max(0, DrawList(mesh, &blocks));
      finest_level_ = level_;
      for (const std::int8_t grid : blocks.block_grid) {
        if (grid >= 0) finest_level_ = std::min<int>(finest_level_, grid);
      }
      indices_drawn = &blocks.indices;
      triangle_grid = blocks.triangle_grid.data();
      raster.Draw(mesh.positions_in_upper, blocks.indices, view, view_from_mesh, nullptr, &blocks.used);
    } else {
      raster.Draw(mesh.positions_in_upper, mesh.indices, view, view_from_mesh);
    }
    scan = raster.bounds();
    if (scan.empty()) return;
  }
  const std::vector<std::uint32_t>& indices = *indices_drawn;
  written_ = scan;
  const bool need_grid = (layers & (kDepthWireframe | kDepthPoints)) != 0;
  const float wire_half = 0.5f * style.wire_width_px;
  const float wire_every = static_cast<float>(std::max(1, style.wire_every));
  const float inv_wire_every = 1.0f / wire_every;
  // How far from a line's centre, in pixels, it still covers some of a pixel (Coverage).
  const float wire_reach2 = (wire_half + 0.5f) * (wire_half + 0.5f);
  const int point_every = std::max(1, style.point_every);
  const int cols = mesh.cols;

  // The layers at pixel (x, y), where its ray crosses the triangle of `grid` with vertices k
  // (grid coordinates g, colours rgb) at barycentric coordinates (b1, b2) and distance t;
  // db[axis] is how much (b1, b2) change from there to the right (0) and lower (1)
  // neighbour's crossing of the same plane (when have_db). True when the pixel got a colour.
  auto shade = [&](int x, int y, const std::uint32_t k[3], int grid, const Eigen::Vector2f g[3],
                   const std::array<std::uint8_t, 3>* const rgb[3], float b1, float b2, float t, bool have_db,
                   const float db[2][2]) {
    // The raster and Embree may report a triangle for a pixel whose centre lies a hair
    // outside it (shared edges, float rounding): clamp into the triangle.
    b1 = std::clamp(b1, 0.0f, 1.0f);
    b2 = std::clamp(b2, 0.0f, 1.0f - b1);
    const float w[3] = {1.0f - b1 - b2, b1, b2};
    t = std::max(0.0f, t);
    float red = 0.0f, green = 0.0f, blue = 0.0f;
    float alpha = 0.0f;
    if (layers & kDepthSurface) {
      bool done = false;
      if (grid > colour_level_) {
        // Bilinear over the colour grid's valid vertices around the point; none valid (a hole
        // of the colour grid inside a triangle of the shape's): the corners' colours.
        const Eigen::Vector2f here = (w[0] * g[0] + w[1] * g[1] + w[2] * g[2]) * colour_per_full;
        const int i0 = std::min(static_cast<int>(here.x()), colour_cols - 2);
        const int j0 = std::min(static_cast<int>(here.y()), colour_rows - 2);
        const float ax = std::clamp(here.x() - i0, 0.0f, 1.0f), ay = std::clamp(here.y() - j0, 0.0f, 1.0f);
        const size_t q = static_cast<size_t>(j0) * colour_cols + i0;
        const size_t qs[4] = {q, q + 1, q + colour_cols, q + colour_cols + 1};
        const float ws[4] = {(1 - ax) * (1 - ay), ax * (1 - ay), (1 - ax) * ay, ax * ay};
        float sum = 0.0f;
        for (int i = 0; i < 4; ++i) {
          if (!colour_valid[qs[i]]) continue;
          const auto& c = colour_rgb[qs[i]];
          red += ws[i] * static_cast<float>(c[0]);
          green += ws[i] * static_cast<float>(c[1]);
          blue += ws[i] * static_cast<float>(c[2]);
          sum += ws[i];
        }
        if (sum > 1e-3f) {
          red /= sum;
          green /= sum;
          blue /= sum;
          done = true;
        } else {
          red = green = blue = 0.0f;
        }
      }
      if (!done) {
        for (int i = 0; i < 3; ++i) {
          const auto& c = *rgb[i];
          red += w[i] * static_cast<float>(c[0]);
          green += w[i] * static_cast<float>(c[1]);
          blue += w[i] * static_cast<float>(c[2]);
        }
      }
      alpha = 1.0f;
    }
    if (need_grid && have_db) {
      // Grid coordinates (vertex column, row) here, and their rate of change across the
      // screen: the grid's scale in pixels here.
      const Eigen::Vector2f here = w[0] * g[0] + w[1] * g[1] + w[2] * g[2];
      const Eigen::Vector2f g1 = g[1] - g[0], g2 = g[2] - g[0];
      Eigen::Matrix2f jac;  // d(grid) / d(pixel), columns x and y
      for (int axis = 0; axis < 2; ++axis) jac.col(axis) = db[axis][0] * g1 + db[axis][1] * g2;
      if (layers & kDepthPoints) {
        const Eigen::Vector2f nearest(point_every * std::round(here.x() / point_every),
                                      point_every * std::round(here.y() / point_every));
        const float det = jac.determinant();
        if (nearest.x() < static_cast<float>(cols) && nearest.y() < static_cast<float>(mesh.rows) &&
            std::abs(det) > 1e-12f) {
          const size_t kv = static_cast<size_t>(nearest.y()) * cols + static_cast<size_t>(nearest.x());
          if (mesh.valid[kv]) {
            const Eigen::Vector2f offset_px = jac.inverse() * (nearest - here);
            const auto& c = mesh.rgb[kv];
            Over(c, Coverage(offset_px.norm(), style.point_radius_px), &red, &green, &blue, &alpha);
          }
        }
      }
      if (layers & kDepthWireframe) {
        float cover = 0.0f;
        for (int axis = 0; axis < 2; ++axis) {
          // Grid coordinates are not negative: rounding is adding a half and truncating.
          const float v = here[axis];
          const float off = std::abs(v - wire_every * static_cast<float>(static_cast<int>(v * inv_wire_every + 0.5f)));
          // Most pixels lie farther from a line than its reach: no root, no division for them.
          const float rate2 = jac.row(axis).squaredNorm();  // (grid units per pixel across the line)^2
          if (off * off >= wire_reach2 * rate2 || rate2 <= 1e-18f) continue;
          cover = std::max(cover, Coverage(off / std::sqrt(rate2), wire_half));
        }
        if (cover > 0.0f) {
          const float h = w[0] * vertex_height[k[0]] + w[1] * vertex_height[k[1]] + w[2] * vertex_height[k[2]];
          const auto c = HeightColour(h, style.height_range_m);
          Over(c, cover, &red, &green, &blue, &alpha);
        }
      }
    }
    if (alpha <= 0.0f) return false;
    // Rounded by adding a half and truncating (all values are >= 0): lround is a call.
    std::uint32_t packed = static_cast<std::uint32_t>(std::min(1.0f, alpha) * 255.0f + 0.5f) << 24;
    packed |= static_cast<std::uint32_t>(std::clamp(red, 0.0f, 255.0f) + 0.5f);
    packed |= static_cast<std::uint32_t>(std::clamp(green, 0.0f, 255.0f) + 0.5f) << 8;
    packed |= static_cast<std::uint32_t>(std::clamp(blue, 0.0f, 255.0f) + 0.5f) << 16;
    if ((packed >> 24) == 0) return false;
    const size_t pixel = static_cast<size_t>(y) * width_ + x;
    rgba_[pixel] = packed;
    distance_[pixel] = t;
    return true;
  };
  auto grid_of = [cols](std::uint32_t v) {
    return Eigen::Vector2f(static_cast<float>(v % static_cast<std::uint32_t>(cols)),
                           static_cast<float>(v / static_cast<std::uint32_t>(cols)));
  };
  std::atomic<bool> any{false};
  tbb::parallel_for(tbb::blocked_range<int>(scan.y0, scan.y1 + 1, 8), [&](const tbb::blocked_range<int>& rows) {
    bool local_any = false;
    for (int y = rows.begin(); y != rows.end(); ++y) {
      if (method == Method::kRaster) {
        const std::uint32_t* raster_row = &raster.triangles()[static_cast<size_t>(y) * width_];
        // The row's triangles' corners, then their vertices, are fetched before the first is
        // shaded: neighbouring pixels name scattered triangles of a 1.8 MB index list, and
        // perf annotate had put a fifth of this loop's samples on loading the first corner.
        for (int x = scan.x0; x <= scan.x1; ++x) {
          if (raster_row[x] != DomeRaster::kNoTriangle) __builtin_prefetch(&indices[3 * static_cast<size_t>(raster_row[x])]);
        }
        for (int x = scan.x0; x <= scan.x1; ++x) {
          if (raster_row[x] == DomeRaster::kNoTriangle) continue;
          const std::uint32_t* k = &indices[3 * static_cast<size_t>(raster_row[x])];
          for (int i = 0; i < 3; ++i) __builtin_prefetch(&view_positions[k[i]]);
        }
        // In the raster's view frame, with the plane's forms set once per triangle: a
        // triangle covers a few pixels of a row, which share them.
        const float v = static_cast<float>(y) + 0.5f - rays.cy;
        std::uint32_t last = DomeRaster::kNoTriangle;
        bool usable = false;
        PlaneForms pf;
        std::uint32_t k[3] = {0, 0, 0};
        int grid = 0;
        Eigen::Vector2f g[3];
        const std::array<std::uint8_t, 3>* rgb[3] = {nullptr, nullptr, nullptr};
        for (int x = scan.x0; x <= scan.x1; ++x) {
          const std::uint32_t tri = raster_row[x];
          // Most pixels of a view do not see the mesh.
          if (tri == DomeRaster::kNoTriangle) continue;
          if (tri != last) {
            last = tri;
            grid = triangle_grid ? triangle_grid[tri] : 0;
            for (int i = 0; i < 3; ++i) {
              k[i] = indices[3 * static_cast<size_t>(tri) + i];
              g[i] = grid_of(k[i]);
              rgb[i] = vertex_rgb(grid, k[i], g[i]);
            }
            usable = pf.Set(view_positions[k[0]], view_positions[k[1]], view_positions[k[2]], rays.pinhole, rays.focal,
                            rays.mpp);
          }
          if (!usable) continue;
          const float u = static_cast<float>(x) + 0.5f - rays.cx;
          const float den = pf.d[0] * u + pf.d[1] * v + pf.d[2];
          if (den == 0.0f) continue;  // the ray runs along the plane
          const float n1 = pf.f1[0] * u + pf.f1[1] * v + pf.f1[2];
          const float n2 = pf.f2[0] * u + pf.f2[1] * v + pf.f2[2];
          const float nt = pf.ft[0] * u + pf.ft[1] * v + pf.ft[2];
          const float inv = 1.0f / den;
          const float b1 = n1 * inv, b2 = n2 * inv;
          const float t = nt * inv * (rays.pinhole ? std::sqrt(u * u + v * v + rays.focal * rays.focal) : 1.0f);
          float db[2][2];
          bool have_db = need_grid;
          for (int axis = 0; axis < 2 && have_db; ++axis) {
            const float dn = den + pf.d[axis];
            const float inv_n = dn != 0.0f ? 1.0f / dn : 0.0f;
            have_db = (nt + pf.ft[axis]) * inv_n > 0.0f;  // the neighbour's crossing is in front
            db[axis][0] = (n1 + pf.f1[axis]) * inv_n - b1;
            db[axis][1] = (n2 + pf.f2[axis]) * inv_n - b2;
          }
          local_any |= shade(x, y, k, grid, g, rgb, b1, b2, t, have_db, db);
        }
        continue;
      }
      for (int x = scan.x0; x <= scan.x1; ++x) {
        Eigen::Vector3f o, d;
        rays.Ray(x, y, &o, &d);
        const Eigen::Vector3f om = mesh_from_upper * o, dm = mesh_rot * d;
        RTCRayHit rh;
        rh.ray.org_x = om.x(); rh.ray.org_y = om.y(); rh.ray.org_z = om.z();
        rh.ray.dir_x = dm.x(); rh.ray.dir_y = dm.y(); rh.ray.dir_z = dm.z();
        rh.ray.tnear = 0.0f;
        rh.ray.tfar = std::numeric_limits<float>::infinity();
        rh.ray.time = 0.0f;
        rh.ray.mask = 0xFFFFFFFF;
        rh.ray.id = 0;
        rh.ray.flags = 0;
        rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
        rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
        RTCIntersectContext context;
        rtcInitIntersectContext(&context);
        rtcIntersect1(depth.scene(), &context, &rh);
        if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) continue;
        const auto tri = depth.geometry->Triangle(rh.hit.primID);
        const std::uint32_t k[3] = {tri[0], tri[1], tri[2]};
        const Eigen::Vector3f& p0 = mesh.positions_in_upper[k[0]];
        const Eigen::Vector3f& p1 = mesh.positions_in_upper[k[1]];
        const Eigen::Vector3f& p2 = mesh.positions_in_upper[k[2]];
        float t, b1, b2;
        if (!CrossPlane(p0, p1, p2, om, dm, &t, &b1, &b2)) continue;
        const Eigen::Vector2f g[3] = {grid_of(k[0]), grid_of(k[1]), grid_of(k[2])};
        const std::array<std::uint8_t, 3>* const rgb[3] = {&mesh.rgb[k[0]], &mesh.rgb[k[1]], &mesh.rgb[k[2]]};
        // The neighbours' rays from this one's: a pinhole's direction through pixel (u, v) is
        // M (u, v, f) / |(u, v, f)|, and the plane crossing's coordinates do not depend on the
        // direction's length; an orthographic ray moves its origin.
        float db[2][2];
        bool have_db = need_grid;
        const float inv_len =
            rays.pinhole ? 1.0f / std::sqrt(Eigen::Vector3f(x + 0.5f - rays.cx, y + 0.5f - rays.cy, rays.focal).squaredNorm())
                         : 0.0f;
        for (int axis = 0; axis < 2 && have_db; ++axis) {
          const Eigen::Vector3f& step = pixel_step_in_mesh[axis];
          const Eigen::Vector3f on = rays.pinhole ? om : Eigen::Vector3f(om + step);
          const Eigen::Vector3f dn = rays.pinhole ? Eigen::Vector3f(dm + inv_len * step) : dm;
          float tn = 0.0f, c1 = 0.0f, c2 = 0.0f;
          have_db = CrossPlane(p0, p1, p2, on, dn, &tn, &c1, &c2) && tn > 0.0f;
          db[axis][0] = c1 - b1;
          db[axis][1] = c2 - b2;
        }
        local_any |= shade(x, y, k, 0, g, rgb, b1, b2, t, have_db, db);
      }
    }
    if (local_any) any.store(true, std::memory_order_relaxed);
  });
  drawn_ = any.load();
}

}  // namespace excaview::scene
