// The dome as a texture: each sensor frame's blended camera colours on a fixed grid over the
// dome, shared by every viewer of that frame.
//
// Shading a dome point straight from the cameras (what Renderer does by default) needs, per
// view pixel, the point's place in every camera that images it (interpolated from its dome
// triangle's corners) and one or two bilinear samples from 12 MB camera images. For a viewer
// that moves, all of that is repeated for every pixel of every frame and every viewer. But the
// dome and the cameras are fixed in the upper frame: a point of the dome lands in the same
// camera pixels whatever the view. So the dome gets a fixed parametrisation, each texel its
// camera record once per rig (the same record a view cache keeps per pixel), and per sensor
// frame the texels are blended once (seed 000 Eq. 4-6 with that frame's camera masks). A view
// then finds its pixel's dome point analytically (a plane and a sphere), turns it into texture
// coordinates and takes one bilinear sample of the texture: a few nanoseconds per pixel, and
// the blending cost no longer grows with viewers.
//
// Two grids, each with coarser levels for views that see the dome from far:
//  - the ground disk, looking down, with texels of `ground_texel_m` out to
//    `ground_fine_radius_m` and growing with the square of the radius beyond (a camera's
//    footprint on the ground grows about so: the distance squared over the camera's height);
//  - the spherical wall, an octahedral map of the directions from the sphere's centre (the
//    apex in the middle, the part below the sphere's equator folded into the corners), with
//    texels of about `wall_texel_m`.
// Texels are blended lazily, in tiles of 32 x 32, by the first render that samples them: a
// frame costs only what its viewers see. Each tile keeps one extra row and column so that a
// bilinear sample never leaves its tile.
//
// The texture resamples the cameras once more than the direct path does, and the analytic dome
// is the polygon mesh's exact surface (they differ by the mesh's chord sag on the wall,
// millimetres): tests/sim/ground_truth_test.cc and fidelity_test.cc measure what that costs
// against the simulator, and that the tiles' borders, the wall's octant creases, the change
// of levels and the ground's rim draw no seams.
#pragma once

#include <atomic>
#include <cmath>
#include <cstdint>
#include <memory>
#include <mutex>
#include <vector>

#include <Eigen/Core>

#include "absl/status/statusor.h"
#include "scene/dome.h"

namespace excaview::scene {

struct DomeTextureOptions {
  double ground_texel_m = 0.01;
  double ground_fine_radius_m = 4.0;
  double wall_texel_m = 0.06;
};

// What shading one dome point from the cameras needs, fixed per rig: its dome triangle and
// where it lands in each camera that images it (the best kMaxCandidates by incidence angle,
// sorted). A view cache keeps one per pixel, the dome texture one per texel. 32 bytes.
struct DomeSampleRecord {
  static constexpr int kMaxCandidates = 4;
  static constexpr std::uint16_t kNoCamera = 0xF;
  static constexpr std::uint32_t kNoHit = 0xFFFFFFFFu;
  static constexpr float kIncidenceScale = 65535.0f / 3.2f;  // radians -> units

  std::uint32_t triangle = kNoHit;   // dome triangle, kNoHit where there is no dome point
  std::uint16_t cameras = 0xFFFF;    // candidate k's camera in nibble k, kNoCamera: none
  std::uint8_t levels = 0;           // candidate k's mip level in bits 2k..2k+1
  std::uint16_t incidence[kMaxCandidates];  // radians * kIncidenceScale
  std::uint16_t uv[2 * kMaxCandidates];     // pixel in the camera, 1 / 2^uv_shift px
};

enum class DomePart : std::uint8_t { kGround = 0, kWall = 1 };

// The parametrisation and the per-texel records; built once per rig by the renderer.
class DomeTextureLayout {
 public:
  static constexpr int kLevels = 3;
  static constexpr int kTileShift = 5;
  static constexpr int kTileTexels = 1 << kTileShift;
  static constexpr int kTileStride = kTileTexels + 1;  // a tile's row of texels, with its border
  static constexpr int kTileSize = kTileStride * kTileStride;

