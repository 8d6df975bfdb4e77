#include "scene/renderer.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <cstring>
#include <tuple>

#if defined(__SSSE3__) && defined(__SSE4_1__)
#include <immintrin.h>
#endif
#include <cmath>
#include <limits>
#include <map>

#include <opencv2/imgproc.hpp>
#include <tbb/parallel_for.h>
#include <tbb/task_group.h>

#include "absl/strings/str_cat.h"

namespace excaview::scene {
namespace {

constexpr int kTile = 4;  // 4 x 4 pixel tiles: one packet of 16 coherent rays

// Where an RGB8 image is sampled bilinearly at (U, V) in 1/16 px (pixel centres at +8),
// clamped at the border: the top-left texel and the fractions in 1/16 (0 - 16), which keeps
// the whole blend in integers. At the last row or column the pair steps back one texel with
// the full weight on the far one, so a pair of texels always exists.
struct TapPlace {
  int x0, y0, fx, fy;
};
inline TapPlace ClampedTap(int U, int V, int cols, int rows) {
  const int x = std::max(U - 8, 0), y = std::max(V - 8, 0);
  TapPlace t{x >> 4, y >> 4, x & 15, y & 15};
  if (t.x0 >= cols - 1) { t.x0 = cols - 2; t.fx = 16; }
  if (t.y0 >= rows - 1) { t.y0 = rows - 2; t.fy = 16; }
  return t;
}
struct Taps {
  const std::uint8_t* p;
  size_t step;
  int fx, fy;
};
inline Taps BilinearTaps(const FrameState::MipPlane& img, int U, int V) {
  const TapPlace t = ClampedTap(U, V, img.cols, img.rows);
  return {img.data + static_cast<size_t>(t.y0) * img.step + 3 * static_cast<size_t>(t.x0), img.step, t.fx, t.fy};
}
// 256 times the bilinear value of channel `ch`: the weights are products of the fractions
// and sum to 256.
inline int BilinearSum(const Taps& t, int ch) {
  const int top = (16 - t.fx) * t.p[ch] + t.fx * t.p[3 + ch];
  const int bottom = (16 - t.fx) * t.p[t.step + ch] + t.fx * t.p[t.step + 3 + ch];
  return (16 - t.fy) * top + t.fy * bottom;
}

#if defined(__SSSE3__) && defined(__SSE4_1__)
// Two horizontally adjacent texels as 16-bit lanes r0 r1 g0 g1 b0 b1 0 0, for pmaddwd. Loaded
// as 4 + 2 bytes straight into the register: a wider load could pass the image's end, and
// assembling the bytes on the stack stalls store forwarding.
inline __m128i TexelPair(const std::uint8_t* p) {
  std::uint32_t lo;
  std::uint16_t hi;
  std::memcpy(&lo, p, 4);
  std::memcpy(&hi, p + 4, 2);
  const __m128i v = _mm_insert_epi16(_mm_cvtsi32_si128(static_cast<int>(lo)), hi, 2);
  return _mm_shuffle_epi8(v, _mm_setr_epi8(0, -1, 3, -1, 1, -1, 4, -1, 2, -1, 5, -1, -1, -1, -1, -1));
}
// BilinearSum of R, G and B as int32 lanes R G B 0: along each row first (pmaddwd of the
// texel pair with 16 - fx and fx), then the two rows' sums (at most 4080, so they pair up as
// 16-bit lanes) with 16 - fy and fy.
inline __m128i BilinearSum(const Taps& t) {
  const __m128i across = _mm_set1_epi32((t.fx << 16) | (16 - t.fx));
  const __m128i top = _mm_madd_epi16(TexelPair(t.p), across);
  const __m128i bottom = _mm_madd_epi16(TexelPair(t.p + t.step), across);
  return _mm_madd_epi16(_mm_or_si128(top, _mm_slli_epi32(bottom, 16)), _mm_set1_epi32((t.fy << 16) | (16 - t.fy)));
}
#endif

#if defined(__SSSE3__) && defined(__SSE4_1__)
// The bilinear weights of every pair of fractions (0 - 16 sixteenths: 16 takes the right or
// bottom texel whole), as the 16-bit lanes the sample multiplies by: top texels w00 x4, w10
// x4; bottom texels w01 x4, w11 x4. Loading them (9 kB, stays in L1) is cheaper than
// assembling the lanes from the fractions per sample.
struct alignas(16) BilinearKernel {
  std::int16_t top[8], bottom[8];
};
constexpr int kKernelSide = 17;
constexpr std::array<BilinearKernel, kKernelSide * kKernelSide> MakeBilinearKernels() {
  std::array<BilinearKernel, kKernelSide * kKernelSide> table{};
  for (int fy = 0; fy < kKernelSide; ++fy) {
    for (int fx = 0; fx < kKernelSide; ++fx) {
      BilinearKernel& k = table[static_cast<size_t>(fy * kKernelSide + fx)];
      for (int i = 0; i < 4; ++i) {
        k.top[i] = static_cast<std::int16_t>((16 - fx) * (16 - fy));
        k.top[i + 4] = static_cast<std::int16_t>(fx * (16 - fy));
        k.bottom[i] = static_cast<std::int16_t>((16 - fx) * fy);
        k.bottom[i + 4] = static_cast<std::int16_t>(fx * fy);
      }
    }
  }
  return table;
}
constexpr std::array<BilinearKernel, kKernelSide * kKernelSide> kBilinearKernels = MakeBilinearKernels();

// Bilinear sample of 0xAABBGGRR texels at p (top left) with fractions fx, fy in 1/16 (0 - 16),
// as one such texel.
inline std::uint32_t BilinearRgbaTexel(const std::uint32_t* p, int stride, int fx, int fy) {
  const BilinearKernel& kernel = kBilinearKernels[static_cast<size_t>(fy * kKernelSide + fx)];
  // Texel pairs as 16-bit lanes; weights sum to 256, so every partial sum fits unsigned 16 bits.
  const __m128i r0 = _mm_cvtepu8_epi16(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(p)));
  const __m128i r1 = _mm_cvtepu8_epi16(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(p + stride)));
  const __m128i k0 = _mm_load_si128(reinterpret_cast<const __m128i*>(kernel.top));
  const __m128i k1 = _mm_load_si128(reinterpret_cast<const __m128i*>(kernel.bottom));
  __m128i sum = _mm_add_epi16(_mm_mullo_epi16(r0, k0), _mm_mullo_epi16(r1, k1));
  sum = _mm_add_epi16(sum, _mm_srli_si128(sum, 8));
  sum = _mm_srli_epi16(_mm_add_epi16(sum, _mm_set1_epi16(128)), 8);
  return static_cast<std::uint32_t>(_mm_cvtsi128_si32(_mm_packus_epi16(sum, sum)));
}
#endif

// The same as RGB bytes.
inline void BilinearRgba(const std::uint32_t* p, int stride, int fx, int fy, std::uint8_t* out) {
#if defined(__SSSE3__) && defined(__SSE4_1__)
  const std::uint32_t packed = BilinearRgbaTexel(p, stride, fx, fy);
  out[0] = packed & 0xFF; out[1] = (packed >> 8) & 0xFF; out[2] = (packed >> 16) & 0xFF;
#else
  const int w00 = (16 - fx) * (16 - fy), w10 = fx * (16 - fy), w01 = (16 - fx) * fy, w11 = fx * fy;
  for (int ch = 0; ch < 3; ++ch) {
    auto c = [ch](std::uint32_t t) { return static_cast<int>((t >> (8 * ch)) & 0xFF); };
    out[ch] = static_cast<std::uint8_t>((c(p[0]) * w00 + c(p[1]) * w10 + c(p[stride]) * w01 + c(p[stride + 1]) * w11 + 128) >> 8);
  }
#endif
}

#if defined(__SSSE3__) && defined(__SSE4_1__)
// The analytic dome (ground disk and wall sphere, either face) under four pixels (px, py:
// positions relative to the view's centre), without branches: both surfaces and both texture
// maps are evaluated for every lane and the nearer hit selected. The directions stay
// unnormalised (hit points do not need it); the distance along the unit ray comes from their
// length.
struct DomeLanes {
  __m128 t, u, v;  // distance along the unit ray, level-0 texture coordinates
  __m128 s;  // distance along the unnormalised direction (a pinhole's R (px, py, f))
  __m128 x, y;  // the hit point in the upper frame (x, y)
  int hit, ground, octant[3];  // movemasks: hit, on the ground, signs of the wall point
};
// Level-0 ground texture coordinates of ground points (x, y, 0) (DomeTextureLayout::GroundCoord):
// rho(r) / r = (2 rho0 - rho0 r0 / r) / r beyond the fine radius, 1 / r from rsqrt and one
// Newton step.
inline void GroundMap(const DomeTextureLayout& tex, __m128 x, __m128 y, __m128* u, __m128* v) {
  const __m128 r2 = _mm_max_ps(_mm_add_ps(_mm_mul_ps(x, x), _mm_mul_ps(y, y)), _mm_set1_ps(1e-12f));
  __m128 inv_r = _mm_rsqrt_ps(r2);
  inv_r = _mm_mul_ps(_mm_mul_ps(_mm_set1_ps(0.5f), inv_r),
                     _mm_sub_ps(_mm_set1_ps(3.0f), _mm_mul_ps(_mm_mul_ps(r2, inv_r), inv_r)));
  const __m128 k_outer = _mm_mul_ps(_mm_sub_ps(_mm_set1_ps(2.0f * tex.rho_fine()),
                                               _mm_mul_ps(_mm_set1_ps(tex.rho_fine() * tex.fine_radius()), inv_r)),
                                    inv_r);
  const __m128 k = _mm_blendv_ps(_mm_set1_ps(tex.inv_texel()), k_outer, _mm_cmpgt_ps(r2, _mm_set1_ps(tex.fine_radius() * tex.fine_radius())));
  const __m128 gc = _mm_set1_ps(tex.ground_centre());
  *u = _mm_add_ps(gc, _mm_mul_ps(x, k));
  *v = _mm_add_ps(gc, _mm_mul_ps(y, k));
}

[[gnu::always_inline]] inline DomeLanes EvalDome(const PixelRays& rays, const DomeTextureLayout& tex, __m128 px, __m128 py) {
  const float rg2 = tex.ground_radius() * tex.ground_radius();
  const float cz = tex.wall_centre_z(), R2 = tex.wall_radius() * tex.wall_radius();
  const __m128 zero = _mm_setzero_ps(), one = _mm_set1_ps(1.0f), vinf = _mm_set1_ps(std::numeric_limits<float>::infinity());
  const __m128 sign_bit = _mm_set1_ps(-0.0f);
  auto abs_ps = [&](__m128 a) { return _mm_andnot_ps(sign_bit, a); };
  auto copysign1 = [&](__m128 a) { return _mm_or_ps(one, _mm_and_ps(sign_bit, a)); };  // +-1 by a's sign
  const Eigen::Matrix3f& R = rays.rot;
  __m128 ox, oy, oz, dx, dy, dz, len;
  auto lin = [&](int r, __m128 a, __m128 b, __m128 c) {
    return _mm_add_ps(_mm_add_ps(_mm_mul_ps(_mm_set1_ps(R(r, 0)), a), _mm_mul_ps(_mm_set1_ps(R(r, 1)), b)),
                      _mm_mul_ps(_mm_set1_ps(R(r, 2)), c));
  };
  if (rays.pinhole) {
    const __m128 f = _mm_set1_ps(rays.focal);
    dx = lin(0, px, py, f); dy = lin(1, px, py, f); dz = lin(2, px, py, f);
    len = _mm_sqrt_ps(_mm_add_ps(_mm_add_ps(_mm_mul_ps(dx, dx), _mm_mul_ps(dy, dy)), _mm_mul_ps(dz, dz)));
    ox = _mm_set1_ps(rays.trans.x()); oy = _mm_set1_ps(rays.trans.y()); oz = _mm_set1_ps(rays.trans.z());
  } else {
    const __m128 m = _mm_set1_ps(rays.mpp);
    const __m128 a = _mm_mul_ps(px, m), b = _mm_mul_ps(py, m);
    ox = _mm_add_ps(lin(0, a, b, zero), _mm_set1_ps(rays.trans.x()));
    oy = _mm_add_ps(lin(1, a, b, zero), _mm_set1_ps(rays.trans.y()));
    oz = _mm_add_ps(lin(2, a, b, zero), _mm_set1_ps(rays.trans.z()));
    dx = _mm_set1_ps(R(0, 2)); dy = _mm_set1_ps(R(1, 2)); dz = _mm_set1_ps(R(2, 2));
    len = one;
  }
  // Ground disk (a ray along the ground never meets it: t is then inf or NaN and fails).
  const __m128 tg = _mm_div_ps(_mm_sub_ps(zero, oz), dz);
  const __m128 gx = _mm_add_ps(ox, _mm_mul_ps(tg, dx)), gy = _mm_add_ps(oy, _mm_mul_ps(tg, dy));
  const __m128 on_ground = _mm_and_ps(_mm_cmpgt_ps(tg, zero),
                                      _mm_cmple_ps(_mm_add_ps(_mm_mul_ps(gx, gx), _mm_mul_ps(gy, gy)), _mm_set1_ps(rg2)));
  const __m128 t_ground = _mm_blendv_ps(vinf, tg, on_ground);
  // Wall sphere, |o + t D - c|^2 = R^2 with a = |D|^2: t = (-b -+ sqrt(b^2 - a q)) / a; the
  // nearer root above the ground, else the farther.
  const __m128 ocz = _mm_sub_ps(oz, _mm_set1_ps(cz));
  const __m128 a2 = _mm_mul_ps(len, len), inv_a2 = _mm_div_ps(one, a2);
  const __m128 b = _mm_add_ps(_mm_add_ps(_mm_mul_ps(ox, dx), _mm_mul_ps(oy, dy)), _mm_mul_ps(ocz, dz));
  const __m128 q = _mm_sub_ps(_mm_add_ps(_mm_add_ps(_mm_mul_ps(ox, ox), _mm_mul_ps(oy, oy)), _mm_mul_ps(ocz, ocz)), _mm_set1_ps(R2));
  const __m128 disc = _mm_sub_ps(_mm_mul_ps(b, b), _mm_mul_ps(a2, q));
  const __m128 sq = _mm_sqrt_ps(_mm_max_ps(disc, zero));
  const __m128 t1 = _mm_mul_ps(_mm_sub_ps(_mm_sub_ps(zero, b), sq), inv_a2);
  const __m128 t2 = _mm_mul_ps(_mm_sub_ps(sq, b), inv_a2);
  const __m128 real = _mm_cmpge_ps(disc, zero);
  auto wall_ok = [&](__m128 t) {
    return _mm_and_ps(_mm_and_ps(real, _mm_cmpgt_ps(t, zero)), _mm_cmpge_ps(_mm_add_ps(oz, _mm_mul_ps(t, dz)), zero));
  };
  const __m128 t_wall = _mm_blendv_ps(_mm_blendv_ps(vinf, t2, wall_ok(t2)), t1, wall_ok(t1));
  const __m128 ground = _mm_cmple_ps(t_ground, t_wall);
  const __m128 t = _mm_min_ps(t_ground, t_wall);
  const __m128 hx = _mm_add_ps(ox, _mm_mul_ps(t, dx)), hy = _mm_add_ps(oy, _mm_mul_ps(t, dy));
  const __m128 hz = _mm_sub_ps(_mm_add_ps(oz, _mm_mul_ps(t, dz)), _mm_set1_ps(cz));
  __m128 ug, vg;
  GroundMap(tex, hx, hy, &ug, &vg);
  // Wall map: octahedral, the lower half folded outwards.
  const __m128 l1 = _mm_div_ps(one, _mm_max_ps(_mm_add_ps(_mm_add_ps(abs_ps(hx), abs_ps(hy)), abs_ps(hz)), _mm_set1_ps(1e-12f)));
  const __m128 nx = _mm_mul_ps(hx, l1), ny = _mm_mul_ps(hy, l1);
  const __m128 below = _mm_cmplt_ps(hz, zero);
  const __m128 fx = _mm_blendv_ps(nx, _mm_mul_ps(_mm_sub_ps(one, abs_ps(ny)), copysign1(nx)), below);
  const __m128 fy = _mm_blendv_ps(ny, _mm_mul_ps(_mm_sub_ps(one, abs_ps(nx)), copysign1(ny)), below);
  const __m128 wh = _mm_set1_ps(tex.wall_half_size());
  const __m128 uw = _mm_mul_ps(_mm_add_ps(fx, one), wh), vw = _mm_mul_ps(_mm_add_ps(fy, one), wh);
  DomeLanes l;
  l.t = _mm_mul_ps(t, len);
  l.s = t;
  l.x = hx;
  l.y = hy;
  l.u = _mm_blendv_ps(uw, ug, ground);
  l.v = _mm_blendv_ps(vw, vg, ground);
  l.hit = _mm_movemask_ps(_mm_cmplt_ps(t, vinf));
  l.ground = _mm_movemask_ps(ground);
  l.octant[0] = _mm_movemask_ps(hx);
  l.octant[1] = _mm_movemask_ps(hy);
  l.octant[2] = _mm_movemask_ps(hz);
  return l;
}
#endif

