#include "scene/depth_mesh.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

#include "absl/strings/str_cat.h"

namespace excaview::scene {
namespace {

// The kept triangles of a `cols` x `rows` grid with depths `z` and returns `ok`, by the rules
// in the header (`jump_rel` already times the grid's step in pixels): emit(a, b, c, slot).
template <typename Emit>
void ForEachKeptTriangle(int cols, int rows, const float* z, const std::uint8_t* ok, float jump_abs, float jump_rel,
                         Emit emit) {
  auto keep = [&](std::uint32_t a, std::uint32_t b, std::uint32_t c) {
    if (!(ok[a] & ok[b] & ok[c])) return false;
    const float lo = std::min({z[a], z[b], z[c]}), hi = std::max({z[a], z[b], z[c]});
    return hi - lo <= jump_abs + jump_rel * lo;
  };
  const std::uint32_t row = static_cast<std::uint32_t>(cols);
  std::uint32_t slot = 0;
  for (int j = 0; j + 1 < rows; ++j) {
    for (int i = 0; i + 1 < cols; ++i, slot += 2) {
      const std::uint32_t a = static_cast<std::uint32_t>(j) * row + i, b = a + 1, c = a + row, d = c + 1;
      if (keep(a, c, d)) emit(a, c, d, slot);
      if (keep(a, d, b)) emit(a, d, b, slot + 1);
    }
  }
}

// ceil(2^20 / w) for w = 1..16: (n * kInverse[w]) >> 20 is n / w rounded down for every
// n < 4 104, since the error n * (kInverse[w] / 2^20 - 1 / w) stays under 1 / 256 and n / w's
// fraction under 15 / 16.
constexpr std::uint32_t kInverse[17] = {0,      1048576, 524288, 349526, 262144, 209716, 174763, 149797, 131072,
                                        116509, 104858,  95326,  87382,  80660,  74899,  69906,  65536};

// The coarser grids of a built mesh (header comment): each from the one before it.
void BuildCoarser(float jump_abs, float jump_rel_per_px, DepthMesh* mesh) {
  struct Source {
    int cols, rows, step_px;
    const Eigen::Vector3f* positions;
    const std::array<std::uint8_t, 3>* rgb;
    const float* height;
    const float* depth;
    const std::uint8_t* valid;
    const std::uint32_t* full_vertex;  // null: the full grid itself
  };
  Source src{mesh->cols,       mesh->rows,     mesh->step,           mesh->positions_in_upper.data(),
             mesh->rgb.data(), mesh->height_m.data(), mesh->depth_m.data(), mesh->valid.data(), nullptr};
  size_t levels = 0;
  for (int l = 1; l <= DepthMesh::kMaxCoarser; ++l) {
    // Every 2nd vertex, and the last one always, so that the grid covers what the full one
    // does: its last step may be half as wide.
    const int cols = src.cols / 2 + 1, rows = src.rows / 2 + 1;
    if (src.cols < 2 || src.rows < 2 || (cols >= src.cols && rows >= src.rows)) break;
    if (mesh->coarser.size() < static_cast<size_t>(l)) mesh->coarser.emplace_back();
    DepthMeshLevel& out = mesh->coarser[l - 1];
    out.stride = 1 << l;
    out.cols = cols;
    out.rows = rows;
    const size_t n = static_cast<size_t>(cols) * rows;
    out.positions_in_upper.resize(n);
    out.rgb.resize(n);
    out.height_m.resize(n);
    out.depth_m.resize(n);
    out.valid.resize(n);
    out.full_vertex.resize(n);
    // Which of the source's neighbours may share their colour: those without a depth jump to
    // the vertex by the source grid's own rule.
    const float jump_rel = jump_rel_per_px * static_cast<float>(src.step_px);
    for (int j = 0; j < rows; ++j) {
      for (int i = 0; i < cols; ++i) {
        const size_t k = static_cast<size_t>(j) * cols + i;
        const int si = std::min(2 * i, src.cols - 1), sj = std::min(2 * j, src.rows - 1);
        const size_t s = static_cast<size_t>(sj) * src.cols + si;
        out.positions_in_upper[k] = src.positions[s];
        out.height_m[k] = src.height[s];
        out.depth_m[k] = src.depth[s];
        out.valid[k] = src.valid[s];
        out.full_vertex[k] = src.full_vertex ? src.full_vertex[s] : static_cast<std::uint32_t>(s);
        if (!src.valid[s]) {
          out.rgb[k] = {0, 0, 0};
          continue;
        }
        const float zc = src.depth[s];
        int sum[3] = {0, 0, 0}, weight = 0;
        const int x0 = std::max(0, si - 1), x1 = std::min(src.cols - 1, si + 1);
        for (int y = std::max(0, sj - 1); y <= std::min(src.rows - 1, sj + 1); ++y) {
          const int wy = y == sj ? 2 : 1;
          const size_t row = static_cast<size_t>(y) * src.cols;
          for (int x = x0; x <= x1; ++x) {
            const size_t q = row + x;
            const float zq = src.depth[q];
            const bool joined = src.valid[q] && std::abs(zq - zc) <= jump_abs + jump_rel * std::min(zc, zq);
            const int w = joined ? wy * (x == si ? 2 : 1) : 0;
            for (int ch = 0; ch < 3; ++ch) sum[ch] += w * src.rgb[q][ch];
            weight += w;
          }
        }
        // Rounded (sum + weight / 2) / weight without a division (weight <= 16, sum <= 4080:
        // exact, see kInverse).
        for (int ch = 0; ch < 3; ++ch) {
          out.rgb[k][ch] = static_cast<std::uint8_t>(((sum[ch] + weight / 2) * kInverse[weight]) >> 20);
        }
      }
    }
    const int step_px = src.step_px * 2;
    out.indices.resize(6 * static_cast<size_t>(cols - 1) * (rows - 1));
    std::uint32_t* tri = out.indices.data();
    ForEachKeptTriangle(cols, rows, out.depth_m.data(), out.valid.data(), jump_abs,
                        jump_rel_per_px * static_cast<float>(step_px),
                        [&](std::uint32_t a, std::uint32_t b, std::uint32_t c, std::uint32_t) {
                          tri[0] = a, tri[1] = b, tri[2] = c;
                          tri += 3;
                        });
    out.indices.resize(static_cast<size_t>(tri - out.indices.data()));
    ++levels;
    src = Source{cols,           rows,           step_px,           out.positions_in_upper.data(), out.rgb.data(),
                 out.height_m.data(), out.depth_m.data(), out.valid.data(), out.full_vertex.data()};
  }
  mesh->coarser.resize(levels);
}

// The blocks of a built mesh with its coarser grids (DepthMeshBlocks).
void BuildBlocks(DepthMesh* mesh) {
  DepthMeshBlocks& out = mesh->blocks;
  constexpr int kQ = DepthMeshBlocks::kQuads;
  const int cols = mesh->cols, rows = mesh->rows;
  out.cols = (cols - 2) / kQ + 1;
  out.rows = (rows - 2) / kQ + 1;
  // Bounds: per row of vertices the box of each block column's span, merged into the blocks
  // whose vertices the row holds (a row on a block edge belongs to both).
  const size_t blocks = static_cast<size_t>(out.cols) * out.rows;
  out.bounds.assign(blocks, Eigen::AlignedBox3f());
  constexpr float kInf = std::numeric_limits<float>::infinity();
  for (int j = 0; j < rows; ++j) {
    const Eigen::Vector3f* p = &mesh->positions_in_upper[static_cast<size_t>(j) * cols];
    const std::uint8_t* ok = &mesh->valid[static_cast<size_t>(j) * cols];
    const int by0 = std::min(j / kQ, out.rows - 1), by1 = j % kQ == 0 && j > 0 ? j / kQ - 1 : by0;
    for (int bx = 0; bx < out.cols; ++bx) {
      const int i1 = std::min(kQ * bx + kQ, cols - 1);
      float x0 = kInf, y0 = kInf, z0 = kInf, x1 = -kInf, y1 = -kInf, z1 = -kInf;
      for (int i = kQ * bx; i <= i1; ++i) {
        if (!ok[i]) continue;
        x0 = std::min(x0, p[i].x()), y0 = std::min(y0, p[i].y()), z0 = std::min(z0, p[i].z());
        x1 = std::max(x1, p[i].x()), y1 = std::max(y1, p[i].y()), z1 = std::max(z1, p[i].z());
      }
      if (!(x0 <= x1)) continue;
      for (int by = by1; by <= by0; ++by) {
        Eigen::AlignedBox3f& box = out.bounds[static_cast<size_t>(by) * out.cols + bx];
        box.extend(Eigen::Vector3f(x0, y0, z0));
        box.extend(Eigen::Vector3f(x1, y1, z1));
      }
    }
  }
  // Runs: a grid's triangles are in the order of their quads' top-left corners (the header
  // comment), so one walk through them finds each row's runs.
  const size_t grids = 1 + mesh->coarser.size();
  out.grids.resize(grids);
  for (size_t g = 0; g < grids; ++g) {
    const DepthMeshLevel* level = g == 0 ? nullptr : &mesh->coarser[g - 1];
    const std::vector<std::uint32_t>& tris = level ? level->indices : mesh->indices;
    const std::uint32_t* full = level ? level->full_vertex.data() : nullptr;
    const std::uint32_t gcols = static_cast<std::uint32_t>(level ? level->cols : cols);
    const int grows = level ? level->rows : rows;
    DepthMeshBlocks::Grid& grid = out.grids[g];
    grid.stride = level ? level->stride : 1;
    grid.quad_rows = grows - 1;
    const std::uint32_t per_block = static_cast<std::uint32_t>(kQ / grid.stride);  // quad columns
    const size_t runs = static_cast<size_t>(grid.quad_rows) * out.cols;
    grid.run_start.resize(runs + 1);
    grid.run_first_column.resize(runs);
    grid.run_last_column.resize(runs);
    const size_t n = tris.size() / 3;
    grid.indices.resize(full ? 3 * n : 0);
    for (size_t k = 0; k < grid.indices.size(); ++k) grid.indices[k] = full[tris[k]];
    size_t t = 0;
    for (int r = 0; r < grid.quad_rows; ++r) {
      const std::uint32_t row = static_cast<std::uint32_t>(r) * gcols;
      for (int c = 0; c < out.cols; ++c) {
        const size_t run = static_cast<size_t>(r) * out.cols + c;
        grid.run_start[run] = static_cast<std::uint32_t>(t);
        const std::uint32_t first = static_cast<std::uint32_t>(c) * per_block;
        const std::uint32_t end = std::min(first + per_block, gcols - 1);  // past the block's quads
        std::uint8_t first_column = 0, last_column = 0;
        for (; t < n && tris[3 * t] < row + end; ++t) {
          const std::uint32_t i = tris[3 * t] - row;
          first_column += i == first;
          last_column += i == end - 1;
        }
        grid.run_first_column[run] = first_column;
        grid.run_last_column[run] = last_column;
      }
    }
    grid.run_start[runs] = static_cast<std::uint32_t>(t);
  }
}

}  // namespace

size_t DepthMesh::AppendBlock(int grid, int block, DepthMeshBlocks::Part part, std::vector<std::uint32_t>* out) const {
  using B = DepthMeshBlocks;
  const B::Grid& g = blocks.grids[static_cast<size_t>(grid)];
  const std::vector<std::uint32_t>& tris = grid == 0 ? indices : g.indices;
  const int bx = block % blocks.cols, by = block / blocks.cols;
  const int per_block = B::kQuads / g.stride;
  const int r0 = by * per_block, r1 = std::min(r0 + per_block, g.quad_rows);
  if (r0 >= r1) return 0;
  const int first = part == B::kBottom ? r1 - 1 : r0, last = part == B::kTop ? r0 : r1 - 1;
  size_t count = 0;
  for (int r = first; r <= last; ++r) {
    const size_t run = static_cast<size_t>(r) * blocks.cols + bx;
    std::uint32_t s = g.run_start[run], e = g.run_start[run + 1];
    if (part == B::kLeft) e = s + g.run_first_column[run];
    if (part == B::kRight) s = e - g.run_last_column[run];
    out->insert(out->end(), tris.begin() + 3 * static_cast<std::ptrdiff_t>(s), tris.begin() + 3 * static_cast<std::ptrdiff_t>(e));
    count += e - s;
  }
  return count;
}

size_t DepthMesh::valid_vertex_count() const {
  return static_cast<size_t>(std::count(valid.begin(), valid.end(), std::uint8_t{1}));
}

Eigen::Isometry3d DepthMesh::UpperNowFromMesh(double swing_now_rad) const {
  return MachineModel::BaseFromUpper(swing_now_rad).inverse() * base_from_upper;
}

void DepthMesh::PositionsInBase(std::vector<Eigen::Vector3f>* out) const {
  const Eigen::Matrix3f rot = base_from_upper.linear().cast<float>();
  const Eigen::Vector3f trans = base_from_upper.translation().cast<float>();
  out->resize(positions_in_upper.size());
  for (size_t k = 0; k < positions_in_upper.size(); ++k) (*out)[k] = rot * positions_in_upper[k] + trans;
}

absl::StatusOr<DepthMeshBuilder> DepthMeshBuilder::Create(const RgbdSensor& sensor) {
  if (auto s = ValidateRgbdSensor(sensor); !s.ok()) return s;
  DepthMeshBuilder builder;
  builder.sensor_ = sensor;
  const calib::PinholeModel& k = sensor.intrinsics;
  const int step = sensor.mesh.step;
  builder.cols_ = (k.width - 1) / step + 1;
  builder.rows_ = (k.height - 1) / step + 1;
  builder.ray_xy_per_z_.resize(static_cast<size_t>(builder.cols_) * builder.rows_);
  for (int j = 0; j < builder.rows_; ++j) {
    for (int i = 0; i < builder.cols_; ++i) {
      // Eq. 13 at unit depth; the pixel centre is at +0.5.
      const Eigen::Vector3d ray = SensorFromPixelDepth(k, Eigen::Vector2d(i * step + 0.5, j * step + 0.5), 1.0);
      builder.ray_xy_per_z_[static_cast<size_t>(j) * builder.cols_ + i] = ray.head<2>().cast<float>();
    }
  }
  return builder;
}

absl::Status DepthMeshBuilder::Build(const RgbdFrame& frame, const Eigen::Isometry3d& upper_from_sensor,
                                     const Eigen::Isometry3d& base_from_upper, DepthMesh* mesh) const {
  if (auto s = ValidateRgbdFrame(sensor_, frame); !s.ok()) return s;
  const int step = sensor_.mesh.step;
  const size_t n = static_cast<size_t>(cols_) * rows_;
  mesh->cols = cols_;
  mesh->rows = rows_;
  mesh->step = step;
  mesh->capture_us = frame.capture_us;
  mesh->upper_from_sensor = upper_from_sensor;
  mesh->base_from_upper = base_from_upper;
  mesh->positions_in_upper.resize(n);
  mesh->rgb.resize(n);
  mesh->height_m.resize(n);
  mesh->depth_m.resize(n);
  mesh->valid.resize(n);

  // Vertices: Eq. 13 through the precomputed rays, then upper_from_sensor.
  const Eigen::Matrix3f rot = upper_from_sensor.linear().cast<float>();
  const Eigen::Vector3f trans = upper_from_sensor.translation().cast<float>();
  const float min_z = static_cast<float>(sensor_.min_depth_m), max_z = static_cast<float>(sensor_.max_depth_m);
  constexpr float kUnit = static_cast<float>(kDepthUnitM);
  std::int64_t first_valid = -1, last_valid = -1;
  for (int j = 0; j < rows_; ++j) {
    const std::uint16_t* depth_row = frame.depth_mm.ptr<std::uint16_t>(j * step);
    const std::uint8_t* rgb_row = frame.rgb.ptr<std::uint8_t>(j * step);
    for (int i = 0; i < cols_; ++i) {
      const size_t k = static_cast<size_t>(j) * cols_ + i;
      const int u = i * step;
      const float z = depth_row[u] * kUnit;
      if (depth_row[u] == 0 || z < min_z || z > max_z) {
        mesh->valid[k] = 0;
        mesh->depth_m[k] = 0.0f;
        mesh->height_m[k] = 0.0f;
        mesh->rgb[k] = {0, 0, 0};
        // Stand in for the hole with the last vertex on the surface (patched below for the ones
        // before the first), so degenerate triangles stay where the surface is.
        if (last_valid >= 0) mesh->positions_in_upper[k] = mesh->positions_in_upper[last_valid];
        continue;
      }
      const Eigen::Vector2f& xy = ray_xy_per_z_[k];
      const Eigen::Vector3f p = rot * Eigen::Vector3f(xy.x() * z, xy.y() * z, z) + trans;
      mesh->positions_in_upper[k] = p;
      mesh->height_m[k] = p.z();
      mesh->depth_m[k] = z;
      mesh->rgb[k] = {rgb_row[3 * u], rgb_row[3 * u + 1], rgb_row[3 * u + 2]};
      mesh->valid[k] = 1;
      if (first_valid < 0) first_valid = static_cast<std::int64_t>(k);
      last_valid = static_cast<std::int64_t>(k);
    }
  }
  if (first_valid < 0) {
    return absl::InvalidArgumentError(absl::StrCat("RGB-D sensor '", sensor_.id, "': depth frame at ",
                                                   frame.capture_us, " us has no returns in [", sensor_.min_depth_m,
                                                   ", ", sensor_.max_depth_m, "] m"));
  }
  for (std::int64_t k = 0; k < first_valid; ++k) mesh->positions_in_upper[k] = mesh->positions_in_upper[first_valid];

  // Triangles: both halves of every quad, kept by the rules in the header.
  // Written through raw pointers into vectors sized for every slot, then cut to what was kept:
  // growing a vector per triangle costs more than the test itself.
  const size_t max_triangles = mesh->max_triangle_count();
  mesh->indices.resize(3 * max_triangles);
  mesh->triangle_slots.resize(max_triangles);
  std::uint32_t* out = mesh->indices.data();
  std::uint32_t* out_slot = mesh->triangle_slots.data();
  const float jump_abs = static_cast<float>(sensor_.mesh.jump_abs_m);
  const float jump_rel_per_px = static_cast<float>(sensor_.mesh.jump_rel_per_px);
  ForEachKeptTriangle(cols_, rows_, mesh->depth_m.data(), mesh->valid.data(), jump_abs,
                      jump_rel_per_px * static_cast<float>(step),
                      [&](std::uint32_t a, std::uint32_t b, std::uint32_t c, std::uint32_t slot) {
                        out[0] = a, out[1] = b, out[2] = c;
                        out += 3;
                        *out_slot++ = slot;
                      });
  mesh->indices.resize(static_cast<size_t>(out - mesh->indices.data()));
  mesh->triangle_slots.resize(static_cast<size_t>(out_slot - mesh->triangle_slots.data()));
  if (mesh->indices.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("RGB-D sensor '", sensor_.id, "': depth frame at ",
                                                   frame.capture_us,
                                                   " us has returns but no triangle without a depth jump or hole"));
  }
  BuildCoarser(jump_abs, jump_rel_per_px, mesh);
  BuildBlocks(mesh);
  return absl::OkStatus();
}

