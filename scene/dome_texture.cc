#include "scene/dome_texture.h"

#include <sys/mman.h>

#include <algorithm>
#include <new>
#include <thread>

#if defined(__x86_64__) || defined(_M_X64)
#include <immintrin.h>
#endif

#include "absl/strings/str_cat.h"

namespace excaview::scene {
namespace {

// Texels past the dome's edge that still get a (clamped) record, so that bilinear samples at
// the ground's rim and the wall's foot never mix in black.
constexpr double kEdgeTexels = 3.0;
// No grid may exceed this many texels per side (a typo in a texel size would otherwise ask for
// gigabytes).
constexpr int kMaxGridSize = 8192;

}  // namespace

absl::StatusOr<DomeTextureLayout> DomeTextureLayout::Create(const DomeOptions& dome, const DomeTextureOptions& options) {
  if (!(options.ground_texel_m > 0) || !(options.wall_texel_m > 0) || !(options.ground_fine_radius_m > 0)) {
    return absl::InvalidArgumentError(absl::StrCat("dome texture: texel sizes and the fine radius must be positive (ground ",
                                                   options.ground_texel_m, " m, wall ", options.wall_texel_m,
                                                   " m, fine radius ", options.ground_fine_radius_m, " m)"));
  }
  DomeTextureLayout l;
  l.options_ = options;
  l.ground_radius_ = static_cast<float>(dome.ground_radius_m);
  const double h = std::sqrt(std::max(0.0, dome.radius_m * dome.radius_m - dome.ground_radius_m * dome.ground_radius_m));
  l.wall_centre_z_ = static_cast<float>(h);
  l.wall_radius_ = static_cast<float>(dome.radius_m);

  // Ground: rho(r) in texels; past the fine radius the texel size is texel (r / r0)^2, so
  // rho = rho0 (2 - r0 / r) with rho0 = r0 / texel, which meets the inner part with the same slope.
  const double s0 = options.ground_texel_m;
  const double r0 = std::min(options.ground_fine_radius_m, dome.ground_radius_m);
  l.inv_texel_ = static_cast<float>(1.0 / s0);
  l.fine_r_ = static_cast<float>(r0);
  l.fine_r2_ = static_cast<float>(r0 * r0);
  l.rho_fine_ = static_cast<float>(r0 / s0);
  l.rim_rho_ = r0 / s0 + (r0 / s0) * (1.0 - r0 / dome.ground_radius_m);
  const double ground_size = 2.0 * std::ceil(l.rim_rho_ + kEdgeTexels + 1.0);
  // Wall: the octahedral square's area 4 holds the sphere's 4 pi R^2.
  const double wall_size = std::ceil(std::sqrt(4.0 * M_PI) * dome.radius_m / options.wall_texel_m);
  if (ground_size > kMaxGridSize || wall_size > kMaxGridSize) {
    return absl::InvalidArgumentError(absl::StrCat("dome texture: ", ground_size, " x ", ground_size, " ground and ", wall_size,
                                                   " x ", wall_size, " wall texels; at most ", kMaxGridSize,
                                                   " per side (texels too small for the dome)"));
  }
  l.ground_centre_ = static_cast<float>(ground_size / 2.0);
  l.wall_half_size_ = static_cast<float>(wall_size / 2.0);
  for (int part = 0; part < 2; ++part) {
    int size = static_cast<int>(part == 0 ? ground_size : wall_size);
    for (int level = 0; level < kLevels; ++level, size = (size + 1) / 2) {
      Grid& g = l.grids_[part][level];
      g.size = size;
      g.tiles = (size + kTileTexels - 1) / kTileTexels;
    }
  }
  return l;
}

bool DomeTextureLayout::GroundPoint(double u, double v, Eigen::Vector3d* p) const {
  const double dx = u - ground_centre_, dy = v - ground_centre_;
  const double rho = std::hypot(dx, dy);
  if (rho > rim_rho_ + kEdgeTexels) return false;
  const double rho_c = std::min(rho, rim_rho_ * (1.0 - 1e-6));  // clamped onto the rim
  double r;
  if (rho_c <= rho_fine_) {
    r = rho_c / inv_texel_;
  } else {
    r = fine_r_ / (2.0 - rho_c / rho_fine_);
  }
  r = std::min(r, static_cast<double>(ground_radius_) * (1.0 - 1e-5));
  if (rho < 1e-9) {
    *p = Eigen::Vector3d::Zero();
  } else {
    *p = Eigen::Vector3d(dx / rho * r, dy / rho * r, 0.0);
  }
  return true;
}

bool DomeTextureLayout::WallPoint(double u, double v, Eigen::Vector3d* p) const {
  double x = u / wall_half_size_ - 1.0, y = v / wall_half_size_ - 1.0;
  x = std::clamp(x, -1.0, 1.0);
  y = std::clamp(y, -1.0, 1.0);
  double z = 1.0 - std::abs(x) - std::abs(y);
  if (z < 0.0) {
    const double fx = (1.0 - std::abs(y)) * (x < 0.0 ? -1.0 : 1.0);
    y = (1.0 - std::abs(x)) * (y < 0.0 ? -1.0 : 1.0);
    x = fx;
  }
  Eigen::Vector3d d = Eigen::Vector3d(x, y, z).normalized();
  // The wall's foot: the direction from the centre to the rim makes sin(elevation) = -h / R.
  const double foot = -static_cast<double>(wall_centre_z_) / wall_radius_;
  if (d.z() < foot) {
    // Below the foot: clamp onto the rim along the same azimuth, within a few texels.
    const double texel_rad = 2.0 / (wall_half_size_ * 2.0) * 1.8;  // about a texel, radians
    if (std::asin(std::clamp(d.z(), -1.0, 1.0)) < std::asin(foot) - kEdgeTexels * texel_rad) return false;
    const double horizontal = std::hypot(d.x(), d.y());
    const double c = std::sqrt(std::max(0.0, 1.0 - foot * foot));
    d = horizontal > 1e-9 ? Eigen::Vector3d(d.x() / horizontal * c, d.y() / horizontal * c, foot) : Eigen::Vector3d(c, 0, foot);
    d.z() += 1e-6;  // just above the rim
    d.normalize();
  }
  *p = Eigen::Vector3d(0.0, 0.0, wall_centre_z_) + static_cast<double>(wall_radius_) * d;
  return true;
}

size_t DomeTextureLayout::Bytes() const {
  size_t n = 0;
  for (const auto& part : grids_)
    for (const Grid& g : part) n += g.records.capacity() * sizeof(DomeSampleRecord);
  return n;
}

namespace {

DomeTexelPool::Region MapRegion(size_t bytes) {
  void* p = mmap(nullptr, bytes, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS | MAP_NORESERVE, -1, 0);
  if (p == MAP_FAILED) throw std::bad_alloc();
  return DomeTexelPool::Region(static_cast<std::uint32_t*>(p), TexelUnmap{bytes});
}

}  // namespace

DomeTexelPool::Region DomeTexelPool::Take() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (!spare_.empty()) {
      Region r = std::move(spare_.back());
      spare_.pop_back();
      return r;
    }
  }
  return MapRegion(bytes_);
}