// Where a sample of the dome texture at (u, v) falls (1/16 texel at its level, texel centres
// at +8): its tile, its top-left texel's place in the tile's texels and the 4-bit fractions,
// clamped at the grid's last texel.
struct TexturePlace {
  int tile, offset, fx, fy;
};
inline TexturePlace PlaceInTexture(const DomeTextureLayout::Grid& g, int u, int v) {
  constexpr int kShift = DomeTextureLayout::kTileShift, kMask = DomeTextureLayout::kTileTexels - 1;
  const unsigned x = static_cast<unsigned>(std::max(u - 8, 0)), y = static_cast<unsigned>(std::max(v - 8, 0));
  unsigned tx = x >> 4, ty = y >> 4;
  int fx = static_cast<int>(x & 15), fy = static_cast<int>(y & 15);
  const unsigned last = static_cast<unsigned>(g.size - 1);
  if (tx >= last) { tx = last; fx = 0; }
  if (ty >= last) { ty = last; fy = 0; }
  return {static_cast<int>((ty >> kShift) * static_cast<unsigned>(g.tiles) + (tx >> kShift)),
          static_cast<int>((ty & kMask) * DomeTextureLayout::kTileStride + (tx & kMask)), fx, fy};
}

#if defined(__SSSE3__) && defined(__SSE4_1__)
// PlaceInTexture for four samples at once, the same integer steps: tile, offset and fractions
// into the four entries at `out`.
inline void PlaceInTexture4(const DomeTextureLayout::Grid& g, __m128i u, __m128i v, int* tile, int* offset, int* fx,
                            int* fy) {
  constexpr int kShift = DomeTextureLayout::kTileShift, kMask = DomeTextureLayout::kTileTexels - 1;
  const __m128i zero = _mm_setzero_si128(), fifteen = _mm_set1_epi32(15), last = _mm_set1_epi32(g.size - 1);
  const __m128i x = _mm_max_epi32(_mm_sub_epi32(u, _mm_set1_epi32(8)), zero);
  const __m128i y = _mm_max_epi32(_mm_sub_epi32(v, _mm_set1_epi32(8)), zero);
  __m128i tx = _mm_srli_epi32(x, 4), ty = _mm_srli_epi32(y, 4);
  // At or past the last texel: the last texel, whole.
  const __m128i end_x = _mm_cmpgt_epi32(tx, _mm_sub_epi32(last, _mm_set1_epi32(1)));
  const __m128i end_y = _mm_cmpgt_epi32(ty, _mm_sub_epi32(last, _mm_set1_epi32(1)));
  tx = _mm_min_epi32(tx, last);
  ty = _mm_min_epi32(ty, last);
  _mm_storeu_si128(reinterpret_cast<__m128i*>(fx), _mm_andnot_si128(end_x, _mm_and_si128(x, fifteen)));
  _mm_storeu_si128(reinterpret_cast<__m128i*>(fy), _mm_andnot_si128(end_y, _mm_and_si128(y, fifteen)));
  _mm_storeu_si128(reinterpret_cast<__m128i*>(tile),
                   _mm_add_epi32(_mm_mullo_epi32(_mm_srli_epi32(ty, kShift), _mm_set1_epi32(g.tiles)), _mm_srli_epi32(tx, kShift)));
  const __m128i mask = _mm_set1_epi32(kMask);
  _mm_storeu_si128(reinterpret_cast<__m128i*>(offset),
                   _mm_add_epi32(_mm_mullo_epi32(_mm_and_si128(ty, mask), _mm_set1_epi32(DomeTextureLayout::kTileStride)),
                                 _mm_and_si128(tx, mask)));
}
#endif

#if defined(__AVX2__)
// GroundMap and PlaceInTexture4 for eight lanes: the same operations lane by lane, for a
// smooth block's row of eight pixels in one vector where the build has AVX2.
inline void GroundMap8(const DomeTextureLayout& tex, __m256 x, __m256 y, __m256* u, __m256* v) {
  const __m256 r2 = _mm256_max_ps(_mm256_add_ps(_mm256_mul_ps(x, x), _mm256_mul_ps(y, y)), _mm256_set1_ps(1e-12f));
  __m256 inv_r = _mm256_rsqrt_ps(r2);
  inv_r = _mm256_mul_ps(_mm256_mul_ps(_mm256_set1_ps(0.5f), inv_r),
                        _mm256_sub_ps(_mm256_set1_ps(3.0f), _mm256_mul_ps(_mm256_mul_ps(r2, inv_r), inv_r)));
  const __m256 k_outer = _mm256_mul_ps(_mm256_sub_ps(_mm256_set1_ps(2.0f * tex.rho_fine()),
                                                     _mm256_mul_ps(_mm256_set1_ps(tex.rho_fine() * tex.fine_radius()), inv_r)),
                                       inv_r);
  const __m256 k = _mm256_blendv_ps(_mm256_set1_ps(tex.inv_texel()), k_outer,
                                    _mm256_cmp_ps(r2, _mm256_set1_ps(tex.fine_radius() * tex.fine_radius()), _CMP_GT_OQ));
  const __m256 gc = _mm256_set1_ps(tex.ground_centre());
  *u = _mm256_add_ps(gc, _mm256_mul_ps(x, k));
  *v = _mm256_add_ps(gc, _mm256_mul_ps(y, k));
}
inline void PlaceInTexture8(const DomeTextureLayout::Grid& g, __m256i u, __m256i v, int* tile, int* offset, int* fx,
                            int* fy) {
  constexpr int kShift = DomeTextureLayout::kTileShift, kMask = DomeTextureLayout::kTileTexels - 1;
  const __m256i zero = _mm256_setzero_si256(), fifteen = _mm256_set1_epi32(15), last = _mm256_set1_epi32(g.size - 1);
  const __m256i x = _mm256_max_epi32(_mm256_sub_epi32(u, _mm256_set1_epi32(8)), zero);
  const __m256i y = _mm256_max_epi32(_mm256_sub_epi32(v, _mm256_set1_epi32(8)), zero);
  __m256i tx = _mm256_srli_epi32(x, 4), ty = _mm256_srli_epi32(y, 4);
  const __m256i end_x = _mm256_cmpgt_epi32(tx, _mm256_sub_epi32(last, _mm256_set1_epi32(1)));
  const __m256i end_y = _mm256_cmpgt_epi32(ty, _mm256_sub_epi32(last, _mm256_set1_epi32(1)));
  tx = _mm256_min_epi32(tx, last);
  ty = _mm256_min_epi32(ty, last);
  _mm256_store_si256(reinterpret_cast<__m256i*>(fx), _mm256_andnot_si256(end_x, _mm256_and_si256(x, fifteen)));
  _mm256_store_si256(reinterpret_cast<__m256i*>(fy), _mm256_andnot_si256(end_y, _mm256_and_si256(y, fifteen)));
  _mm256_store_si256(reinterpret_cast<__m256i*>(tile), _mm256_add_epi32(_mm256_mullo_epi32(_mm256_srli_epi32(ty, kShift), _mm256_set1_epi32(g.tiles)),
                                                                        _mm256_srli_epi32(tx, kShift)));
  const __m256i mask = _mm256_set1_epi32(kMask);
  _mm256_store_si256(reinterpret_cast<__m256i*>(offset),
                     _mm256_add_epi32(_mm256_mullo_epi32(_mm256_and_si256(ty, mask), _mm256_set1_epi32(DomeTextureLayout::kTileStride)),
                                      _mm256_and_si256(tx, mask)));
}
#endif

// A camera chosen for a dome point: its pixel in 1/16 px and its incidence in ViewCache units.
struct Pick {
  int camera = -1;
  int u = 0, v = 0;  // at level 0
  int incidence = 0;
  int level = 0;
};

using Planes = std::vector<std::array<FrameState::MipPlane, FrameState::kMipLevels>>;

// Mip level for a footprint of `f` level-0 pixels per output pixel: the coarsest whose
// pixels are not larger than the footprint, so nothing gets blurrier than the view itself.
// From the squared footprint (camera pixels per view pixel, squared): level 0 below 2 px,
// level 1 below 4 px, else level 2.
inline int MipLevel(float f2) { return f2 < 4.0f ? 0 : (f2 < 16.0f || FrameState::kMipLevels < 3) ? 1 : 2; }
// Rounds a non-negative value to the nearest integer (ties up), without lround's call.
inline int RoundNonNegative(float x) { return static_cast<int>(x + 0.5f); }

// Seed 000 Eq. 5 in two steps: where the picks sample (PlaceBlend), then the blend
// (SampleBlend), so that a row of texels can have all its camera pixels fetched before it
// reads the first. `weight_a` (0..256) is the better camera a's; black when no camera is left.
// A camera given at reduced size has no finer levels: its picks sample its first level.
struct BlendTaps {
  Taps a, b;
  int weight_a;
  int cameras;  // 0: black; 1: a alone; 2: a and b
};
inline BlendTaps PlaceBlend(const Planes& planes, Pick a, Pick b, int weight_a) {
  BlendTaps out;
  out.weight_a = weight_a;
  out.cameras = a.camera < 0 ? 0 : (b.camera >= 0 && weight_a < 256) ? 2 : 1;
  if (out.cameras == 0) return out;
  const FrameState::MipPlane& pa = planes[a.camera][a.level];
  out.a = BilinearTaps(pa, a.u >> pa.level, a.v >> pa.level);
  if (out.cameras == 2) {
    const FrameState::MipPlane& pb = planes[b.camera][b.level];
    out.b = BilinearTaps(pb, b.u >> pb.level, b.v >> pb.level);
  }
  return out;
}
inline void PrefetchBlend(const BlendTaps& t) {
  if (t.cameras == 0) return;
  __builtin_prefetch(t.a.p);
  __builtin_prefetch(t.a.p + t.a.step);
  if (t.cameras == 2) {
    __builtin_prefetch(t.b.p);
    __builtin_prefetch(t.b.p + t.b.step);
  }
}
#if defined(__SSSE3__) && defined(__SSE4_1__)
// The same as one 0xAABBGGRR texel, opaque.
inline std::uint32_t SampleBlendTexel(const BlendTaps& t) {
  if (t.cameras == 0) return 0xFF000000u;
  __m128i v;
  if (t.cameras == 2) {
    // At most 65280 * 256 per lane: int32 holds it.
    const __m128i sum = _mm_add_epi32(_mm_mullo_epi32(BilinearSum(t.a), _mm_set1_epi32(t.weight_a)),
                                      _mm_mullo_epi32(BilinearSum(t.b), _mm_set1_epi32(256 - t.weight_a)));
    v = _mm_srli_epi32(_mm_add_epi32(sum, _mm_set1_epi32(32768)), 16);
  } else {
    v = _mm_srli_epi32(_mm_add_epi32(BilinearSum(t.a), _mm_set1_epi32(128)), 8);
  }
  return 0xFF000000u | static_cast<std::uint32_t>(_mm_cvtsi128_si32(_mm_packus_epi16(_mm_packs_epi32(v, v), v)));
}
#else
inline void SampleBlend(const BlendTaps& t, std::uint8_t* out);
inline std::uint32_t SampleBlendTexel(const BlendTaps& t) {
  std::uint8_t rgb[3];
  SampleBlend(t, rgb);
  return 0xFF000000u | rgb[0] | (static_cast<std::uint32_t>(rgb[1]) << 8) | (static_cast<std::uint32_t>(rgb[2]) << 16);
}
#endif
inline void SampleBlend(const BlendTaps& t, std::uint8_t* out) {
  if (t.cameras == 0) {
    out[0] = out[1] = out[2] = 0;
    return;
  }
#if defined(__SSSE3__) && defined(__SSE4_1__)
  const std::uint32_t texel = SampleBlendTexel(t);
  out[0] = texel & 0xFF; out[1] = (texel >> 8) & 0xFF; out[2] = (texel >> 16) & 0xFF;
#else
  const bool both = t.cameras == 2;
  if (!both) {
    for (int ch = 0; ch < 3; ++ch) out[ch] = static_cast<std::uint8_t>((BilinearSum(t.a, ch) + 128) >> 8);
    return;
  }
  for (int ch = 0; ch < 3; ++ch) {
    out[ch] = static_cast<std::uint8_t>(
        (BilinearSum(t.a, ch) * t.weight_a + BilinearSum(t.b, ch) * (256 - t.weight_a) + 32768) >> 16);
  }
#endif
}
inline void BlendPicks(const Planes& planes, Pick a, Pick b, int weight_a, std::uint8_t* out) {
  SampleBlend(PlaceBlend(planes, a, b, weight_a), out);
}

// The two cameras a texture record offers that `allowed` keeps: its candidates are sorted by
// incidence, so the first two allowed are the two with the smallest angles. Returns how many.
inline int SelectPicks(const DomeSampleRecord& record, CameraMask allowed, int to16, Pick picks[2]) {
  auto pick = [&](int k, int cam) {
    return Pick{cam, record.uv[2 * k] << to16, record.uv[2 * k + 1] << to16, record.incidence[k],
                (record.levels >> (2 * k)) & 3};
  };
  // Most points are hidden from none of the cameras that image them: then the first two
  // candidates, without the loop's branches (kNoCamera's bit is never set).
  const int c0 = record.cameras & 0xF, c1 = (record.cameras >> 4) & 0xF;
  if (((allowed >> c0) & (allowed >> c1) & 1) != 0) {
    picks[0] = pick(0, c0);
    picks[1] = pick(1, c1);
    return 2;
  }
  int n = 0;
  for (int k = 0; k < DomeSampleRecord::kMaxCandidates; ++k) {
    const int cam = (record.cameras >> (4 * k)) & 0xF;
    if (cam == DomeSampleRecord::kNoCamera) break;
    if (!(allowed & (1u << cam))) continue;
    picks[n] = pick(k, cam);
    if (++n == 2) break;
  }
  return n;
}

// A texture record's blend (Eq. 4-6) under the triangle masks, placed: black where the
// record has no dome point. `weight` is Renderer::BlendWeight.
template <class Weight>
inline BlendTaps RecordTaps(const Planes& planes, const CameraMask* tri_mask, const DomeSampleRecord& record, int to16,
                            Weight weight) {
  if (record.triangle == DomeSampleRecord::kNoHit) {
    BlendTaps none;
    none.cameras = 0;
    return none;
  }
  Pick picks[2];
  const int n = SelectPicks(record, tri_mask[record.triangle], to16, picks);
  return PlaceBlend(planes, picks[0], picks[1], n == 2 ? weight(picks[1].incidence - picks[0].incidence) : 256);
}

