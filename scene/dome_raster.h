// Which dome triangle each pixel of a view sees, by rasterising the dome mesh with a depth test.
//
// A viewer that moves needs every pixel's dome triangle again each frame. Tracing a ray per
// pixel through the dome's BVH costs several times more than drawing the dome's triangles: the
// mesh is fixed, its triangles cover a few pixels each, and the view is a pinhole or an
// orthographic camera. The result is exactly what a ray per pixel centre would hit (same
// triangle wherever one triangle is nearest; on a shared edge one of the two, decided by the
// top-left rule so that no pixel falls between two triangles), and the renderer recovers the
// hit's distance and barycentric coordinates from the triangle and the pixel's ray. Any other
// triangle mesh drawn into a view (the RGB-D depth mesh) uses the same code.
#pragma once

#include <cstdint>
#include <vector>

#include <Eigen/Geometry>

#include "scene/dome.h"
#include "scene/virtual_camera.h"

namespace excaview::scene {

class DomeRaster {
 public:
  static constexpr std::uint32_t kNoTriangle = 0xFFFFFFFFu;

  // Draws `dome` (upper frame) as seen by `view`, placed by `view_from_upper`. Both faces of
  // every triangle count, as for a ray. Reuses its buffers: no allocation once sized.
  void Draw(const DomeMesh& dome, const VirtualCamera& view, const Eigen::Isometry3f& view_from_upper);
  // Triangles drawn with their front face only: range r, triangles [first[r], first[r + 1]),
  // where front_only[r]. A front face winds counter-clockwise seen from the eye, as a closed
  // mesh's outward faces do: seen from outside such a mesh its back faces are never nearest,
  // and dropping them spares scanning every layer behind its near side. Seen from inside it
  // (or with the mesh cut by the near plane), both faces must count: the caller says which.
  struct FaceRanges {
    std::vector<std::uint32_t> first;  // one entry per range, then the end
    std::vector<std::uint8_t> front_only;
  };
  // The same for any mesh: `indices` holds 3 vertex indices per triangle, and the triangle a
  // pixel reports is its place there (index / 3). Without `faces` both faces of all count.
  // With `used`, only those vertices are projected (the triangles must name no others, and
  // view_positions() holds no others): a mesh drawn in part projects only that part.
  void Draw(const std::vector<Eigen::Vector3f>& positions, const std::vector<std::uint32_t>& indices,
            const VirtualCamera& view, const Eigen::Isometry3f& view_from_mesh, const FaceRanges* faces = nullptr,
            const std::vector<std::uint32_t>* used = nullptr);

  int width() const { return width_; }
  int height() const { return height_; }
  // Per pixel (row-major): the nearest dome triangle whose surface covers the pixel's centre,
  // or kNoTriangle.
  const std::vector<std::uint32_t>& triangles() const { return triangle_; }
  // The last Draw's vertices in the view frame (x right, y down, z along the view), in the
  // mesh's order: what a caller shading the drawn pixels intersects their rays with.
  const std::vector<Eigen::Vector3f>& view_positions() const { return view_positions_; }
  std::uint32_t TriangleAt(int x, int y) const { return triangle_[static_cast<size_t>(y) * width_ + x]; }
  // The pixels the last Draw can have given a triangle: columns x0..x1 and rows y0..y1,
  // inclusive (empty when x0 > x1). Every pixel outside is kNoTriangle, so a caller that only
  // wants the drawn pixels of a mesh covering a few percent of the view scans just these.
  struct PixelBounds {
    int x0 = 0, y0 = 0, x1 = -1, y1 = -1;
    bool empty() const { return x0 > x1 || y0 > y1; }
  };
  const PixelBounds& bounds() const { return bounds_; }
  // Sets every triangle up with its depth plane and scans its whole bounding box with the edge
  // tests one pixel at a time in 64 bits: the reference that wide triangles' exact row spans,
  // narrow ones' four-pixel vectors and tiny ones' splats must match (tests).
  void set_reference_scan(bool on) { reference_scan_ = on; }
  // Narrow triangles are scanned eight pixels at a time where the CPU has AVX2 (the default
  // there), else four; off forces the four-wide path (tests hold both to the reference).
  void set_avx2(bool on) { avx2_ = on && CpuHasAvx2(); }
  static bool CpuHasAvx2();
  // Memory held by its buffers (their capacity), bytes.
  size_t Bytes() const;