// --- Embree geometry ---

absl::StatusOr<std::unique_ptr<DepthMeshGeometry>> DepthMeshGeometry::Create(std::shared_ptr<EmbreeDevice> device,
                                                                             size_t max_vertices, size_t max_triangles,
                                                                             DepthBvhUpdate mode) {
  if (max_vertices == 0 || max_triangles == 0 || max_vertices > (1u << 30) || max_triangles > (1u << 30)) {
    return absl::InvalidArgumentError(absl::StrCat("depth mesh capacity of ", max_vertices, " vertices and ",
                                                   max_triangles, " triangles is out of range"));
  }
  if (mode == DepthBvhUpdate::kNone) {
    return absl::InvalidArgumentError("a depth mesh geometry needs a BVH update mode (refit or rebuild), not none");
  }
  std::unique_ptr<DepthMeshGeometry> g(new DepthMeshGeometry());
  g->device_ = std::move(device);
  g->mode_ = mode;
  g->max_vertices_ = max_vertices;
  g->max_triangles_ = max_triangles;
  g->scene_ = rtcNewScene(g->device_->get());
  // A two-level build (scene quality LOW) is what makes Embree honour the geometry's own
  // quality, REFIT included; the dynamic flag tells it the scene changes every frame. Compact
  // leaves (indices, not copies of the vertices) halve what a refit has to rewrite; measured
  // 10-30 % faster updates at step 2.
  rtcSetSceneFlags(g->scene_, RTC_SCENE_FLAG_DYNAMIC | RTC_SCENE_FLAG_COMPACT);
  rtcSetSceneBuildQuality(g->scene_, RTC_BUILD_QUALITY_LOW);
  g->geometry_ = rtcNewGeometry(g->device_->get(), RTC_GEOMETRY_TYPE_TRIANGLE);
  // Which mesh vertices each primitive is made of (what Triangle() answers).
  g->own_triangles_.assign(3 * max_triangles, 0);
  g->triangles_ = g->own_triangles_.data();
  if (mode == DepthBvhUpdate::kRefit) {
    // Embree refits only when nothing but the vertex buffer changed (a changed index buffer
    // makes it rebuild, with its slower SAH builder). So every grid slot gets three vertices of
    // its own and a fixed index buffer; a dropped triangle collapses its three onto one point.
    rtcSetGeometryBuildQuality(g->geometry_, RTC_BUILD_QUALITY_REFIT);
    g->vertices_ = static_cast<Eigen::Vector3f*>(rtcSetNewGeometryBuffer(
        g->geometry_, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, sizeof(Eigen::Vector3f), 3 * max_triangles));
    auto* index = static_cast<std::uint32_t*>(rtcSetNewGeometryBuffer(
        g->geometry_, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(std::uint32_t), max_triangles));
    if (g->vertices_ != nullptr && index != nullptr) {
      std::memset(static_cast<void*>(g->vertices_), 0, 3 * max_triangles * sizeof(Eigen::Vector3f));
      for (std::uint32_t i = 0; i < 3 * max_triangles; ++i) index[i] = i;
    }
  } else {
    rtcSetGeometryBuildQuality(g->geometry_, RTC_BUILD_QUALITY_LOW);
    g->own_vertices_.assign(max_vertices + 1, Eigen::Vector3f::Zero());
    g->vertices_ = g->own_vertices_.data();
  }
  rtcAttachGeometryByID(g->scene_, g->geometry_, 0);
  if (auto s = g->device_->TakeError(); !s.ok() || g->vertices_ == nullptr || g->triangles_ == nullptr) {
    return absl::InternalError(absl::StrCat("cannot make the depth mesh geometry: ", s.message()));
  }
  return g;
}