// A texture's mip levels as 0xAABBGGRR texels: level 0 is `rgb` itself, each next one half as
// wide (area average), down to where a level would be narrower than 2 texels.
std::vector<cv::Mat> RgbaLevels(const cv::Mat& rgb) {
  std::vector<cv::Mat> levels(1);
  cv::cvtColor(rgb, levels[0], cv::COLOR_RGB2RGBA);
  while (std::min(levels.back().cols, levels.back().rows) >= 4) {
    cv::Mat next;
    cv::resize(levels.back(), next, cv::Size((levels.back().cols + 1) / 2, (levels.back().rows + 1) / 2), 0, 0,
               cv::INTER_AREA);
    levels.push_back(std::move(next));
  }
  return levels;
}

// Level-0 texels per metre of each triangle's surface: the square root of its texture area
// over its surface area. Infinite for a triangle without area, so that it takes the
// coarsest level.
std::vector<float> TexelsPerMetre(const TriangleMesh& mesh, const cv::Mat& texture) {
  std::vector<float> out(mesh.num_triangles());
  const double texels = static_cast<double>(texture.cols) * texture.rows;
  for (size_t t = 0; t < out.size(); ++t) {
    const std::uint32_t* i = &mesh.indices[3 * t];
    const Eigen::Vector2f a = mesh.uvs[i[1]] - mesh.uvs[i[0]], b = mesh.uvs[i[2]] - mesh.uvs[i[0]];
    const double uv_area = 0.5 * std::abs(static_cast<double>(a.x()) * b.y() - static_cast<double>(a.y()) * b.x()) * texels;
    const double area = 0.5 * static_cast<double>(
        (mesh.positions[i[1]] - mesh.positions[i[0]]).cross(mesh.positions[i[2]] - mesh.positions[i[0]]).norm());
    out[t] = area > 0.0 ? static_cast<float>(std::sqrt(uv_area / area)) : std::numeric_limits<float>::infinity();
  }
  return out;
}

// floor(log2(x)) for x >= 1 from the float's exponent (x < 1: 0), capped at `max`.
inline int FloorLog2(float x, int max) {
  if (!(x >= 2.0f)) return 0;
  std::uint32_t bits;
  std::memcpy(&bits, &x, 4);
  return std::min(static_cast<int>((bits >> 23) & 0xFF) - 127, max);
}

inline std::uint8_t Mix8(int a, int b, int weight_a) {
  return static_cast<std::uint8_t>((a * weight_a + b * (256 - weight_a) + 128) >> 8);
}

std::vector<CameraMask> TriangleMasks(const std::vector<std::uint32_t>& indices, const std::vector<CameraMask>& vertex) {
  std::vector<CameraMask> out(indices.size() / 3);
  for (size_t t = 0; t < out.size(); ++t) {
    out[t] = vertex[indices[3 * t]] & vertex[indices[3 * t + 1]] & vertex[indices[3 * t + 2]];
  }
  return out;
}

// Marks the tiles that the spheres' projections can touch. Each sphere's bounding box is
// projected (conservative for a pinhole as long as the box is in front of the eye).
void MarkSphereTiles(const std::vector<BoundingSphere>& spheres, const VirtualCamera& view,
                     const Eigen::Isometry3f& view_from_upper, int tiles_x, int tiles_y, std::vector<std::uint8_t>* tiles) {
  const float focal = static_cast<float>(view.FocalPx());
  const float mpp = static_cast<float>(view.metres_per_pixel);
  const float cx = 0.5f * view.width, cy = 0.5f * view.height;
  for (const BoundingSphere& s : spheres) {
    const Eigen::Vector3f c = view_from_upper * s.center;
    float u0, v0, u1, v1;
    if (view.projection == Projection::kPinhole) {
      if (c.z() - s.radius < 1e-3f) {  // reaches behind the eye: anywhere
        std::fill(tiles->begin(), tiles->end(), 1);
        return;
      }
      u0 = v0 = std::numeric_limits<float>::infinity();
      u1 = v1 = -u0;
      for (float dz : {-s.radius, s.radius}) {
        const float z = c.z() + dz;
        for (float dx : {-s.radius, s.radius}) {
          const float u = focal * (c.x() + dx) / z + cx;
          u0 = std::min(u0, u); u1 = std::max(u1, u);
        }
        for (float dy : {-s.radius, s.radius}) {
          const float v = focal * (c.y() + dy) / z + cy;
          v0 = std::min(v0, v); v1 = std::max(v1, v);
        }
      }
    } else {
      u0 = (c.x() - s.radius) / mpp + cx; u1 = (c.x() + s.radius) / mpp + cx;
      v0 = (c.y() - s.radius) / mpp + cy; v1 = (c.y() + s.radius) / mpp + cy;
    }
    const int tx0 = std::max(0, static_cast<int>(std::floor(u0)) / kTile - 1);
    const int ty0 = std::max(0, static_cast<int>(std::floor(v0)) / kTile - 1);
    const int tx1 = std::min(tiles_x - 1, static_cast<int>(std::min(u1, 1e6f)) / kTile + 1);
    const int ty1 = std::min(tiles_y - 1, static_cast<int>(std::min(v1, 1e6f)) / kTile + 1);
    for (int ty = ty0; ty <= ty1; ++ty) {
      std::fill(tiles->begin() + static_cast<size_t>(ty) * tiles_x + tx0,
                tiles->begin() + static_cast<size_t>(ty) * tiles_x + std::max(tx0, tx1 + 1), 1);
    }
  }
}

// The ray (origin `o`, unit direction `d`) against the plane of the triangle p0, p0 + e1,
// p0 + e2: distance and Embree's barycentric coordinates (hit = (1 - u - v) p0 + u p1 + v p2),
// clamped into the triangle for rays that graze its edge. False for a ray parallel to it.
[[gnu::always_inline]] inline bool HitEdges(const Eigen::Vector3f& p0, const Eigen::Vector3f& e1, const Eigen::Vector3f& e2,
                                            const Eigen::Vector3f& o, const Eigen::Vector3f& d, float* t, float* u,
                                            float* v) {
  const Eigen::Vector3f pvec = d.cross(e2);
  const float det = e1.dot(pvec);
  if (std::abs(det) < 1e-12f) return false;
  const float inv = 1.0f / det;
  const Eigen::Vector3f tvec = o - p0;
  const Eigen::Vector3f qvec = tvec.cross(e1);
  float bu = tvec.dot(pvec) * inv, bv = d.dot(qvec) * inv;
  *t = std::max(0.0f, e2.dot(qvec) * inv);
  bu = std::clamp(bu, 0.0f, 1.0f);
  bv = std::clamp(bv, 0.0f, 1.0f - bu);
  *u = bu;
  *v = bv;
  return true;
}
// The same for triangle `tri` of a mesh (3 vertex indices each).
bool HitMeshTriangle(const Eigen::Vector3f* positions, const std::uint32_t* indices, std::uint32_t tri,
                     const Eigen::Vector3f& o, const Eigen::Vector3f& d, float* t, float* u, float* v) {
  const std::uint32_t* corner = &indices[3 * static_cast<size_t>(tri)];
  const Eigen::Vector3f& p0 = positions[corner[0]];
  return HitEdges(p0, positions[corner[1]] - p0, positions[corner[2]] - p0, o, d, t, u, v);
}
bool HitTriangle(const DomeMesh& dome, std::uint32_t tri, const Eigen::Vector3f& o, const Eigen::Vector3f& d, float* t,
                 float* u, float* v) {
  return HitMeshTriangle(dome.positions.data(), dome.indices.data(), tri, o, d, t, u, v);
}

}  // namespace

// A packet of the 16 rays of one tile, in the upper frame; rays outside the view are invalid.
struct Renderer::TilePacket {
  RTCRayHit16 rh;
  alignas(64) int valid[16];  // Embree requires the valid mask aligned like the packet
  Eigen::Vector3f origins[16], dirs[16];

  void Fill(const PixelRays& rays, int x0, int y0, const float* tfar = nullptr) {  // per tile pixel, or infinity
    for (int i = 0; i < 16; ++i) {
      const int x = x0 + i % kTile, y = y0 + i / kTile;
      valid[i] = (x < rays.width && y < rays.height) ? -1 : 0;
      rays.Ray(std::min(x, rays.width - 1), std::min(y, rays.height - 1), &origins[i], &dirs[i]);
      rh.ray.org_x[i] = origins[i].x(); rh.ray.org_y[i] = origins[i].y(); rh.ray.org_z[i] = origins[i].z();
      rh.ray.dir_x[i] = dirs[i].x(); rh.ray.dir_y[i] = dirs[i].y(); rh.ray.dir_z[i] = dirs[i].z();
      rh.ray.tnear[i] = 0.0f;
      rh.ray.tfar[i] = tfar ? tfar[i] : std::numeric_limits<float>::infinity();
      rh.ray.time[i] = 0.0f;
      rh.ray.mask[i] = 0xFFFFFFFF;
      rh.ray.id[i] = 0;
      rh.ray.flags[i] = 0;
      rh.hit.geomID[i] = RTC_INVALID_GEOMETRY_ID;
      rh.hit.instID[0][i] = RTC_INVALID_GEOMETRY_ID;
    }
  }
};

absl::StatusOr<std::unique_ptr<Renderer>> Renderer::Create(const Rig& rig, std::shared_ptr<EmbreeDevice> device,
                                                           const RendererOptions& options) {
  std::unique_ptr<Renderer> r(new Renderer());
  r->rig_ = rig;
  r->device_ = std::move(device);
  auto machine = rig.has_machine() ? MachineModel::Load(rig.machine) : MachineModel::None();
  if (!machine.ok()) return machine.status();
  r->machine_ = std::make_unique<MachineModel>(std::move(*machine));
  r->machine_scenes_ = std::make_unique<MachineScenes>(r->device_, *r->machine_);
  auto dome = DomeMesh::Build(rig.dome);
  if (!dome.ok()) return dome.status();
  r->dome_ = std::move(*dome);
  r->dome_scene_ = r->device_->MakeTriangleScene(r->dome_.positions, r->dome_.indices);

  // The links fixed in the upper frame hide the same dome points in every frame: bake them into
  // the map once, with their visual meshes (no margin: their pose relative to the cameras is
  // exact, and an inflated body would swallow cameras mounted on it).
  const std::vector<Eigen::Isometry3d> upper_from_links = r->machine_->UpperFromLinks(r->machine_->NeutralPose());
  std::vector<EmbreeDevice::Instance> fixed;
  for (const LinkScenes& l : r->machine_scenes_->links()) {
    if (l.visual && r->machine_->links()[l.link_index].fixed_in_upper)
      fixed.push_back({l.visual.get(), upper_from_links[l.link_index]});
  }
  ScenePtr fixed_scene = r->device_->MakeInstanceScene(fixed);
  r->map_ = DomeCameraMap::Build(r->dome_, rig.cameras, fixed.empty() ? nullptr : fixed_scene.get());
  for (const MachineLink& link : r->machine_->links()) r->link_bounds_.push_back(link.visual.Bounds());
  std::map<const Texture*, std::shared_ptr<const std::vector<cv::Mat>>> texture_levels;  // one per image
  for (const MachineLink& link : r->machine_->links()) {
    MachineSurface& surface = r->machine_surfaces_.emplace_back();
    const TriangleMesh& mesh = link.visual;
    if (!mesh.texture || mesh.uvs.size() != mesh.positions.size() || mesh.texture->rgb.cols < 2 ||
        mesh.texture->rgb.rows < 2)
      continue;
    auto& levels = texture_levels[mesh.texture.get()];
    if (!levels) levels = std::make_shared<const std::vector<cv::Mat>>(RgbaLevels(mesh.texture->rgb));
    surface.levels = levels;
    surface.texels_per_metre = TexelsPerMetre(mesh, mesh.texture->rgb);
  }
  r->fov_triangle_mask_ = TriangleMasks(r->dome_.indices, r->map_.fov_mask);
  r->neutral_upper_from_links_ = upper_from_links;
  r->body_scene_ = std::move(fixed_scene);
  for (const LinkScenes& l : r->machine_scenes_->links()) {
    if (!l.visual || !r->machine_->links()[l.link_index].fixed_in_upper) continue;
    r->body_instance_link_.push_back(l.link_index);
    const Eigen::Isometry3f upper_from_link = upper_from_links[l.link_index].cast<float>();
    for (const BoundingSphere& b : l.visual_spheres) r->body_spheres_.push_back({upper_from_link * b.center, b.radius});
  }
  // Eq. 6 in steps of 2^kBlendShift incidence units (0.4 mrad), up to where it reaches 1.
  const double th_units = rig.blend.theta_th_rad * ViewCache::kIncidenceScale;
  for (int i = 0;; ++i) {
    const double diff = (static_cast<double>(i) + 0.5) * (1 << kBlendShift);
    if (diff >= th_units) break;
    const float alpha = BlendAlpha(static_cast<float>(diff / ViewCache::kIncidenceScale), static_cast<float>(rig.blend.theta_th_rad));
    r->blend_lut_.push_back(static_cast<std::uint16_t>(std::lround(alpha * 256.0f)));
  }
  if (options.dome_texture) {
    std::uint32_t vertices = 0, triangles = 0;
    for (const MachineLink& link : r->machine_->links()) {
      r->machine_first_vertex_.push_back(vertices);
      r->machine_first_triangle_.push_back(triangles);
      for (std::uint32_t i : link.visual.indices) r->machine_indices_.push_back(vertices + i);
      vertices += static_cast<std::uint32_t>(link.visual.positions.size());
      triangles += static_cast<std::uint32_t>(link.visual.num_triangles());
    }
    r->machine_first_vertex_.push_back(vertices);
    r->machine_first_triangle_.push_back(triangles);
    auto layout = DomeTextureLayout::Create(r->dome_.options, options.texture);
    if (!layout.ok()) return layout.status();
    r->texture_ = std::make_unique<DomeTextureLayout>(std::move(*layout));
    r->texel_pool_ = std::make_shared<DomeTexelPool>(DomeTextureFrame::StorageBytes(*r->texture_), kSpareTextureFrames);
    r->BuildTextureRecords();
  }
  if (auto s = r->device_->TakeError(); !s.ok()) return s;
  return r;
}