void DomeTexelPool::Give(Region region) {
  std::lock_guard<std::mutex> lock(mu_);
  if (static_cast<int>(spare_.size()) < max_spare_ && region.get_deleter().bytes == bytes_) spare_.push_back(std::move(region));
  // else: unmapped as `region` goes
}

int DomeTexelPool::spare() const {
  std::lock_guard<std::mutex> lock(mu_);
  return static_cast<int>(spare_.size());
}

size_t DomeTextureFrame::StorageBytes(const DomeTextureLayout& layout) {
  size_t bytes = 0;
  for (int part = 0; part < 2; ++part) {
    for (int level = 0; level < DomeTextureLayout::kLevels; ++level) {
      const DomeTextureLayout::Grid& g = layout.grid(static_cast<DomePart>(part), level);
      bytes += static_cast<size_t>(g.tiles) * g.tiles * DomeTextureLayout::kTileSize * sizeof(std::uint32_t);
    }
  }
  return bytes;
}

DomeTextureFrame::DomeTextureFrame(const DomeTextureLayout& layout, std::shared_ptr<DomeTexelPool> pool)
    : pool_(std::move(pool)) {
  const size_t bytes = StorageBytes(layout);
  region_ = pool_ && pool_->region_bytes() == bytes ? pool_->Take() : MapRegion(bytes);
  std::uint32_t* next = region_.get();
  for (int part = 0; part < 2; ++part) {
    for (int level = 0; level < DomeTextureLayout::kLevels; ++level) {
      const DomeTextureLayout::Grid& g = layout.grid(static_cast<DomePart>(part), level);
      const size_t tiles = static_cast<size_t>(g.tiles) * g.tiles;
      Store& s = store_[part][level];
      s.texels = next;
      next += tiles * DomeTextureLayout::kTileSize;
      s.state.reset(new std::atomic<std::uint8_t>[tiles]());
    }
  }
}

DomeTextureFrame::~DomeTextureFrame() {
  if (pool_) pool_->Give(std::move(region_));
}

void TexelUnmap::operator()(std::uint32_t* p) const {
  if (p != nullptr) munmap(p, bytes);
}

void DomeTextureFrame::Pause() {
#if defined(__x86_64__) || defined(_M_X64)
  _mm_pause();
#else
  std::this_thread::yield();
#endif
}

}  // namespace excaview::scene