 private:
  // One triangle (or one piece of a clipped one) ready to scan: vertices in 1/256 px, the
  // depth plane, the pixel rows and columns it can cover.
  struct Setup {
    std::int32_t x[3], y[3];
    float depth_a, depth_b, depth_c;  // nearness(px, py) = a px + b py + c, larger is nearer
    std::uint32_t triangle;
    std::int32_t x0, x1, y0, y1;      // inclusive pixel bounds, inside the view
  };
  // A vertex in the image: position (px), nearness, its fixed-point snap and on which sides of
  // the near plane and the guard band it lies (kOutside* bits). Computed once per vertex, not
  // once per triangle that uses it.
  struct Projected {
    float u, v, nearness;
    std::int32_t x, y;
    std::uint32_t outside;
  };
  // A pixel centre that a tiny triangle covers, with the triangle's nearness there. Most
  // triangles of a dense mesh seen from afar cover one or two pixel centres: they are tested
  // and interpolated at those centres right away, without a depth plane or a scan.
  struct Splat {
    std::int32_t x, y;
    float nearness;
    std::uint32_t triangle;
  };
  // What one chunk of triangles adds: setups to scan and splats.
  struct alignas(64) ChunkOutput {
    std::vector<Setup> setups;
    std::vector<Splat> splats;
  };
  // Inlined by force (dome_raster.cc alone calls it): as a call per vertex it cost 4 % of the
  // depth mesh's draw.
  [[gnu::always_inline]] inline Projected Project(const Eigen::Vector3f& p) const;
  // Adds the triangle with view-space corners `p` (already inside the guard band and in front
  // of the eye, or clipped so) to `out`.
  void AddSetup(const Eigen::Vector3f p[3], std::uint32_t triangle, bool front_only, ChunkOutput* out) const;
  // The same for corners already projected (all inside the guard band, in front of the eye).
  void AddProjected(const Projected* c[3], std::uint32_t triangle, bool front_only, ChunkOutput* out) const;
  // Clips a triangle that crosses the near plane or leaves the guard band and adds its pieces.
  void AddClipped(const Eigen::Vector3f p[3], std::uint32_t triangle, bool front_only, ChunkOutput* out) const;
  // Whether `s` covers the centre of pixel (x, y), by ScanBand's edge functions and tie rule.
  static bool Covers(const Setup& s, int x, int y);
  void ScanBand(int band);

  int width_ = 0, height_ = 0;
  bool pinhole_ = true;
  float focal_ = 1.0f, metres_per_pixel_ = 1.0f, cx_ = 0.0f, cy_ = 0.0f;
  std::vector<Eigen::Vector3f> view_positions_;
  std::vector<Projected> projected_;
  std::vector<ChunkOutput> chunks_;  // per chunk of triangles
  std::vector<std::uint32_t> band_start_, band_cursor_;  // per band of kBandRows rows: where its items start
  std::vector<const Setup*> band_items_;                  // the setups each band scans, in chunk order
  std::vector<std::uint32_t> band_splat_start_;          // the same for the splats
  std::vector<Splat> band_splats_;
  std::vector<std::uint32_t> triangle_;
  std::vector<float> nearness_;
  PixelBounds bounds_;
  static constexpr int kBandRows = 16;
  // Triangles whose box is at least this many pixels wide are scanned in exact row spans.
  static constexpr int kSpanMinWidth = 8;
  // Triangles with at most this many pixel centres in their box become splats, when they are
  // also at most kSplatMaxExtent (1/256 px) across, which keeps their edge functions in 32 bits
  // (a huge triangle whose box the view's border cuts small is set up as usual).
  static constexpr int kSplatMaxCentres = 4;
  static constexpr std::int32_t kSplatMaxExtent = 16 * 256;
  bool reference_scan_ = false;
  bool avx2_ = CpuHasAvx2();
};

}  // namespace excaview::scene