absl::Status Renderer::CheckImages(const std::vector<cv::Mat>& images, std::vector<int>* base_level) const {
  if (images.size() != rig_.cameras.size()) {
    return absl::InvalidArgumentError(absl::StrCat("expected ", rig_.cameras.size(), " camera images, got ", images.size()));
  }
  // Each image at the calibrated size, or at one of its halvings (a decoder that scales down
  // saves most of its time); the finer levels are then missing.
  base_level->assign(images.size(), -1);
  for (size_t c = 0; c < images.size(); ++c) {
    const calib::CameraModel& model = rig_.cameras[c].model;
    int w = model.width(), h = model.height();
    for (int l = 0; l < FrameState::kMipLevels && (*base_level)[c] < 0; ++l, w = (w + 1) / 2, h = (h + 1) / 2) {
      if (images[c].cols == w && images[c].rows == h) (*base_level)[c] = l;
    }
    if (images[c].type() != CV_8UC3 || (*base_level)[c] < 0) {
      return absl::InvalidArgumentError(absl::StrCat("camera '", rig_.cameras[c].id, "': image is ", images[c].cols, "x",
                                                     images[c].rows, " RGB8=", images[c].type() == CV_8UC3,
                                                     ", calibration expects ", model.width(), "x", model.height(),
                                                     " (or a halving of it, down to 1/", 1 << (FrameState::kMipLevels - 1),
                                                     ")"));
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<std::shared_ptr<const FrameState>> Renderer::PrepareFrame(const JointAngles& angles,
                                                                         std::vector<cv::Mat> images,
                                                                         CameraMask usable,
                                                                         std::shared_ptr<const DepthMeshFrame> depth) const {
  std::vector<int> base_level;
  if (auto s = CheckImages(images, &base_level); !s.ok()) return s;
  auto posed = PoseFrame(angles);
  if (!posed.ok()) return posed.status();
  return FinishFrame(*std::move(posed), std::move(images), usable, std::move(depth));
}

absl::StatusOr<std::shared_ptr<FrameState>> Renderer::PoseFrame(const JointAngles& angles) const {
  auto valid = machine_->Validate(angles);
  if (!valid.ok()) return valid.status();

  auto frame = std::make_shared<FrameState>();
  frame->joint_angles = *valid;
  frame->swing_rad = frame->joint_angles.count(machine_->swing_joint()) ? frame->joint_angles.at(machine_->swing_joint()) : 0.0;
  frame->upper_from_links = machine_->UpperFromLinks(frame->joint_angles);

  const auto visual = MachineScenes::Representation::kVisual;
  frame->machine_scene = device_->MakeInstanceScene(machine_scenes_->Instances(frame->upper_from_links, visual, false));
  frame->machine_instance_link = machine_scenes_->InstanceLinks(visual, false);
  frame->moving_scene = device_->MakeInstanceScene(machine_scenes_->Instances(frame->upper_from_links, visual, true));
  frame->moving_instance_link = machine_scenes_->InstanceLinks(visual, true);
  frame->moving_spheres = machine_scenes_->PosedSpheres(frame->upper_from_links, visual, true);

  const auto occluder = MachineScenes::Representation::kOccluder;
  frame->occluder_scene = device_->MakeInstanceScene(machine_scenes_->Instances(frame->upper_from_links, occluder, true));
  frame->occlusion = RunOcclusionPass(map_, frame->occluder_scene.get(),
                                      PosedOccluderSpheres(*machine_scenes_, frame->upper_from_links), &frame->vertex_mask);
  // Here rather than in FinishFrame, which waits for the images: a camera found unusable
  // there only clears its bit, and a triangle's AND of its vertices' masks clears it alike.
  frame->triangle_mask = TriangleMasks(dome_.indices, frame->vertex_mask);
  if (texture_) {
    frame->machine_positions.resize(machine_first_vertex_.back());
    for (size_t l = 0; l < machine_->links().size(); ++l) {
      const Eigen::Isometry3f upper_from_link = frame->upper_from_links[l].cast<float>();
      const std::vector<Eigen::Vector3f>& p = machine_->links()[l].visual.positions;
      for (size_t i = 0; i < p.size(); ++i) frame->machine_positions[machine_first_vertex_[l] + i] = upper_from_link * p[i];
    }
  }
  if (auto s = device_->TakeError(); !s.ok()) return s;
  return frame;
}

absl::StatusOr<std::shared_ptr<const FrameState>> Renderer::FinishFrame(std::shared_ptr<FrameState> frame,
                                                                        std::vector<cv::Mat> images, CameraMask usable,
                                                                        std::shared_ptr<const DepthMeshFrame> depth) const {
  if (frame == nullptr) return absl::InvalidArgumentError("FinishFrame needs a frame from PoseFrame");
  std::vector<int> base_level;
  if (auto s = CheckImages(images, &base_level); !s.ok()) return s;
  frame->usable_cameras = usable;
  const CameraMask all = static_cast<CameraMask>((1u << std::min<size_t>(rig_.cameras.size(), kMaxCameras)) - 1);
  if ((usable & all) != all) {
    for (CameraMask& m : frame->vertex_mask) m &= usable;
    for (CameraMask& m : frame->triangle_mask) m &= usable;
    frame->conventional_triangle_mask = fov_triangle_mask_;
    for (CameraMask& m : frame->conventional_triangle_mask) m &= usable;
  }
  frame->images = std::move(images);
  frame->mips.resize(frame->images.size());
  frame->base_level = std::move(base_level);
  tbb::parallel_for(size_t{0}, frame->images.size(), [&](size_t c) {
    const int base = frame->base_level[c];
    frame->mips[c][base] = frame->images[c];
    for (int l = base + 1; l < FrameState::kMipLevels; ++l) {
      const cv::Mat& finer = frame->mips[c][l - 1];
      // A 2 x 2 box: level l pixel (i, j) covers level 0 pixels [i 2^l, (i+1) 2^l) (exactly for
      // even sizes; an odd size stretches the last pixel by at most half a pixel).
      cv::resize(finer, frame->mips[c][l], cv::Size((finer.cols + 1) / 2, (finer.rows + 1) / 2), 0, 0, cv::INTER_AREA);
    }
  });
  frame->planes.resize(frame->images.size());
  for (size_t c = 0; c < frame->images.size(); ++c) {
    for (int l = 0; l < FrameState::kMipLevels; ++l) {
      const int level = std::max(l, frame->base_level[c]);
      const cv::Mat& m = frame->mips[c][level];
      frame->planes[c][l] = {m.data, m.step, m.cols, m.rows, level};
    }
  }
  if (texture_) {
    for (auto& t : frame->texture) t = std::make_unique<DomeTextureFrame>(*texture_, texel_pool_);
  }
  if (depth) {
    frame->upper_from_depth_mesh = depth->mesh.UpperNowFromMesh(frame->swing_rad).cast<float>();
    frame->depth = std::move(depth);
  }
  if (auto s = device_->TakeError(); !s.ok()) return s;
  return std::shared_ptr<const FrameState>(std::move(frame));
}

Eigen::Isometry3d Renderer::UpperFromView(const FrameState& frame, const VirtualCamera& view) {
  return view.frame == ViewFrame::kUpper ? view.parent_from_view
                                         : MachineModel::BaseFromUpper(frame.swing_rad).inverse() * view.parent_from_view;
}

bool Renderer::Render(const FrameState& frame, const VirtualCamera& view, const RenderOptions& options,
                      cv::Mat* rgb, ViewCache* cache, const std::function<bool(double)>* abandon) const {
  rgb->create(view.height, view.width, CV_8UC3);
  const Eigen::Isometry3d upper_from_view = UpperFromView(frame, view);
  // The depth mesh changes with every RGB-D frame, so it is drawn into every view afresh, before
  // the dome: where it covers a pixel it is that pixel's background.
  const DepthLayerImage* depth = nullptr;
  DepthLayerImage offline_depth;
  auto draw_depth = [&] {
    if (!frame.depth || options.depth.layers == 0) return;
    DepthLayerImage* target = cache ? &cache->depth_layer : &offline_depth;
    // Offline (no cache) the mesh is traced, if it has a BVH to trace (Draw rasterises it if not).
    target->Draw(*frame.depth, frame.upper_from_depth_mesh, view, upper_from_view, options.depth,
                 cache ? DepthLayerImage::Method::kRaster : DepthLayerImage::Method::kTrace);
    if (target->drawn()) depth = target;
  };
  auto finish = [&] {
    if (depth && options.depth_legend && (options.depth.layers & kDepthWireframe)) {
      DrawHeightLegend(options.depth.height_range_m, rgb);
    }
  };
  // A view held still gets a cache of its own (dome hits, camera projections, the fixed body)
  // and costs least from it, whatever the sampling; a moving one is drawn without: building
  // the cache costs more than the frame it would serve. Through the cameras a view is held
  // from its second frame on; through the texture, whose moving frames cost less, from its
  // third (a moving viewer whose next pose comes late renders one pose twice now and then).
  const bool cached = cache != nullptr && cache->Matches(view, upper_from_view);
  const bool texture = options.dome == DomeSampling::kTexture && frame.texture[static_cast<int>(options.mode)];
  bool held = false;
  if (cache != nullptr && !cached) {
    const bool same = cache->last_view_size == Eigen::Vector2i(view.width, view.height) &&
                      cache->last_view.projection == view.projection &&
                      cache->last_view.horizontal_fov_deg == view.horizontal_fov_deg &&
                      cache->last_view.metres_per_pixel == view.metres_per_pixel &&
                      cache->last_upper_from_view == upper_from_view.matrix();
    cache->renders_of_last_view = same ? cache->renders_of_last_view + 1 : 1;
    held = cache->renders_of_last_view >= (texture ? 3 : 2);
    cache->last_view = view;
    cache->last_view_size = Eigen::Vector2i(view.width, view.height);
    cache->last_upper_from_view = upper_from_view.matrix();
  }
  if (texture && !cached && !held) {
    // Moving: the frame's texture, shared by every view of the frame. The machine (tens of
    // thousands of triangles, most of them large in a view) is rasterised: cheaper than
    // tracing its pixels, whose rays mostly miss it inside its bounding boxes.
    // The machine's raster and the depth mesh's are independent: drawn at once, each one's
    // serial steps (clearing, sorting into bands) overlap the other's parallel ones. The depth
    // mesh stays on this thread, not in a task: its draw may wait for a shared raster, and a
    // task that waits could be taken up by a thread that holds one further up its stack.
    DomeRaster offline_raster;
    DomeRaster* machine_raster = nullptr;
    tbb::task_group machine_draw;
    if (options.arm != ArmStyle::kHidden && !machine_indices_.empty()) {
      machine_raster = cache ? &cache->raster : &offline_raster;
      machine_draw.run([&] {
        const DomeRaster::FaceRanges faces = MachineFaces(frame, view, upper_from_view);
        machine_raster->Draw(frame.machine_positions, machine_indices_, view, upper_from_view.inverse().cast<float>(),
                             &faces);
      });
      if (cache) cache->raster_holds_dome = false;
    }
    draw_depth();
    machine_draw.wait();
    if (abandon != nullptr && (*abandon)(0.0)) return false;
    if (!RenderDirect(frame, upper_from_view, view, options, depth, rgb, nullptr, /*from_texture=*/true, machine_raster,
                      abandon)) {
      return false;
    }
    finish();
    return true;
  }
  draw_depth();
  if (cache == nullptr) {
    RenderDirect(frame, upper_from_view, view, options, depth, rgb);
    finish();
    return true;
  }
  if (!cached) {
    if (!held) {
      cache->raster.Draw(dome_, view, upper_from_view.inverse().cast<float>());
      cache->raster_holds_dome = true;
      RenderDirect(frame, upper_from_view, view, options, depth, rgb, &cache->raster);
      finish();
      return true;
    }
    // Held: the previous frames were this view. The cache takes its dome triangles from the
    // raster, which holds them unless the last frame drew the machine into it instead.
    if (!cache->raster_holds_dome) {
      cache->raster.Draw(dome_, view, upper_from_view.inverse().cast<float>());
      cache->raster_holds_dome = true;
    }
    BuildViewCache(view, upper_from_view, cache);
  }
  RenderCached(frame, options, depth, cache, rgb);
  finish();
  return true;
}

DomeRaster::FaceRanges Renderer::MachineFaces(const FrameState& frame, const VirtualCamera& view,
                                              const Eigen::Isometry3d& upper_from_view) const {
  DomeRaster::FaceRanges faces;
  faces.first = machine_first_triangle_;
  faces.front_only.assign(machine_first_triangle_.size() - 1, 0);
  if (!machine_front_faces_only_) return faces;
  // A link's mesh is closed (its faces wound outwards): from outside its box, with the box
  // wholly in front of the near plane, only its front faces can be nearest. The margin keeps
  // the eye clear of the mesh by more than the raster's near plane.
  constexpr double kMarginM = 0.05;
  const Eigen::Isometry3d view_from_upper = upper_from_view.inverse();
  for (size_t l = 0; l + 1 < machine_first_triangle_.size(); ++l) {
    const Eigen::AlignedBox3d box(link_bounds_[l].min().cast<double>() - Eigen::Vector3d::Constant(kMarginM),
                                  link_bounds_[l].max().cast<double>() + Eigen::Vector3d::Constant(kMarginM));
    const Eigen::Isometry3d view_from_link = view_from_upper * frame.upper_from_links[l];
    bool outside = true;
    if (view.projection == Projection::kPinhole) {
      outside = !box.contains(view_from_link.inverse().translation());
    } else {
      // Parallel rays start on the view's plane: the box must lie wholly beyond it.
      for (int corner = 0; corner < 8 && outside; ++corner) {
        outside = (view_from_link * box.corner(static_cast<Eigen::AlignedBox3d::CornerType>(corner))).z() > 0.0;
      }
    }
    faces.front_only[l] = outside ? 1 : 0;
  }
  return faces;
}

// This and ShadeMachineTexel, HitEdges and EvalDome run per pixel (or per four), and GCC kept
// them out of line: inlined by force, the harness's views render 4 - 5 % faster.
[[gnu::always_inline]] inline Renderer::MachineTexel Renderer::PlaceMachineTexel(int link, unsigned prim, float u, float v,
                                                                                 float footprint_m) const {
  const MachineSurface& surface = machine_surfaces_[link];
  if (!surface.levels) return {};
  const TriangleMesh& mesh = machine_->links()[link].visual;
  // The coarsest level whose texels are not wider than the pixel's footprint, as for the
  // dome: nothing gets blurrier than the view, and a far surface reads few texels.
  const std::vector<cv::Mat>& levels = *surface.levels;
  const cv::Mat& img = levels[FloorLog2(surface.texels_per_metre[prim] * footprint_m, static_cast<int>(levels.size()) - 1)];
  const std::uint32_t* tri = &mesh.indices[3 * static_cast<size_t>(prim)];
  const Eigen::Vector2f uv = (1.0f - u - v) * mesh.uvs[tri[0]] + u * mesh.uvs[tri[1]] + v * mesh.uvs[tri[2]];
  // OpenGL's texture coordinates (Texture), repeating; texel centres at +8 in 1/16 texel.
  const int U = RoundNonNegative((uv.x() - std::floor(uv.x())) * static_cast<float>(16 * img.cols));
  const int V = RoundNonNegative((1.0f - (uv.y() - std::floor(uv.y()))) * static_cast<float>(16 * img.rows));
  const TapPlace t = ClampedTap(U, V, img.cols, img.rows);
  return {img.ptr<std::uint32_t>(t.y0) + t.x0, static_cast<std::int32_t>(img.step / 4), static_cast<std::uint16_t>(t.fx),
          static_cast<std::uint16_t>(t.fy)};
}

[[gnu::always_inline]] inline Eigen::Vector3f Renderer::ShadeMachineTexel(int link, const MachineTexel& texel,
                                                                          const Eigen::Vector3f& n,
                                                                          const Eigen::Vector3f& d) const {
  Eigen::Vector3f albedo;
  if (texel.p == nullptr) {
    albedo = machine_->links()[link].visual.base_color * 255.0f;
  } else {
    std::uint8_t rgb[3];
    BilinearRgba(texel.p, texel.stride, texel.fx, texel.fy, rgb);
    albedo = {static_cast<float>(rgb[0]), static_cast<float>(rgb[1]), static_cast<float>(rgb[2])};
  }
  // Headlight plus a fixed sun: enough shape cues without pretending to be a lighting model.
  const Eigen::Vector3f sun = Eigen::Vector3f(0.3f, 0.2f, 0.93f).normalized();
  const float shade = 0.35f + 0.4f * std::abs(n.dot(d)) + 0.25f * std::abs(n.dot(sun));
  return albedo * std::min(shade, 1.0f);
}

struct Renderer::TileProjections {
  struct Projection {
    int camera;
    float u, v;     // level 0 pixel
    int incidence;  // ViewCache units
    int level;
  };
  int count[16];
  Projection p[16][kMaxCameras];  // sorted by incidence, then camera
};

void Renderer::ProjectTile(const int has_point[16], const unsigned prims[16], const float bary_u[16],
                           const float bary_v[16], TileProjections* out) const {
  const int num_cameras = std::min(static_cast<int>(rig_.cameras.size()), kMaxCameras);
  // Where each pixel lands in each camera (NaN: nowhere), for the footprints below.
  float u[16][kMaxCameras], v[16][kMaxCameras];
  for (int i = 0; i < 16; ++i) {
    out->count[i] = 0;
    for (int c = 0; c < num_cameras; ++c) u[i][c] = std::numeric_limits<float>::quiet_NaN();
    if (!has_point[i]) continue;
    // A camera images the hit when it images all three corners; the hit's pixel and incidence
    // interpolate theirs with the hit's barycentric coordinates. Triangles are small enough
    // (a few camera pixels) for the lens's curvature across one not to show.
    const CameraMask in_view = fov_triangle_mask_[prims[i]];
    const std::uint32_t* corner = &dome_.indices[3 * static_cast<size_t>(prims[i])];
    const float w1 = bary_u[i], w2 = bary_v[i], w0 = 1.0f - w1 - w2;
    for (int c = 0; c < num_cameras; ++c) {
      if (!(in_view & (1u << c))) continue;
      const DomeCameraMap::VertexPixel& a = map_.Pixel(corner[0], c);
      const DomeCameraMap::VertexPixel& b = map_.Pixel(corner[1], c);
      const DomeCameraMap::VertexPixel& d = map_.Pixel(corner[2], c);
      u[i][c] = w0 * a.u + w1 * b.u + w2 * d.u;
      v[i][c] = w0 * a.v + w1 * b.v + w2 * d.v;
      const float theta = w0 * a.incidence + w1 * b.incidence + w2 * d.incidence;
      TileProjections::Projection& p = out->p[i][out->count[i]++];
      p = {c, u[i][c], v[i][c], static_cast<int>(std::clamp(theta, 0.0f, 3.2f) * ViewCache::kIncidenceScale + 0.5f), 0};
      // Insertion sort: at most kMaxCameras entries.
      for (int j = out->count[i] - 1; j > 0; --j) {
        auto& x = out->p[i][j - 1];
        auto& y = out->p[i][j];
        if (std::tie(y.incidence, y.camera) >= std::tie(x.incidence, x.camera)) break;
        std::swap(x, y);
      }
    }
  }
  // Footprint: the step to the neighbour in x and in y inside the tile (the other side at the
  // tile's edge), so the same pixel gets the same level on every path.
  for (int i = 0; i < 16; ++i) {
    const int ix = i % kTile, iy = i / kTile;
    const int nx = ix + 1 < kTile ? i + 1 : i - 1;
    const int ny = iy + 1 < kTile ? i + kTile : i - kTile;
    for (int k = 0; k < out->count[i]; ++k) {
      TileProjections::Projection& p = out->p[i][k];
      float f2 = 0.0f;
      for (int n : {nx, ny}) {
        if (std::isnan(u[n][p.camera])) continue;
        const float du = u[n][p.camera] - p.u, dv = v[n][p.camera] - p.v;
        f2 = std::max(f2, du * du + dv * dv);
      }
      p.level = MipLevel(f2);
    }
  }
}

struct Renderer::DomeTile {
  int has_point[16];
  unsigned prims[16];
  float bary_u[16], bary_v[16];  // Embree's: hit = (1 - u - v) p0 + u p1 + v p2
  float t[16];  // ray distance to the dome (infinity: no hit)
  TileProjections proj;
};

struct Renderer::TextureTile {
  int has_point[16];
  float t[16];           // ray distance to the dome (infinity: no hit)
  DomePart part[16];
  int level[16];
  int u[16], v[16];      // at `level`, 1/16 texel, texel centres at +8
};

void Renderer::TraceDomeTile(const PixelRays& rays, int x0, int y0, RTCIntersectContext* context, TilePacket* packet,
                             DomeTile* out) const {
  packet->Fill(rays, x0, y0);
  rtcInitIntersectContext(context);
  rtcIntersect16(packet->valid, dome_scene_.get(), context, &packet->rh);
  for (int i = 0; i < 16; ++i) {
    out->has_point[i] = packet->rh.hit.geomID[i] != RTC_INVALID_GEOMETRY_ID;
    out->t[i] = packet->rh.ray.tfar[i];
    out->prims[i] = packet->rh.hit.primID[i];
    out->bary_u[i] = packet->rh.hit.u[i];
    out->bary_v[i] = packet->rh.hit.v[i];
  }
  ProjectTile(out->has_point, out->prims, out->bary_u, out->bary_v, &out->proj);
}

const CameraMask* Renderer::AllowedCameras(const FrameState& frame, RenderMode mode) const {
  if (mode == RenderMode::kProposed) return frame.triangle_mask.data();
  return (frame.conventional_triangle_mask.empty() ? fov_triangle_mask_ : frame.conventional_triangle_mask).data();
}

void Renderer::RasterDomeTile(const DomeRaster& raster, const PixelRays& rays, int x0, int y0, DomeTile* out) const {
  for (int i = 0; i < 16; ++i) {
    const int x = x0 + i % kTile, y = y0 + i / kTile;
    out->has_point[i] = 0;
    out->t[i] = std::numeric_limits<float>::infinity();
    if (x >= rays.width || y >= rays.height) continue;
    const std::uint32_t tri = raster.TriangleAt(x, y);
    if (tri == DomeRaster::kNoTriangle) continue;
    Eigen::Vector3f o, d;
    rays.Ray(x, y, &o, &d);
    out->has_point[i] = HitTriangle(dome_, tri, o, d, &out->t[i], &out->bary_u[i], &out->bary_v[i]);
    out->prims[i] = tri;
  }
  ProjectTile(out->has_point, out->prims, out->bary_u, out->bary_v, &out->proj);
}

bool Renderer::RenderDirect(const FrameState& frame, const Eigen::Isometry3d& upper_from_view,
                            const VirtualCamera& view, const RenderOptions& options, const DepthLayerImage* depth,
                            cv::Mat* rgb, const DomeRaster* raster, bool from_texture,
                            const DomeRaster* machine_raster, const std::function<bool(double)>* abandon) const {
  const PixelRays rays(view, upper_from_view);
  const DomeTextureFrame* texture = from_texture ? frame.texture[static_cast<int>(options.mode)].get() : nullptr;
  const CameraMask* tri_mask = AllowedCameras(frame, options.mode);
  const bool draw_machine = options.arm != ArmStyle::kHidden;
  const int ghost = static_cast<int>(std::lround(options.ghost_opacity * 256.0f));

  // Pixels the machine can cover: each link's box projected into the view. Elsewhere only
  // the dome is traced.
  struct Rect { int x0, y0, x1, y1; };
  std::vector<Rect> machine_rects;
  if (draw_machine) {
    const Eigen::Isometry3d view_from_upper = upper_from_view.inverse();
    for (size_t l = 0; l < machine_->links().size(); ++l) {
      if (machine_->links()[l].visual.num_triangles() == 0) continue;
      const Eigen::AlignedBox3f& box = link_bounds_[l];
      double u0 = 1e30, v0 = 1e30, u1 = -1e30, v1 = -1e30;
      bool everywhere = false;
      for (int corner = 0; corner < 8 && !everywhere; ++corner) {
        const Eigen::Vector3d p = view_from_upper * (frame.upper_from_links[l] * box.corner(static_cast<Eigen::AlignedBox3f::CornerType>(corner)).cast<double>());
        double u, v;
        if (view.projection == Projection::kPinhole) {
          if (p.z() < 1e-3) { everywhere = true; break; }  // the box reaches behind the eye
          u = view.FocalPx() * p.x() / p.z() + 0.5 * view.width;
          v = view.FocalPx() * p.y() / p.z() + 0.5 * view.height;
        } else {
          u = p.x() / view.metres_per_pixel + 0.5 * view.width;
          v = p.y() / view.metres_per_pixel + 0.5 * view.height;
        }
        u0 = std::min(u0, u); v0 = std::min(v0, v); u1 = std::max(u1, u); v1 = std::max(v1, v);
      }
      if (everywhere) {
        machine_rects.push_back({0, 0, view.width - 1, view.height - 1});
      } else {
        machine_rects.push_back({static_cast<int>(std::max(-1.0, std::floor(u0) - 1)), static_cast<int>(std::max(-1.0, std::floor(v0) - 1)),
                                 static_cast<int>(std::min<double>(view.width, std::ceil(u1) + 1)),
                                 static_cast<int>(std::min<double>(view.height, std::ceil(v1) + 1))});
      }
    }
  }
  auto machine_can_cover = [&](int x0, int y0, int x1, int y1) {
    for (const Rect& r : machine_rects)
      if (x1 >= r.x0 && x0 <= r.x1 && y1 >= r.y0 && y0 <= r.y1) return true;
    return false;
  };

  // The machine triangle a rasterised pixel saw last, set up: the pixels of a tile, and of
  // the tiles after it, mostly see a triangle the one before saw too.
  struct MachineTriangle {
    std::uint32_t tri = DomeRaster::kNoTriangle;
    int link = 0;
    Eigen::Vector3f p0, e1, e2, unit_normal;
  };
  // What the machine's raster shows at the pixels of a tile (place_machine, below).
  struct MachineHits {
    bool has[16] = {};
    bool inside[16] = {};
    bool background = false;  // some pixel of the tile shows what is behind the machine
    // Set where has[i]:
    float t[16];
    int link[16];
    MachineTexel texel[16];
    Eigen::Vector3f normal[16], dir[16];
    void Reset() {
      std::fill_n(has, 16, false);
      std::fill_n(inside, 16, false);
      background = false;
    }
  };
  // Per thread: one tile's packet, dome hits, texture places and the last machine triangle.
  struct Scratch {
    RTCIntersectContext context;
    TilePacket packet;
    DomeTile dome;
    TextureTile tex;
    MachineTriangle machine;
    MachineHits hits;
  };
  // The dome's solid, the wall's ball above the ground plane, is convex: from an eye inside
  // it a ray meets the dome once ahead, where it leaves the solid, so a machine point inside
  // is nearer than the dome. A solid machine's tile whose pixels all hit such points needs no
  // dome under it. Margins of a centimetre keep rounding out of the argument (the crawler's
  // soles on the ground fail it and take the dome as before). (Shading a smooth block of the
  // dome under the machine's edge and drawing the machine over it was slower: the texture
  // tiles behind the machine are then blended too.)
  constexpr float kSolidMarginM = 0.01f;
  auto inside_dome_solid = [this](const Eigen::Vector3f& p) {
    const float r = texture_->wall_radius() - kSolidMarginM, dz = p.z() - texture_->wall_centre_z();
    return p.z() > kSolidMarginM && p.x() * p.x() + p.y() * p.y() + dz * dz < r * r;
  };
  const bool machine_tiles_skip_dome = machine_tiles_skip_dome_ && texture != nullptr && machine_raster != nullptr &&
                                       options.arm == ArmStyle::kSolid && rays.pinhole && inside_dome_solid(rays.trans);

  // The machine's raster at tile (x0, y0): where a pixel's ray meets the triangle the raster
  // named there nearer than tfar[i], what the hit shows, its texel placed and fetched (the
  // texels of all 16 first: a view of the whole machine reads its texture all over, and the
  // misses then overlap instead of stalling one pixel after the other), and whether the hit
  // lies inside the dome's solid (when `test_inside`).
  auto place_machine = [&](int x0, int y0, const float tfar[16], bool test_inside, MachineTriangle& m,
                           MachineHits* h) {
    for (int i = 0; i < 16; ++i) {
      const int x = x0 + i % kTile, y = y0 + i / kTile;
      if (x >= view.width || y >= view.height) continue;
      const std::uint32_t tri = machine_raster->TriangleAt(x, y);
      if (tri == DomeRaster::kNoTriangle) {
        h->background = true;
        continue;
      }
      if (tri != m.tri) {
        m.tri = tri;
        m.link = static_cast<int>(std::upper_bound(machine_first_triangle_.begin(), machine_first_triangle_.end(), tri) -
                                  machine_first_triangle_.begin()) - 1;
        const std::uint32_t* corner = &machine_indices_[3 * static_cast<size_t>(tri)];
        m.p0 = frame.machine_positions[corner[0]];
        m.e1 = frame.machine_positions[corner[1]] - m.p0;
        m.e2 = frame.machine_positions[corner[2]] - m.p0;
        m.unit_normal = m.e1.cross(m.e2).normalized();
      }
      Eigen::Vector3f o, d;
      rays.Ray(x, y, &o, &d);
      float t, bu, bv;
      if (!HitEdges(m.p0, m.e1, m.e2, o, d, &t, &bu, &bv) || !(t < tfar[i])) {
        h->background = true;
        continue;
      }
      h->t[i] = t;
      h->inside[i] = test_inside && inside_dome_solid(o + t * d);
      h->normal[i] = m.unit_normal;
      h->dir[i] = d;
      h->link[i] = m.link;
      h->texel[i] = PlaceMachineTexel(m.link, tri - machine_first_triangle_[m.link], bu, bv, rays.Footprint(t));
      if (h->texel[i].p != nullptr) {
        __builtin_prefetch(h->texel[i].p);
        __builtin_prefetch(h->texel[i].p + h->texel[i].stride);
      }
      h->has[i] = true;
    }
  };
  // tfar[i]: the depth mesh's distance at pixel i of tile (x0, y0), infinite where it is not.
  auto depth_limit = [&](int x0, int y0, float tfar[16]) {
    for (int i = 0; i < 16; ++i) {
      tfar[i] = std::numeric_limits<float>::infinity();
      const int x = x0 + i % kTile, y = y0 + i / kTile;
      if (depth && x < view.width && y < view.height) {
        tfar[i] = std::min(tfar[i], depth->distance(static_cast<size_t>(y) * view.width + x));
      }
    }
  };

  // One 4 x 4 tile with its top-left pixel at (x0, y0).
  auto shade_tile = [&](int x0, int y0, Scratch& scratch) {
    RTCIntersectContext& context = scratch.context;
    TilePacket& packet = scratch.packet;
    DomeTile& dome = scratch.dome;
    TextureTile& tex = scratch.tex;
    bool machine_tile = false;
    // With the machine at every pixel the dome may not be needed: it waits until a pixel
    // turns out to need it (machine_tiles_skip_dome).
    bool dome_pending = false;
    if (machine_raster != nullptr) {
      int covered = 0;
      for (int i = 0; i < 16; ++i) {
        const int x = x0 + i % kTile, y = y0 + i / kTile;
        covered += x < view.width && y < view.height && machine_raster->TriangleAt(x, y) != DomeRaster::kNoTriangle;
      }
      machine_tile = covered > 0;
      dome_pending = machine_tiles_skip_dome && covered == 16;
    } else {
      machine_tile = draw_machine && machine_can_cover(x0, y0, x0 + kTile - 1, y0 + kTile - 1);
    }
    auto texture_dome = [&] {
      TextureDomeTile(rays, x0, y0, machine_tile || !smooth_texture_blocks_, &tex);
      std::copy(tex.t, tex.t + 16, dome.t);
    };
    if (dome_pending) {
      // below, if at all
    } else if (texture != nullptr) {
      texture_dome();
    } else if (raster != nullptr) {
      RasterDomeTile(*raster, rays, x0, y0, &dome);
    } else {
      TraceDomeTile(rays, x0, y0, &context, &packet, &dome);
    }

    // One bilinear sample of the frame's texture, its tile blended first if no view has
    // needed it yet.
    auto sample_texture = [&](int i, std::uint8_t* out) {
      if (!tex.has_point[i]) {
        out[0] = out[1] = out[2] = 0;
        return;
      }
      const DomePart part = tex.part[i];
      const int level = tex.level[i];
      const TexturePlace p = PlaceInTexture(texture_->grid(part, level), tex.u[i], tex.v[i]);
      const std::uint32_t* texels = texture->Tile(part, level, p.tile, [&](std::uint32_t* t) {
        FillTextureTile(frame, options.mode, part, level, p.tile, t);
      });
      BilinearRgba(texels + p.offset, DomeTextureLayout::kTileStride, p.fx, p.fy, out);
    };
    // The two allowed cameras with the smallest incidence angles (Eq. 4-6).
    auto shade_dome = [&](int i, std::uint8_t* out) {
      if (texture != nullptr) {
        sample_texture(i, out);
        return;
      }
      Pick picks[2];
      int n = 0;
      if (dome.has_point[i]) {
        const CameraMask allowed = tri_mask[dome.prims[i]];
        for (int k = 0; k < dome.proj.count[i] && n < 2; ++k) {
          const TileProjections::Projection& p = dome.proj.p[i][k];
          if (!(allowed & (1u << p.camera))) continue;
          picks[n++] = {p.camera, RoundNonNegative(p.u * 16.0f), RoundNonNegative(p.v * 16.0f),
                        p.incidence, p.level};
        }
      }
      BlendPicks(frame.planes, picks[0], picks[1], n == 2 ? BlendWeight(picks[1].incidence - picks[0].incidence) : 256, out);
    };
    // The depth mesh where it is drawn, over the dome where it does not cover the pixel.
    auto shade_background = [&](int i, std::uint8_t* out) {
      if (depth == nullptr) {
        shade_dome(i, out);
        return;
      }
      const std::uint32_t over = depth->rgba(static_cast<size_t>(y0 + i / kTile) * view.width + x0 + i % kTile);
      if ((over >> 24) == 0xFF) {  // the dome is not seen
        CompositeDepthLayer(over, out);
        return;
      }
      shade_dome(i, out);
      CompositeDepthLayer(over, out);
    };

    bool has_machine[16] = {};
    Eigen::Vector3f machine[16];
    if (machine_tile) {
      // Only machine hits in front of the dome and the depth mesh count.
      float tfar[16];
      depth_limit(x0, y0, tfar);
      if (!dome_pending) {
        for (int i = 0; i < 16; ++i) tfar[i] = std::min(tfar[i], dome.t[i]);
      }
      if (machine_raster != nullptr) {
        // The raster named the nearest machine triangle at the pixel's centre; the pixel's
        // ray on that triangle gives what a traced ray would have hit.
        MachineHits& h = scratch.hits;
        h.Reset();
        place_machine(x0, y0, tfar, dome_pending, scratch.machine, &h);
        if (dome_pending) {
          // The dome after all, for a pixel that shows the background or a hit outside the
          // dome's solid, which the dome may hide.
          bool need_dome = h.background;
          for (int i = 0; i < 16; ++i) need_dome |= h.has[i] && !h.inside[i];
          if (need_dome) {
            texture_dome();
            for (int i = 0; i < 16; ++i) {
              if (h.has[i] && !h.inside[i] && !(h.t[i] < dome.t[i])) h.has[i] = false;
            }
          }
        }
        for (int i = 0; i < 16; ++i) {
          has_machine[i] = h.has[i];
          if (h.has[i]) machine[i] = ShadeMachineTexel(h.link[i], h.texel[i], h.normal[i], h.dir[i]);
        }
      } else {
        packet.Fill(rays, x0, y0, tfar);
        rtcInitIntersectContext(&context);
        rtcIntersect16(packet.valid, frame.machine_scene.get(), &context, &packet.rh);
        const RTCHit16& hit = packet.rh.hit;
        for (int i = 0; i < 16; ++i) {
          if (!packet.valid[i] || hit.geomID[i] == RTC_INVALID_GEOMETRY_ID) continue;
          const int link = frame.machine_instance_link[hit.instID[0][i]];
          machine[i] = ShadeMachine(link, frame.upper_from_links[link], hit.primID[i], hit.u[i], hit.v[i],
                                    {hit.Ng_x[i], hit.Ng_y[i], hit.Ng_z[i]}, packet.dirs[i],
                                    rays.Footprint(packet.rh.ray.tfar[i]));
          has_machine[i] = true;
        }
      }
    }
    for (int i = 0; i < 16; ++i) {
      // The view's edge, not packet.valid: a rasterised tile without the machine fills no
      // packet.
      if (x0 + i % kTile >= view.width || y0 + i / kTile >= view.height) continue;
      std::uint8_t* out = rgb->ptr<std::uint8_t>(y0 + i / kTile) + 3 * (x0 + i % kTile);
      if (!has_machine[i]) {
        shade_background(i, out);
        continue;
      }
      StoreRgb(machine[i], out);
      if (options.arm == ArmStyle::kGhost) {
        std::uint8_t behind[3];
        shade_background(i, behind);
        for (int ch = 0; ch < 3; ++ch) out[ch] = Mix8(out[ch], behind[ch], ghost);
      }
    }
  };

  if (texture != nullptr) {
    // Through the texture, most of a view is the dome alone and smooth: such blocks of 8 x 8
    // pixels take their texture coordinates from their corners, the rest goes tile by tile.
    constexpr int B = kTextureBlock;
    auto overlap = [](const DomeRaster::PixelBounds& b, int x0, int y0) {
      return !b.empty() && x0 <= b.x1 && x0 + B - 1 >= b.x0 && y0 <= b.y1 && y0 + B - 1 >= b.y0;
    };
    // What may cover pixels of the block: the machine (the block goes tile by tile), or only
    // the depth mesh, which is drawn over the dome without a depth test and can go over a
    // smooth block of it (or, where it covers every pixel, replace it).
    enum class Cover { kNothing, kDepth, kDepthEverywhere, kMachine };
    auto cover = [&](int x0, int y0) {
      if (machine_raster != nullptr) {
        if (overlap(machine_raster->bounds(), x0, y0)) {
          for (int y = y0; y < y0 + B; ++y)
            for (int x = x0; x < x0 + B; ++x)
              if (machine_raster->TriangleAt(x, y) != DomeRaster::kNoTriangle) return Cover::kMachine;
        }
      } else if (draw_machine && machine_can_cover(x0, y0, x0 + B - 1, y0 + B - 1)) {
        return Cover::kMachine;
      }
      if (depth == nullptr || !overlap(depth->written(), x0, y0)) return Cover::kNothing;
      int drawn = 0, opaque = 0;
      for (int y = y0; y < y0 + B; ++y)
        for (int x = x0; x < x0 + B; ++x) {
          const std::uint32_t a = depth->rgba(static_cast<size_t>(y) * view.width + x) >> 24;
          drawn += a != 0;
          opaque += a == 0xFF;
        }
      return opaque == B * B ? Cover::kDepthEverywhere : drawn != 0 ? Cover::kDepth : Cover::kNothing;
    };
    // The depth mesh's pixels of a block over what is in `rgb` (opaque ones need nothing there).
    auto composite_depth = [&](int x0, int y0) {
      for (int y = y0; y < y0 + B; ++y) {
        std::uint8_t* out = rgb->ptr<std::uint8_t>(y) + 3 * x0;
        const size_t first = static_cast<size_t>(y) * view.width + x0;
        for (int x = 0; x < B; ++x) CompositeDepthLayer(depth->rgba(first + x), out + 3 * x);
      }
    };
    const int blocks_x = (view.width + B - 1) / B, blocks_y = (view.height + B - 1) / B;
    std::atomic<int> rows_done{0};
    std::atomic<bool> stopped{false};
    tbb::parallel_for(tbb::blocked_range<int>(0, blocks_y), [&](const tbb::blocked_range<int>& block_rows) {
      Scratch scratch;
      for (int by = block_rows.begin(); by != block_rows.end(); ++by) {
        if (abandon != nullptr) {
          if (stopped.load(std::memory_order_relaxed)) return;
          if ((*abandon)(static_cast<double>(rows_done.load(std::memory_order_relaxed)) / blocks_y)) {
            stopped.store(true, std::memory_order_relaxed);
            return;
          }
          rows_done.fetch_add(1, std::memory_order_relaxed);
        }
        for (int bx = 0; bx < blocks_x; ++bx) {
          const int x0 = bx * B, y0 = by * B;
          if (smooth_texture_blocks_ && x0 + B <= view.width && y0 + B <= view.height) {
            const Cover c = cover(x0, y0);
            if (c == Cover::kDepthEverywhere) {
              composite_depth(x0, y0);
              continue;
            }
            if (c != Cover::kMachine && ShadeSmoothTextureBlock(frame, options.mode, *texture, rays, x0, y0, rgb)) {
              if (c == Cover::kDepth) composite_depth(x0, y0);
              continue;
            }
          }
          for (int y = y0; y < std::min(y0 + B, view.height); y += kTile)
            for (int x = x0; x < std::min(x0 + B, view.width); x += kTile) shade_tile(x, y, scratch);
        }
      }
    });
    return !stopped.load();
  }
  const int tiles_x = (view.width + kTile - 1) / kTile;
  const int tiles_y = (view.height + kTile - 1) / kTile;
  tbb::parallel_for(tbb::blocked_range<int>(0, tiles_y, 2), [&](const tbb::blocked_range<int>& tile_rows) {
    Scratch scratch;
    for (int ty = tile_rows.begin(); ty != tile_rows.end(); ++ty)
      for (int tx = 0; tx < tiles_x; ++tx) shade_tile(tx * kTile, ty * kTile, scratch);
  });
  return true;
}

bool Renderer::ShadeSmoothTextureBlock(const FrameState& frame, RenderMode mode, const DomeTextureFrame& texture,
                                       const PixelRays& rays, int x0, int y0, cv::Mat* rgb) const {
#if defined(__SSSE3__) && defined(__SSE4_1__)
  const DomeTextureLayout& layout = *texture_;
  constexpr int B = kTextureBlock;
  constexpr float e = static_cast<float>(B - 1), h = 0.5f * e;
  const __m128 fx0 = _mm_set1_ps(static_cast<float>(x0) + 0.5f - rays.cx);
  const __m128 fy0 = _mm_set1_ps(static_cast<float>(y0) + 0.5f - rays.cy);
  // The corner pixels, then the centre and the midpoints of the top, left and right edges:
  // where interpolating a smooth map from the corners errs most.
  const DomeLanes c = EvalDome(rays, layout, _mm_add_ps(fx0, _mm_setr_ps(0, e, 0, e)), _mm_add_ps(fy0, _mm_setr_ps(0, 0, e, e)));
  const DomeLanes m = EvalDome(rays, layout, _mm_add_ps(fx0, _mm_setr_ps(h, h, 0, e)), _mm_add_ps(fy0, _mm_setr_ps(h, 0, h, h)));
  if (c.hit != 0xF || m.hit != 0xF) return false;
  const int ground = c.ground | (m.ground << 4);
  if (ground != 0 && ground != 0xFF) return false;
  if (ground == 0) {
    // On the wall, one octant of the octahedral map: its coordinates kink at octant borders.
    for (int k = 0; k < 3; ++k) {
      const int signs = c.octant[k] | (m.octant[k] << 4);
      if (signs != 0 && signs != 0xFF) return false;
    }
  }
  // Interpolated from the corners, bilinearly in u q, v q and q and divided back: on the
  // ground (u, v) are the ground point's x and y, exact in a plane, and go through the ground
  // map per pixel; on the wall they are the texture coordinates.
  // The weight q: along an orthographic view's rays 1; along a pinhole's 1 / s, which is
  // affine in the pixel position over any plane, so u q, v q and q interpolate exactly there.
  const bool on_ground = ground != 0;
  const __m128 weight = rays.pinhole ? _mm_div_ps(_mm_set1_ps(1.0f), c.s) : _mm_set1_ps(1.0f);
  alignas(16) float cu[4], cv[4], cq[4], mu[4], mv[4];
  _mm_store_ps(cu, _mm_mul_ps(on_ground ? c.x : c.u, weight));
  _mm_store_ps(cv, _mm_mul_ps(on_ground ? c.y : c.v, weight));
  _mm_store_ps(cq, weight);
  _mm_store_ps(mu, m.u);
  _mm_store_ps(mv, m.v);
  // Inside the ground's fine disc the ground map is affine, the same operations as
  // GroundMap's inner branch. The disc is convex, so a block whose corners lie inside it (with
  // a margin for rounding) lies inside it whole: then the radius is not needed per pixel.
  bool fine_disc = false;
  if (on_ground) {
    const __m128 r2 = _mm_add_ps(_mm_mul_ps(c.x, c.x), _mm_mul_ps(c.y, c.y));
    const float inner = 0.99f * layout.fine_radius() * layout.fine_radius();
    fine_disc = _mm_movemask_ps(_mm_cmplt_ps(r2, _mm_set1_ps(inner))) == 0xF;
  }
  const __m128 inv_texel = _mm_set1_ps(layout.inv_texel()), centre = _mm_set1_ps(layout.ground_centre());
  // Texture coordinates from what is interpolated.
  auto coords = [&](__m128 a, __m128 b, __m128* u, __m128* v) {
    if (fine_disc) {
      *u = _mm_add_ps(centre, _mm_mul_ps(a, inv_texel));
      *v = _mm_add_ps(centre, _mm_mul_ps(b, inv_texel));
    } else if (on_ground) {
      GroundMap(layout, a, b, u, v);
    } else {
      *u = a;
      *v = b;
    }
  };
  // Mip level from the steps between neighbouring pixels along the block's edges.
  alignas(16) float pu[4], pv[4];
  _mm_store_ps(pu, c.u);
  _mm_store_ps(pv, c.v);
  auto step2 = [&](int a, int b) {
    const float du = (pu[b] - pu[a]) / e, dv = (pv[b] - pv[a]) / e;
    return du * du + dv * dv;
  };
  const int level = MipLevel(std::max(std::max(step2(0, 1), step2(2, 3)), std::max(step2(0, 2), step2(1, 3))));
  const float tolerance = 0.02f * static_cast<float>(1 << level);  // level-0 texels
  {
    // The check points' weights: centre, top, left and right midpoints.
    const __m128 wx = _mm_setr_ps(0.5f, 0.5f, 0.0f, 1.0f), wy = _mm_setr_ps(0.5f, 0.0f, 0.5f, 0.5f);
    auto lerp = [&](const float* q) {
      const __m128 top = _mm_add_ps(_mm_set1_ps(q[0]), _mm_mul_ps(_mm_set1_ps(q[1] - q[0]), wx));
      const __m128 bottom = _mm_add_ps(_mm_set1_ps(q[2]), _mm_mul_ps(_mm_set1_ps(q[3] - q[2]), wx));
      return _mm_add_ps(top, _mm_mul_ps(_mm_sub_ps(bottom, top), wy));
    };
    const __m128 k = _mm_div_ps(_mm_set1_ps(1.0f), lerp(cq));
    __m128 u, v;
    coords(_mm_mul_ps(lerp(cu), k), _mm_mul_ps(lerp(cv), k), &u, &v);
    const __m128 sign_bit = _mm_set1_ps(-0.0f), tol = _mm_set1_ps(tolerance);
    const __m128 off = _mm_or_ps(_mm_cmpgt_ps(_mm_andnot_ps(sign_bit, _mm_sub_ps(u, m.u)), tol),
                                 _mm_cmpgt_ps(_mm_andnot_ps(sign_bit, _mm_sub_ps(v, m.v)), tol));
    if (_mm_movemask_ps(off) != 0) return false;
  }

  const DomePart part = ground ? DomePart::kGround : DomePart::kWall;
  const DomeTextureLayout::Grid& g = layout.grid(part, level);
  // Every sample of the block is placed first, its texels are prefetched, and only then
  // sampled: the texel loads are what the block waits on (texture tiles are far larger
  // than the caches closest to the core), and this way their latencies overlap.
  alignas(32) int tiles[B * B], offsets[B * B], fxs[B * B], fys[B * B];
  // At `level`, 1/16 texel, texel centres at +8 (as TextureDomeTile). Where the build has
  // AVX2, a row of the block is one vector (7 % off a warm rear frame, one thread).
#if defined(__AVX2__)
  {
    const __m256 wx8 = _mm256_setr_ps(0.0f, 1.0f / e, 2.0f / e, 3.0f / e, 4.0f / e, 5.0f / e, 6.0f / e, 1.0f);
    const __m256 zero8 = _mm256_setzero_ps(), half8 = _mm256_set1_ps(0.5f);
    const __m256 scale8 = _mm256_set1_ps(16.0f / static_cast<float>(1 << level));
    const __m256 inv_texel8 = _mm256_set1_ps(layout.inv_texel()), centre8 = _mm256_set1_ps(layout.ground_centre());
    auto fixed8 = [&](__m256 x) {
      return _mm256_cvttps_epi32(_mm256_add_ps(_mm256_mul_ps(_mm256_max_ps(x, zero8), scale8), half8));
    };
    for (int row = 0; row < B; ++row) {
      const float wy = static_cast<float>(row) / e;
      auto lerp = [&](const float* q) {
        const float left = q[0] + (q[2] - q[0]) * wy, right = q[1] + (q[3] - q[1]) * wy;
        return _mm256_add_ps(_mm256_set1_ps(left), _mm256_mul_ps(_mm256_set1_ps(right - left), wx8));
      };
      const __m256 k = _mm256_div_ps(_mm256_set1_ps(1.0f), lerp(cq));
      const __m256 a = _mm256_mul_ps(lerp(cu), k), b = _mm256_mul_ps(lerp(cv), k);
      __m256 u, v;
      if (fine_disc) {
        u = _mm256_add_ps(centre8, _mm256_mul_ps(a, inv_texel8));
        v = _mm256_add_ps(centre8, _mm256_mul_ps(b, inv_texel8));
      } else if (on_ground) {
        GroundMap8(layout, a, b, &u, &v);
      } else {
        u = a;
        v = b;
      }
      const int j = row * B;
      PlaceInTexture8(g, fixed8(u), fixed8(v), tiles + j, offsets + j, fxs + j, fys + j);
    }
  }
#else
  const __m128 scale = _mm_set1_ps(16.0f / static_cast<float>(1 << level));
  const __m128 wx_lo = _mm_setr_ps(0.0f, 1.0f / e, 2.0f / e, 3.0f / e);
  const __m128 wx_hi = _mm_setr_ps(4.0f / e, 5.0f / e, 6.0f / e, 1.0f);
  const __m128 zero = _mm_setzero_ps(), half = _mm_set1_ps(0.5f);
  auto fixed = [&](__m128 x) { return _mm_cvttps_epi32(_mm_add_ps(_mm_mul_ps(_mm_max_ps(x, zero), scale), half)); };
  for (int row = 0; row < B; ++row) {
    const float wy = static_cast<float>(row) / e;
    auto lerp = [&](const float* q, __m128 wx) {
      const float left = q[0] + (q[2] - q[0]) * wy, right = q[1] + (q[3] - q[1]) * wy;
      return _mm_add_ps(_mm_set1_ps(left), _mm_mul_ps(_mm_set1_ps(right - left), wx));
    };
    for (int half_row = 0; half_row < 2; ++half_row) {
      const __m128 wx = half_row ? wx_hi : wx_lo;
      const __m128 k = _mm_div_ps(_mm_set1_ps(1.0f), lerp(cq, wx));
      __m128 u, v;
      coords(_mm_mul_ps(lerp(cu, wx), k), _mm_mul_ps(lerp(cv, wx), k), &u, &v);
      const int j = row * B + 4 * half_row;
      PlaceInTexture4(g, fixed(u), fixed(v), tiles + j, offsets + j, fxs + j, fys + j);
    }
  }
#endif
  // Tiles as pointers (blending those not yet blended), and the prefetches.
  const std::uint32_t* texels[B * B];
  {
    int current = -1;
    const std::uint32_t* t = nullptr;
    for (int j = 0; j < B * B; ++j) {
      if (tiles[j] != current) {
        current = tiles[j];
        t = texture.Tile(part, level, current, [&](std::uint32_t* out) { FillTextureTile(frame, mode, part, level, current, out); });
      }
      texels[j] = t + offsets[j];
      __builtin_prefetch(texels[j]);
      __builtin_prefetch(texels[j] + DomeTextureLayout::kTileStride);
    }
  }
  for (int row = 0; row < B; ++row) {
    alignas(16) std::uint32_t px[B];
    for (int i = 0; i < B; ++i) {
      const int j = row * B + i;
      px[i] = BilinearRgbaTexel(texels[j], DomeTextureLayout::kTileStride, fxs[j], fys[j]);
    }
    // The row's eight texels as 24 bytes of RGB (the block lies inside the view).
    static_assert(B == 8);
    const __m128i to_rgb = _mm_setr_epi8(0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14, -1, -1, -1, -1);
    alignas(16) std::uint8_t bytes[32];
    _mm_store_si128(reinterpret_cast<__m128i*>(bytes), _mm_shuffle_epi8(_mm_load_si128(reinterpret_cast<const __m128i*>(px)), to_rgb));
    _mm_store_si128(reinterpret_cast<__m128i*>(bytes + 16),
                    _mm_shuffle_epi8(_mm_load_si128(reinterpret_cast<const __m128i*>(px + 4)), to_rgb));
    std::uint8_t* out = rgb->ptr<std::uint8_t>(y0 + row) + 3 * x0;
    std::memcpy(out, bytes, 12);
    std::memcpy(out + 12, bytes + 16, 12);
  }
  return true;
#else
  (void)frame; (void)mode; (void)texture; (void)rays; (void)x0; (void)y0; (void)rgb;
  return false;  // tile by tile
#endif
}

void Renderer::RenderCached(const FrameState& frame, const RenderOptions& options, const DepthLayerImage* depth,
                            ViewCache* cache, cv::Mat* rgb) const {
  const VirtualCamera& view = cache->view;
  const Eigen::Isometry3d upper_from_view(cache->upper_from_view);
  const PixelRays rays(view, upper_from_view);
  const CameraMask* tri_mask = AllowedCameras(frame, options.mode);
  const bool draw_machine = options.arm != ArmStyle::kHidden;
  const int ghost = static_cast<int>(std::lround(options.ghost_opacity * 256.0f));
  const int to16 = 4 - cache->uv_shift;
  const int tiles_x = (view.width + kTile - 1) / kTile;
  const int tiles_y = (view.height + kTile - 1) / kTile;
  cache->tile_moving.assign(static_cast<size_t>(tiles_x) * tiles_y, 0);
  if (draw_machine) {
    MarkSphereTiles(frame.moving_spheres, view, upper_from_view.inverse().cast<float>(), tiles_x, tiles_y,
                    &cache->tile_moving);
  }

  // The candidates are sorted by incidence, so the first two the mask allows are the two with
  // the smallest angles.
  auto shade_dome = [&](size_t pixel, std::uint8_t* out) {
    ShadeRecord(frame, tri_mask, cache->dome[pixel], to16, out);
  };
  // The depth mesh where it is drawn, over the dome where it does not cover the pixel.
  auto shade_background = [&](size_t pixel, std::uint8_t* out) {
    if (depth == nullptr) {
      shade_dome(pixel, out);
      return;
    }
    const std::uint32_t over = depth->rgba(pixel);
    if ((over >> 24) == 0xFF) {  // the dome is not seen
      CompositeDepthLayer(over, out);
      return;
    }
    shade_dome(pixel, out);
    CompositeDepthLayer(over, out);
  };
  // Distance to the nearest of the fixed body, the depth mesh and the dome along the pixel's
  // ray: moving links count only in front of it.
  auto static_depth = [&](size_t pixel) {
    const float body = cache->body_depth[pixel];
    return depth ? std::min(body, depth->distance(pixel)) : body;
  };
  // What is there without the moving links: the fixed body (already shaded), the depth mesh or
  // the dome.
  auto shade_static = [&](size_t pixel, std::uint8_t* out) {
    const std::uint32_t body = cache->body_rgb[pixel];
    if (!draw_machine || (body >> 24) == 0 || (depth && depth->distance(pixel) < cache->body_depth[pixel])) {
      shade_background(pixel, out);
      return;
    }
    if (options.arm == ArmStyle::kSolid) {
      out[0] = body & 0xFF; out[1] = (body >> 8) & 0xFF; out[2] = (body >> 16) & 0xFF;
      return;
    }
    shade_background(pixel, out);
    for (int ch = 0; ch < 3; ++ch) out[ch] = Mix8((body >> (8 * ch)) & 0xFF, out[ch], ghost);
  };

  tbb::parallel_for(tbb::blocked_range<int>(0, tiles_y, 2), [&](const tbb::blocked_range<int>& tile_rows) {
    RTCIntersectContext context;
    TilePacket packet;
    for (int ty = tile_rows.begin(); ty != tile_rows.end(); ++ty) {
      const int y0 = ty * kTile, y_end = std::min(y0 + kTile, view.height);
      for (int tx = 0; tx < tiles_x; ++tx) {
        const int x0 = tx * kTile, x_end = std::min(x0 + kTile, view.width);
        if (!cache->tile_moving[static_cast<size_t>(ty) * tiles_x + tx]) {
          for (int y = y0; y < y_end; ++y) {
            std::uint8_t* row = rgb->ptr<std::uint8_t>(y);
            for (int x = x0; x < x_end; ++x) shade_static(static_cast<size_t>(y) * view.width + x, row + 3 * x);
          }
          continue;
        }
        // Only hits in front of the fixed body or the dome count: tfar is their distance.
        float tfar[16];
        for (int i = 0; i < 16; ++i) {
          const int x = std::min(x0 + i % kTile, view.width - 1), y = std::min(y0 + i / kTile, view.height - 1);
          tfar[i] = static_depth(static_cast<size_t>(y) * view.width + x);
        }
        packet.Fill(rays, x0, y0, tfar);
        rtcInitIntersectContext(&context);
        rtcIntersect16(packet.valid, frame.moving_scene.get(), &context, &packet.rh);
        const RTCHit16& hit = packet.rh.hit;
        for (int i = 0; i < 16; ++i) {
          if (!packet.valid[i]) continue;
          const int x = x0 + i % kTile, y = y0 + i / kTile;
          const size_t pixel = static_cast<size_t>(y) * view.width + x;
          std::uint8_t* out = rgb->ptr<std::uint8_t>(y) + 3 * x;
          if (hit.geomID[i] == RTC_INVALID_GEOMETRY_ID) {
            shade_static(pixel, out);
            continue;
          }
          const int link = frame.moving_instance_link[hit.instID[0][i]];
          const Eigen::Vector3f machine =
              ShadeMachine(link, frame.upper_from_links[link], hit.primID[i], hit.u[i], hit.v[i],
                           {hit.Ng_x[i], hit.Ng_y[i], hit.Ng_z[i]}, packet.dirs[i], rays.Footprint(packet.rh.ray.tfar[i]));
          if (options.arm == ArmStyle::kGhost) {
            // Behind a ghosted arm is the dome, never the body: the arm hides the body only
            // where it is in front of it, and ghosting shows the restored background there.
            std::uint8_t behind[3], arm[3];
            shade_background(pixel, behind);
            StoreRgb(machine, arm);
            for (int ch = 0; ch < 3; ++ch) out[ch] = Mix8(arm[ch], behind[ch], ghost);
          } else {
            StoreRgb(machine, out);
          }
        }
      }
    }
  });
}

void Renderer::ShadeRecord(const FrameState& frame, const CameraMask* tri_mask, const DomeSampleRecord& record,
                           int to16, std::uint8_t* out) const {
  SampleBlend(RecordTaps(frame.planes, tri_mask, record, to16, [this](int diff) { return BlendWeight(diff); }), out);
}

namespace {

// Fractional bits of the camera pixels a record keeps: as many as fit the widest camera.
int RecordUvShift(const Rig& rig) {
  int widest = 1;
  for (const RigCamera& cam : rig.cameras) widest = std::max({widest, cam.model.width(), cam.model.height()});
  int shift = 4;
  while (shift > 0 && (widest << shift) > 0xFFFF) --shift;
  return shift;
}

}  // namespace

void Renderer::WriteRecord(const DomeTile& dome, int i, float uv_scale, DomeSampleRecord* out) {
  out->triangle = dome.prims[i];
  for (int k = 0; k < std::min(dome.proj.count[i], DomeSampleRecord::kMaxCandidates); ++k) {
    const TileProjections::Projection& p = dome.proj.p[i][k];
    out->cameras = static_cast<std::uint16_t>((out->cameras & ~(0xF << (4 * k))) | (p.camera << (4 * k)));
    out->levels = static_cast<std::uint8_t>(out->levels | (p.level << (2 * k)));
    out->incidence[k] = static_cast<std::uint16_t>(p.incidence);
    out->uv[2 * k] = static_cast<std::uint16_t>(RoundNonNegative(p.u * uv_scale));
    out->uv[2 * k + 1] = static_cast<std::uint16_t>(RoundNonNegative(p.v * uv_scale));
  }
}

void Renderer::BuildTextureRecords() {
  const int uv_shift = RecordUvShift(rig_);
  const float uv_scale = static_cast<float>(1 << uv_shift);
  for (DomePart part : {DomePart::kGround, DomePart::kWall}) {
    for (int level = 0; level < DomeTextureLayout::kLevels; ++level) {
      DomeTextureLayout::Grid& grid = texture_->mutable_grid(part, level);
      grid.uv_shift = uv_shift;
      // Tile by tile, each with its border row and column, in the order FillTextureTile reads
      // them: one tile's records are one run of memory. Each texel's record is written where
      // its tile holds it; the borders (and what lies past the grid's edge in the last tiles)
      // are copied from there after.
      constexpr int kT = DomeTextureLayout::kTileTexels, kS = DomeTextureLayout::kTileStride;
      auto home = [&grid](int tx, int ty) {
        const int tile = (ty >> DomeTextureLayout::kTileShift) * grid.tiles + (tx >> DomeTextureLayout::kTileShift);
        return static_cast<size_t>(tile) * DomeTextureLayout::kTileSize + static_cast<size_t>((ty & (kT - 1)) * kS + (tx & (kT - 1)));
      };
      grid.records.assign(static_cast<size_t>(grid.tiles) * grid.tiles * DomeTextureLayout::kTileSize, DomeSampleRecord{});
      const double texel = static_cast<double>(1 << level);  // level-0 texels per texel
      const int blocks = (grid.size + kTile - 1) / kTile;
      // 4 x 4 texels at a time, as a view's tile: one packet of rays finds their dome triangles,
      // and ProjectTile picks each camera's mip level from the texel's neighbours.
      tbb::parallel_for(tbb::blocked_range<int>(0, blocks), [&](const tbb::blocked_range<int>& rows) {
        RTCIntersectContext context;
        TilePacket packet;
        DomeTile dome;
        for (int by = rows.begin(); by != rows.end(); ++by) {
          for (int bx = 0; bx < blocks; ++bx) {
            for (int i = 0; i < 16; ++i) {
              const int tx = std::min(bx * kTile + i % kTile, grid.size - 1);
              const int ty = std::min(by * kTile + i / kTile, grid.size - 1);
              Eigen::Vector3d p;
              const double u = (tx + 0.5) * texel, v = (ty + 0.5) * texel;
              const bool on = part == DomePart::kGround ? texture_->GroundPoint(u, v, &p) : texture_->WallPoint(u, v, &p);
              // Ground: straight down onto the disk; wall: out from the sphere's centre.
              Eigen::Vector3d o, d;
              float t0 = 0.0f, t1 = 0.1f;
              if (part == DomePart::kGround) {
                o = p + Eigen::Vector3d(0, 0, 0.05);
                d = Eigen::Vector3d(0, 0, -1);
              } else {
                const Eigen::Vector3d c(0, 0, texture_->wall_centre_z());
                d = (p - c).normalized();
                o = p - 0.5 * d;
                t1 = 1.0f;
              }
              packet.valid[i] = on ? -1 : 0;
              packet.origins[i] = o.cast<float>();
              packet.dirs[i] = d.cast<float>();
              RTCRay16& ray = packet.rh.ray;
              ray.org_x[i] = static_cast<float>(o.x()); ray.org_y[i] = static_cast<float>(o.y()); ray.org_z[i] = static_cast<float>(o.z());
              ray.dir_x[i] = static_cast<float>(d.x()); ray.dir_y[i] = static_cast<float>(d.y()); ray.dir_z[i] = static_cast<float>(d.z());
              ray.tnear[i] = t0;
              ray.tfar[i] = t1;
              ray.time[i] = 0.0f;
              ray.mask[i] = 0xFFFFFFFF;
              ray.id[i] = 0;
              ray.flags[i] = 0;
              packet.rh.hit.geomID[i] = RTC_INVALID_GEOMETRY_ID;
              packet.rh.hit.instID[0][i] = RTC_INVALID_GEOMETRY_ID;
            }
            rtcInitIntersectContext(&context);
            rtcIntersect16(packet.valid, dome_scene_.get(), &context, &packet.rh);
            for (int i = 0; i < 16; ++i) {
              dome.has_point[i] = packet.valid[i] && packet.rh.hit.geomID[i] != RTC_INVALID_GEOMETRY_ID;
              dome.prims[i] = packet.rh.hit.primID[i];
              dome.bary_u[i] = packet.rh.hit.u[i];
              dome.bary_v[i] = packet.rh.hit.v[i];
            }
            ProjectTile(dome.has_point, dome.prims, dome.bary_u, dome.bary_v, &dome.proj);
            for (int i = 0; i < 16; ++i) {
              const int tx = bx * kTile + i % kTile, ty = by * kTile + i / kTile;
              if (!dome.has_point[i] || tx >= grid.size || ty >= grid.size) continue;
              WriteRecord(dome, i, uv_scale, &grid.records[home(tx, ty)]);
            }
          }
        }
      });
      // A tile's border is its right and lower neighbours' first column and row (and the
      // diagonal neighbour's first record in the corner). Past the grid's edge (the last
      // tiles' border, and their texels beyond it) the edge texel's record stands in, so the
      // texture's last texels repeat as a clamped image's do.
      tbb::parallel_for(0, grid.tiles * grid.tiles, [&](int tile) {
        const int x0 = (tile % grid.tiles) * kT, y0 = (tile / grid.tiles) * kT;
        DomeSampleRecord* out = grid.records.data() + static_cast<size_t>(tile) * DomeTextureLayout::kTileSize;
        for (int ly = 0; ly < kS; ++ly) {
          for (int lx = 0; lx < kS; ++lx) {
            const int tx = x0 + lx, ty = y0 + ly;
            if (lx < kT && ly < kT && tx < grid.size && ty < grid.size) continue;  // its own
            out[ly * kS + lx] = grid.records[home(std::min(tx, grid.size - 1), std::min(ty, grid.size - 1))];
          }
        }
      });
    }
  }
}

void Renderer::FillTextureTile(const FrameState& frame, RenderMode mode, DomePart part, int level, int tile,
                               std::uint32_t* texels) const {
  const DomeTextureLayout::Grid& grid = texture_->grid(part, level);
  const CameraMask* tri_mask = AllowedCameras(frame, mode);
  const int to16 = 4 - grid.uv_shift;
  const DomeSampleRecord* records = grid.records.data() + static_cast<size_t>(tile) * DomeTextureLayout::kTileSize;
  for (int ly = 0; ly < DomeTextureLayout::kTileStride; ++ly) {
    const DomeSampleRecord* row = records + ly * DomeTextureLayout::kTileStride;
    std::uint32_t* out = texels + ly * DomeTextureLayout::kTileStride;
    // The row's camera pixels first, fetched, then the blends: a texel row crosses camera
    // rows, and their misses then overlap instead of stalling one texel after the other.
    BlendTaps taps[DomeTextureLayout::kTileStride];
    for (int lx = 0; lx < DomeTextureLayout::kTileStride; ++lx) {
      taps[lx] = RecordTaps(frame.planes, tri_mask, row[lx], to16,
                            [this](int diff) { return BlendWeight(diff); });
      PrefetchBlend(taps[lx]);
    }
    for (int lx = 0; lx < DomeTextureLayout::kTileStride; ++lx) out[lx] = SampleBlendTexel(taps[lx]);
  }
}

void Renderer::TextureDomeTile(const PixelRays& rays, int x0, int y0, bool exact_distance, TextureTile* out) const {
  const DomeTextureLayout& tex = *texture_;
  float u[16] = {}, v[16] = {};
#if defined(__SSSE3__) && defined(__SSE4_1__)
  // Four pixels per vector (EvalDome).
  auto eval = [&](__m128 px, __m128 py) { return EvalDome(rays, tex, px, py); };
  const float fx0 = static_cast<float>(x0) + 0.5f - rays.cx, fy0 = static_cast<float>(y0) + 0.5f - rays.cy;
  bool done = false;
  if (!exact_distance) {
    // Most tiles see one smooth piece of the dome: the exact coordinates at the four corner
    // pixels, interpolated in between, are then within a small fraction of a texel. A tile
    // qualifies when all corners hit the same part (and, on the wall, the same octant of the
    // octahedral map, whose coordinates kink at octant borders) and their distances differ by
    // less than 30 %: the view-to-dome map is then close to affine across it (the error of
    // interpolating a projective map grows with the square of the relative depth change).
    const DomeLanes c = eval(_mm_add_ps(_mm_set1_ps(fx0), _mm_setr_ps(0, 3, 0, 3)),
                         _mm_add_ps(_mm_set1_ps(fy0), _mm_setr_ps(0, 0, 3, 3)));
    const bool same_part = c.ground == 0 || c.ground == 0xF;
    const bool same_octant = c.ground == 0xF || ((c.octant[0] == 0 || c.octant[0] == 0xF) &&
                                                 (c.octant[1] == 0 || c.octant[1] == 0xF) &&
                                                 (c.octant[2] == 0 || c.octant[2] == 0xF));
    alignas(16) float ct[4], cu[4], cv[4];
    _mm_store_ps(ct, c.t);
    _mm_store_ps(cu, c.u);
    _mm_store_ps(cv, c.v);
    const float t_min = std::min(std::min(ct[0], ct[1]), std::min(ct[2], ct[3]));
    const float t_max = std::max(std::max(ct[0], ct[1]), std::max(ct[2], ct[3]));
    if (c.hit == 0xF && same_part && same_octant && t_max < 1.3f * t_min) {
      const DomePart part = c.ground == 0xF ? DomePart::kGround : DomePart::kWall;
      const __m128 wx = _mm_setr_ps(0.0f, 1.0f / 3, 2.0f / 3, 1.0f);
      for (int row = 0; row < kTile; ++row) {
        const float wy = static_cast<float>(row) / 3.0f;
        auto lerp_row = [&](const float* corner) {
          const float left = corner[0] + (corner[2] - corner[0]) * wy, right = corner[1] + (corner[3] - corner[1]) * wy;
          return _mm_add_ps(_mm_set1_ps(left), _mm_mul_ps(_mm_set1_ps(right - left), wx));
        };
        _mm_storeu_ps(out->t + 4 * row, lerp_row(ct));
        _mm_storeu_ps(u + 4 * row, lerp_row(cu));
        _mm_storeu_ps(v + 4 * row, lerp_row(cv));
      }
      for (int i = 0; i < 16; ++i) {
        out->has_point[i] = 1;
        out->part[i] = part;
      }
      done = true;
    }
  }
  if (!done) {
    const __m128 px = _mm_add_ps(_mm_set1_ps(fx0), _mm_setr_ps(0, 1, 2, 3));
#pragma GCC unroll 4
    for (int row = 0; row < kTile; ++row) {
      const DomeLanes l = eval(px, _mm_set1_ps(fy0 + static_cast<float>(row)));
      _mm_storeu_ps(out->t + 4 * row, l.t);
      _mm_storeu_ps(u + 4 * row, l.u);
      _mm_storeu_ps(v + 4 * row, l.v);
      for (int j = 0; j < 4; ++j) {
        out->has_point[4 * row + j] = (l.hit >> j) & 1;
        out->part[4 * row + j] = ((l.ground >> j) & 1) ? DomePart::kGround : DomePart::kWall;
      }
    }
  }
#else
  (void)exact_distance;  // every pixel is exact here
  const float rg2 = tex.ground_radius() * tex.ground_radius();
  const float cz = tex.wall_centre_z(), R2 = tex.wall_radius() * tex.wall_radius();
  const float inf = std::numeric_limits<float>::infinity();
  for (int i = 0; i < 16; ++i) {
    out->has_point[i] = 0;
    out->t[i] = inf;
    const int x = std::min(x0 + i % kTile, rays.width - 1), y = std::min(y0 + i / kTile, rays.height - 1);
    Eigen::Vector3f o, d;
    rays.Ray(x, y, &o, &d);
    // The nearest of the ground disk and the wall, either face (as for a traced ray).
    float best = inf;
    DomePart part = DomePart::kGround;
    if (d.z() != 0.0f) {
      const float t = -o.z() / d.z();
      const float gx = o.x() + t * d.x(), gy = o.y() + t * d.y();
      if (t > 0.0f && gx * gx + gy * gy <= rg2) best = t;
    }
    const Eigen::Vector3f oc(o.x(), o.y(), o.z() - cz);
    const float b = oc.dot(d), disc = b * b - (oc.squaredNorm() - R2);
    if (disc >= 0.0f) {
      const float s = std::sqrt(disc);
      for (float t : {-b - s, -b + s}) {
        if (t > 0.0f && t < best && o.z() + t * d.z() >= 0.0f) {
          best = t;
          part = DomePart::kWall;
          break;
        }
      }
    }
    if (!(best < inf)) continue;
    out->has_point[i] = 1;
    out->t[i] = best;
    out->part[i] = part;
    const Eigen::Vector3f p = o + best * d;
    if (part == DomePart::kGround) {
      tex.GroundCoord(p.x(), p.y(), &u[i], &v[i]);
    } else {
      tex.WallCoord(p, &u[i], &v[i]);
    }
  }
#endif
  // One texture level per part for the tile, from the largest step between neighbouring
  // pixels on that part (4 x 4 pixels see about the same footprint); steps across the
  // octahedral map's outer edge, where the coordinates jump, do not count.
  // (Two running maxima in registers: an array indexed by part would put a store and a
  // reload on every step's dependency chain.)
  float f2_ground = 0.0f, f2_wall = 0.0f;
  for (int i = 0; i < 16; ++i) {
    const int right = i % kTile + 1 < kTile ? i + 1 : i, down = i + kTile < 16 ? i + kTile : i;
    for (int n : {right, down}) {
      const float du = u[n] - u[i], dv = v[n] - v[i];
      float d2 = du * du + dv * dv;
      const bool same = out->has_point[i] && out->has_point[n] && out->part[n] == out->part[i] && d2 < 64.0f * 64.0f;
      d2 = same ? d2 : 0.0f;
      const bool ground = out->part[i] == DomePart::kGround;
      f2_ground = std::max(f2_ground, ground ? d2 : 0.0f);
      f2_wall = std::max(f2_wall, ground ? 0.0f : d2);
    }
  }
  const float f2[2] = {f2_ground, f2_wall};
  const int levels[2] = {MipLevel(f2[0]), MipLevel(f2[1])};
  for (int i = 0; i < 16; ++i) {
    const int level = levels[static_cast<int>(out->part[i])];
    out->level[i] = level;
    const float scale = 16.0f / static_cast<float>(1 << level);
    out->u[i] = RoundNonNegative(std::max(u[i], 0.0f) * scale);
    out->v[i] = RoundNonNegative(std::max(v[i], 0.0f) * scale);
  }
}

bool ViewCache::Matches(const VirtualCamera& v, const Eigen::Isometry3d& upper_from_v) const {
  return v.width == view.width && v.height == view.height && v.projection == view.projection &&
         v.horizontal_fov_deg == view.horizontal_fov_deg && v.metres_per_pixel == view.metres_per_pixel &&
         upper_from_v.matrix() == upper_from_view && static_cast<size_t>(v.width) * v.height == dome.size();
}

size_t ViewCache::Bytes() const {
  return dome.size() * sizeof(DomePixel) + body_rgb.size() * sizeof(std::uint32_t) +
         body_depth.size() * sizeof(float) + tile_moving.size() + raster.Bytes() + depth_layer.Bytes();
}

void Renderer::BuildViewCache(const VirtualCamera& view, const Eigen::Isometry3d& upper_from_view, ViewCache* cache) const {
  const size_t n = static_cast<size_t>(view.width) * view.height;
  cache->view = view;
  cache->upper_from_view = upper_from_view.matrix();
  cache->uv_shift = RecordUvShift(rig_);
  const float uv_scale = static_cast<float>(1 << cache->uv_shift);
  cache->dome.assign(n, ViewCache::DomePixel{});
  cache->body_rgb.assign(n, 0);
  cache->body_depth.assign(n, std::numeric_limits<float>::infinity());
  const PixelRays rays(view, upper_from_view);
  const Eigen::Isometry3f view_from_upper = upper_from_view.inverse().cast<float>();
  // Which triangle each pixel sees comes from the raster the view's first frame drew; the ray
  // through the pixel's centre then gives the hit on that triangle as a traced ray would.
  const int tiles_x = (view.width + kTile - 1) / kTile;
  const int tiles_y = (view.height + kTile - 1) / kTile;
  // The fixed body is traced only where its bounding spheres can be.
  cache->tile_moving.assign(static_cast<size_t>(tiles_x) * tiles_y, 0);
  MarkSphereTiles(body_spheres_, view, view_from_upper, tiles_x, tiles_y, &cache->tile_moving);
  tbb::parallel_for(tbb::blocked_range<int>(0, tiles_y, 1), [&](const tbb::blocked_range<int>& tile_rows) {
    RTCIntersectContext context;
    TilePacket packet;
    DomeTile dome;
    for (int ty = tile_rows.begin(); ty != tile_rows.end(); ++ty) {
      for (int tx = 0; tx < tiles_x; ++tx) {
        const int x0 = tx * kTile, y0 = ty * kTile;
        RasterDomeTile(cache->raster, rays, x0, y0, &dome);
        for (int i = 0; i < 16; ++i) {
          if (!dome.has_point[i]) continue;
          const size_t pixel = static_cast<size_t>(y0 + i / kTile) * view.width + x0 + i % kTile;
          WriteRecord(dome, i, uv_scale, &cache->dome[pixel]);
          cache->body_depth[pixel] = dome.t[i];
        }
        if (!cache->tile_moving[static_cast<size_t>(ty) * tiles_x + tx]) continue;
        // The body fixed in the upper frame does not move in this view: shade it once.
        packet.Fill(rays, x0, y0, dome.t);
        rtcInitIntersectContext(&context);
        rtcIntersect16(packet.valid, body_scene_.get(), &context, &packet.rh);
        const RTCHit16& hit = packet.rh.hit;
        for (int i = 0; i < 16; ++i) {
          if (!packet.valid[i] || hit.geomID[i] == RTC_INVALID_GEOMETRY_ID) continue;
          const size_t pixel = static_cast<size_t>(y0 + i / kTile) * view.width + x0 + i % kTile;
          const int link = body_instance_link_[hit.instID[0][i]];
          const Eigen::Vector3f c =
              ShadeMachine(link, neutral_upper_from_links_[link], hit.primID[i], hit.u[i], hit.v[i],
                           {hit.Ng_x[i], hit.Ng_y[i], hit.Ng_z[i]}, packet.dirs[i], rays.Footprint(packet.rh.ray.tfar[i]));
          std::uint8_t rgb8[3];
          StoreRgb(c, rgb8);
          cache->body_rgb[pixel] = 0xFF000000u | rgb8[0] | (rgb8[1] << 8) | (rgb8[2] << 16);
          cache->body_depth[pixel] = packet.rh.ray.tfar[i];
        }
      }
    }
  });
}

}  // namespace excaview::scene