DepthMeshGeometry::~DepthMeshGeometry() {
  if (geometry_ != nullptr) rtcReleaseGeometry(geometry_);
  if (scene_ != nullptr) rtcReleaseScene(scene_);
}

absl::Status DepthMeshGeometry::Update(const DepthMesh& mesh) {
  const size_t n = mesh.vertex_count();
  const size_t slots = mesh.max_triangle_count();
  if (n > max_vertices_ || slots > max_triangles_ || n == 0 || mesh.triangle_count() == 0) {
    return absl::OutOfRangeError(absl::StrCat("depth mesh of ", n, " vertices and ", slots,
                                              " grid triangles does not fit a geometry made for ", max_vertices_,
                                              " and ", max_triangles_, " (or is empty)"));
  }
  if (mode_ == DepthBvhUpdate::kRefit) {
    // Every slot in order: the kept triangle if the mesh has it, else three copies of the
    // quad's first corner (a point on or next to the surface, so the BVH's bounds stay local).
    // Slots past the mesh's grid collapse onto vertex 0.
    const Eigen::Vector3f* p = mesh.positions_in_upper.data();
    const std::uint32_t* kept = mesh.indices.data();
    const std::uint32_t* kept_slot = mesh.triangle_slots.data();
    const std::uint32_t* kept_end = kept_slot + mesh.triangle_slots.size();
    std::uint32_t* tri = triangles_;
    Eigen::Vector3f* v = vertices_;
    const std::uint32_t cols = static_cast<std::uint32_t>(mesh.cols);
    std::uint32_t slot = 0;
    for (std::uint32_t j = 0; j + 1 < static_cast<std::uint32_t>(mesh.rows); ++j) {
      for (std::uint32_t i = 0; i + 1 < cols; ++i) {
        const std::uint32_t a = j * cols + i;
        for (int half = 0; half < 2; ++half, ++slot, tri += 3, v += 3) {
          if (kept_slot != kept_end && *kept_slot == slot) {
            tri[0] = kept[0];
            tri[1] = kept[1];
            tri[2] = kept[2];
            kept += 3;
            ++kept_slot;
          } else {
            tri[0] = tri[1] = tri[2] = a;
          }
          v[0] = p[tri[0]];
          v[1] = p[tri[1]];
          v[2] = p[tri[2]];
        }
      }
    }
    std::fill(tri, triangles_ + 3 * max_triangles_, 0u);
    std::fill(v, vertices_ + 3 * max_triangles_, p[0]);
    rtcUpdateGeometryBuffer(geometry_, RTC_BUFFER_TYPE_VERTEX, 0);
    primitive_count_ = max_triangles_;
  } else {
    std::memcpy(static_cast<void*>(vertices_), mesh.positions_in_upper.data(), n * sizeof(Eigen::Vector3f));
    std::memcpy(triangles_, mesh.indices.data(), mesh.indices.size() * sizeof(std::uint32_t));
    primitive_count_ = mesh.triangle_count();
    // Sharing the same buffers with new counts is how Embree 3 takes a changing triangle count.
    rtcSetSharedGeometryBuffer(geometry_, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, vertices_, 0,
                               sizeof(Eigen::Vector3f), n);
    rtcSetSharedGeometryBuffer(geometry_, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, triangles_, 0,
                               3 * sizeof(std::uint32_t), primitive_count_);
  }
  rtcCommitGeometry(geometry_);
  rtcCommitScene(scene_);
  if (auto s = device_->TakeError(); !s.ok()) {
    return absl::InternalError(absl::StrCat("depth mesh commit failed: ", s.message()));
  }
  return absl::OkStatus();
}

}  // namespace excaview::scene