  struct Grid {
    int size = 0;   // texels per side (square)
    int tiles = 0;  // tiles per side
    int uv_shift = 4;  // fractional bits of the records' camera pixels
    // tiles * tiles tiles of kTileSize records, row-major in each: its texels and its border
    // (the right and lower neighbours' first column and row, the diagonal one's first record;
    // clamped at the edge), as its texels are laid out.
    std::vector<DomeSampleRecord> records;
  };

  // Checks the options against the dome (positive sizes, a texture of sane size) and lays out
  // the grids; the records are left empty for the renderer to fill.
  static absl::StatusOr<DomeTextureLayout> Create(const DomeOptions& dome, const DomeTextureOptions& options);

  const DomeTextureOptions& options() const { return options_; }
  const Grid& grid(DomePart part, int level) const { return grids_[static_cast<int>(part)][level]; }
  Grid& mutable_grid(DomePart part, int level) { return grids_[static_cast<int>(part)][level]; }

  // Level-0 texture coordinates (texel i covers [i, i + 1)) of the ground point (x, y, 0).
  void GroundCoord(float x, float y, float* u, float* v) const {
    const float r2 = x * x + y * y;
    float k = inv_texel_;
    if (r2 > fine_r2_) {
      const float r = std::sqrt(r2);
      k = rho_fine_ * (2.0f - fine_r_ / r) / r;
    }
    *u = ground_centre_ + x * k;
    *v = ground_centre_ + y * k;
  }
  // Level-0 texture coordinates of the wall point p (on the sphere).
  void WallCoord(const Eigen::Vector3f& p, float* u, float* v) const {
    float dx = p.x(), dy = p.y(), dz = p.z() - wall_centre_z_;
    const float inv = 1.0f / (std::abs(dx) + std::abs(dy) + std::abs(dz));
    dx *= inv;
    dy *= inv;
    if (dz < 0.0f) {
      const float fx = (1.0f - std::abs(dy)) * (dx < 0.0f ? -1.0f : 1.0f);
      dy = (1.0f - std::abs(dx)) * (dy < 0.0f ? -1.0f : 1.0f);
      dx = fx;
    }
    *u = (dx + 1.0f) * wall_half_size_;
    *v = (dy + 1.0f) * wall_half_size_;
  }
  // The dome point at level-0 texture coordinates (u, v), upper frame; false where the
  // coordinates are off the dome by more than a few texels (there is no record). Points just
  // past the ground's rim or below the wall's foot come back clamped onto the rim, so that
  // bilinear samples at the dome's seam see colours on both sides.
  bool GroundPoint(double u, double v, Eigen::Vector3d* p) const;
  bool WallPoint(double u, double v, Eigen::Vector3d* p) const;

  // The dome's surface, analytic: ground disk radius, sphere centre height and radius.
  float ground_radius() const { return ground_radius_; }
  float wall_centre_z() const { return wall_centre_z_; }
  float wall_radius() const { return wall_radius_; }

  size_t Bytes() const;

  // The ground map's constants, for vectorised callers: GroundCoord in pieces.
  float inv_texel() const { return inv_texel_; }
  float fine_radius() const { return fine_r_; }
  float rho_fine() const { return rho_fine_; }
  float ground_centre() const { return ground_centre_; }
  float wall_half_size() const { return wall_half_size_; }

 private:
  DomeTextureOptions options_;
  Grid grids_[2][kLevels];
  float ground_radius_ = 0, wall_centre_z_ = 0, wall_radius_ = 0;
  // Ground: rho(r) = r / texel up to the fine radius r0, rho0 (2 - r0 / r) beyond, with
  // rho0 = r0 / texel (rho_fine_).
  float inv_texel_ = 0, fine_r_ = 0, fine_r2_ = 0, rho_fine_ = 0, ground_centre_ = 0;
  float wall_half_size_ = 0;
  double rim_rho_ = 0;
};

// Frees texel storage that DomeTextureFrame mapped.
struct TexelUnmap {
  size_t bytes = 0;
  void operator()(std::uint32_t* p) const;
};

// Texel storage of finished frames, kept for the next ones. A frame's storage is mapped
// straight from the kernel, and the first write to each page of it faults: for a view that
// blends a few hundred tiles that was about a seventh of its frame. Storage handed back here
// keeps its pages, so a later frame writes into pages already there. Resident memory then
// grows, per spare region, to the tiles that any frame blended in it, at most one whole
// texture (about 19 MB with the default dome and texels). Thread-safe.
class DomeTexelPool {
 public:
  using Region = std::unique_ptr<std::uint32_t[], TexelUnmap>;
  // Regions of `bytes`; at most `max_spare` are kept, the rest unmapped when given back.
  DomeTexelPool(size_t bytes, int max_spare) : bytes_(bytes), max_spare_(max_spare) {}
  size_t region_bytes() const { return bytes_; }
  // A spare region if there is one, else a newly mapped one.
  Region Take();
  void Give(Region region);
  int spare() const;

 private:
  const size_t bytes_;
  const int max_spare_;
  mutable std::mutex mu_;
  std::vector<Region> spare_;
};

// One frame's texture, per render mode: tiles blended on demand. Thread-safe: any number of
// renders may sample it at once; the first to need a tile blends it, the others wait for it.
class DomeTextureFrame {
 public:
  // Storage from `pool` (which must have been made for `layout`: DomeTextureFrame::Bytes) and
  // back to it at the end, or mapped and unmapped for this frame alone without one.
  explicit DomeTextureFrame(const DomeTextureLayout& layout, std::shared_ptr<DomeTexelPool> pool = nullptr);
  ~DomeTextureFrame();
  DomeTextureFrame(const DomeTextureFrame&) = delete;
  DomeTextureFrame& operator=(const DomeTextureFrame&) = delete;
  // Texel storage one frame of `layout` needs (all parts and levels), bytes.
  static size_t StorageBytes(const DomeTextureLayout& layout);

  // 0xAABBGGRR texels of one tile (kTileSize, row stride kTileStride), or null if it is not
  // blended yet.
  const std::uint32_t* ReadyTile(DomePart part, int level, int tile) const {
    const Store& s = store_[static_cast<int>(part)][level];
    return s.state[tile].load(std::memory_order_acquire) == kReady ? s.texels + static_cast<size_t>(tile) * DomeTextureLayout::kTileSize
                                                                   : nullptr;
  }
  // Blends the tile with `fill(texels)` unless another thread does or did; returns its texels.
  template <typename Fill>
  const std::uint32_t* Tile(DomePart part, int level, int tile, Fill&& fill) const {
    if (const std::uint32_t* t = ReadyTile(part, level, tile)) return t;
    Store& s = store_[static_cast<int>(part)][level];
    std::uint32_t* texels = s.texels + static_cast<size_t>(tile) * DomeTextureLayout::kTileSize;
    std::uint8_t expected = kEmpty;
    if (s.state[tile].compare_exchange_strong(expected, kFilling, std::memory_order_acq_rel)) {
      fill(texels);
      tiles_filled_.fetch_add(1, std::memory_order_relaxed);
      s.state[tile].store(kReady, std::memory_order_release);
    } else {
      while (s.state[tile].load(std::memory_order_acquire) != kReady) Pause();
    }
    return texels;
  }
  // Tiles blended so far (all parts and levels).
  int tiles_filled() const { return tiles_filled_.load(std::memory_order_relaxed); }
  // Memory of the blended tiles (the rest is reserved address space that nothing touched).
  size_t Bytes() const { return static_cast<size_t>(tiles_filled()) * DomeTextureLayout::kTileSize * 4; }

 private:
  static constexpr std::uint8_t kEmpty = 0, kFilling = 1, kReady = 2;
  static void Pause();
  // Texel storage straight from the kernel (mmap), one region for all parts and levels: only
  // the pages of tiles that views blend ever become resident. Without a pool they leave with
  // the frame; with one they serve the next frames (DomeTexelPool). From the heap, the freed
  // blocks of earlier frames would be handed out at shifting addresses, and resident memory
  // would creep up with every frame until the heap had touched them all.
  struct Store {
    std::uint32_t* texels = nullptr;  // tiles * tiles tiles of kTileSize, in region_
    std::unique_ptr<std::atomic<std::uint8_t>[]> state;
  };
  std::shared_ptr<DomeTexelPool> pool_;
  DomeTexelPool::Region region_;
  mutable Store store_[2][DomeTextureLayout::kLevels];
  mutable std::atomic<int> tiles_filled_{0};
};

}  // namespace excaview::scene
