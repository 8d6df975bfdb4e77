// How the RGB-D depth mesh appears in a view (seed 000 §4.1.2): the dig site in 3D, drawn in
// front of the dome's flat ground.
//
// What this module promises:
//  - Priority. Wherever a layer draws the mesh, the mesh is the background of the pixel, not
//    the dome: a pit below the ground plane is seen at its true depth from the side instead of
//    painted onto z = 0. The renderer still depth-tests the machine against it (the bucket in
//    front of the pit hides it, the pit's rim in front of the tracks hides them).
//  - Layers, each on or off per view:
//      surface    the mesh's triangles in the colours of the RGB-D colour image (each triangle
//                 interpolates its three points' colours), so the points cover the ground
//                 without the dome showing between them;
//      points     the mesh's vertices as round dots in their own colour;
//      wireframe  grid lines of the mesh every `wire_every` vertices, coloured by the height
//                 above (or depth below) the ground plane with the colour map below.
//    Lines and dots keep their width in pixels at any distance and are anti-aliased: each pixel
//    measures its distance to the nearest line or dot in its own pixel units (from the grid
//    coordinates at its neighbours' rays), so a wireframe seen at a grazing angle does not
//    break up or smear.
//  - The colour map (HeightColour) is piecewise linear over h / height_range_m, clamped:
//        -1 blue (0, 0, 255)   -0.5 cyan (0, 255, 255)   0 green (0, 255, 0)
//        +0.5 yellow (255, 255, 0)   +1 red (255, 0, 0)
//    so a pit reads blue, the ground green and a spoil heap or the bucket's load red.
//    DrawHeightLegend draws that bar with its scale into a frame.
//  - Both ways of finding the mesh under a pixel give the same picture: rasterising it
//    (DomeRaster, for live views) or tracing its Embree scene (the offline path).
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>
#include <vector>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "scene/dome_raster.h"
#include "scene/rgbd_updater.h"
#include "scene/virtual_camera.h"

namespace excaview::scene {

enum DepthLayer : unsigned {
  kDepthSurface = 1u << 0,
  kDepthWireframe = 1u << 1,
  kDepthPoints = 1u << 2,
};
constexpr unsigned kDefaultDepthLayers = kDepthSurface | kDepthWireframe;

struct DepthLayerStyle {
  unsigned layers = kDefaultDepthLayers;  // DepthLayer bits; 0 = the mesh is not drawn
  float height_range_m = 1.0f;            // the colour map's ends, metres above / below ground
  // A grid line every this many mesh vertices: 12 at the default step of 2 is one every 24
  // depth pixels, about 16 cm at 3 m with the default sensor; denser lines hide the surface.
  int wire_every = 12;
  float wire_width_px = 1.5f;
  int point_every = 1;                    // a dot on every this many mesh vertices (both ways)
  float point_radius_px = 1.2f;
  // Coarser grids (DepthMesh::coarser) for the raster (0: the full grid). A mesh seen from
  // afar is foreshortened into slivers a pixel or two long and a fraction of one high, and
  // the raster pays per triangle, not per pixel.
  //  - shape: each block of the mesh (DepthMeshBlocks, 16 x 16 quads of the full grid) is
  //    drawn from the coarsest grid whose triangles' sides stay within this there (over the
  //    coarsest grid's triangles in the block), so that a mesh seen at a slant is drawn fine
  //    where it is near and coarse where it is far; blocks wholly outside the view are not
  //    drawn. At 8 px silhouettes and the rims of holes keep their outline, while every 4th
  //    vertex of the front-high preset (sides up to 12 px) shows steps along the pit's rim.
  //  - colour: the surface's colours come from the coarsest grid whose sides stay within
  //    this at 9 of 10 places sampled over the mesh's part in the view (no block is drawn
  //    coarser), interpolated bilinearly at the point's place in that grid, so a coarse
  //    triangle shows the colour image's detail down to a few pixels instead of blending its
  //    three corners; a grid of coarser vertices is the full one's colours filtered, so a view
  //    from afar does not alias the colour image.
  // The trace (offline) always draws the full grid, and so does the raster with shape 0.
  float shape_grid_max_px = 8.0f;
  float colour_grid_max_px = 3.0f;

  bool operator==(const DepthLayerStyle&) const = default;
};

// The colour of height `height_m` above the ground (negative: below), RGB.
std::array<std::uint8_t, 3> HeightColour(float height_m, float range_m);

// Draws the colour map as a vertical bar with its scale (+range, 0, -range metres) into the
// bottom-left corner of `rgb` (RGB8), sized to the frame.
void DrawHeightLegend(float range_m, cv::Mat* rgb);

// What the depth mesh puts on each pixel of one view. One per viewer: it keeps its buffers.
class DepthLayerImage {
 public:
  enum class Method { kRaster, kTrace };

  // Draws `depth` (its mesh placed in the current upper frame by `upper_from_mesh`) as seen by
  // `view` at `upper_from_view`, with the layers of `style`. The same mesh (frame and capture
  // time), placement, view and style as the last call draws nothing again: the RGB-D sensor
  // sends fewer frames than the cameras, and a still viewer keeps its picture of the mesh.
  // kTrace needs the frame's BVH; a frame without one (DepthBvhUpdate::kNone) is rasterised.
  void Draw(const DepthMeshFrame& depth, const Eigen::Isometry3f& upper_from_mesh, const VirtualCamera& view,
            const Eigen::Isometry3d& upper_from_view, const DepthLayerStyle& style, Method method);

  int width() const { return width_; }
  int height() const { return height_; }
  // True when some pixel has a layer on it.
  bool drawn() const { return drawn_; }
  // Per pixel (row-major): the layers' colour premultiplied by their coverage in the low three
  // bytes (R, G, B) and the coverage in the top byte (0: nothing, 255: opaque). Composite over
  // what is behind as out = rgb + (255 - A) / 255 * behind.
  std::uint32_t rgba(size_t pixel) const { return rgba_[pixel]; }
  // Distance along the pixel's ray (PixelRays, metres) to the mesh where the coverage is not
  // 0, +infinity elsewhere.
  float distance(size_t pixel) const { return distance_[pixel]; }
  // Every pixel outside these has coverage 0.
  const DomeRaster::PixelBounds& written() const { return written_; }
  // The grids the last draw used: for its triangles the coarsest and the finest (the raster
  // picks one per block of the mesh, DepthMeshBlocks), and for its colours; 0 the full one,
  // l DepthMesh::coarser[l - 1].
  int level() const { return level_; }
  int finest_level() const { return finest_level_; }
  int colour_level() const { return colour_level_; }
  // Memory it holds, bytes: its picture. The raster it draws with is shared scratch, one per
  // core for all views, held only while drawing.
  size_t Bytes() const { return rgba_.capacity() * sizeof(std::uint32_t) + distance_.capacity() * sizeof(float); }

 private:
  // What the buffers hold now, to tell whether a call would draw the same again.
  struct Key {
    const DepthMeshFrame* frame = nullptr;
    std::int64_t capture_us = 0;
    Eigen::Matrix4f upper_from_mesh = Eigen::Matrix4f::Zero();
    Eigen::Matrix4d upper_from_view = Eigen::Matrix4d::Zero();
    VirtualCamera view;
    DepthLayerStyle style;
    Method method = Method::kRaster;
    bool Same(const Key& o) const;
  };
  Key key_;
  int width_ = 0, height_ = 0;
  bool drawn_ = false;
  int level_ = 0;
  int finest_level_ = 0;
  int colour_level_ = 0;
  // Every pixel outside these is (0, +infinity): what the next draw has to clear.
  DomeRaster::PixelBounds written_;
  std::vector<std::uint32_t> rgba_;
  std::vector<float> distance_;
};

// The coarsest grid of `mesh` whose triangles' longest sides stay within `max_px` in `view`
// at 9 of 10 sampled places (see DepthLayerStyle; 0: the full grid), with the mesh placed in
// the view frame (x right, y down, z ahead) by `view_from_mesh`.
int DepthGridLevel(const DepthMesh& mesh, const VirtualCamera& view, const Eigen::Isometry3f& view_from_mesh,
                   float max_px);
// Its two steps: the full grid's triangles' longest side per grid step at the 90th percentile
// of the sampled places, in pixels (negative when no sampled place lies in the view), and the
// level that side allows.
float DepthGridSidePx(const DepthMesh& mesh, const VirtualCamera& view, const Eigen::Isometry3f& view_from_mesh);
int DepthGridLevel(const DepthMesh& mesh, float side_px, float max_px);

// `rgba` (DepthLayerImage::rgba) over `behind`, in place. An opaque pixel replaces `behind`
// without reading it (a caller may leave it unset there).
inline void CompositeDepthLayer(std::uint32_t rgba, std::uint8_t* behind) {
  const int a = static_cast<int>(rgba >> 24);
  if (a == 0) return;
  if (a == 0xFF) {
    behind[0] = rgba & 0xFF; behind[1] = (rgba >> 8) & 0xFF; behind[2] = (rgba >> 16) & 0xFF;
    return;
  }
  for (int ch = 0; ch < 3; ++ch) {
    const int over = static_cast<int>((rgba >> (8 * ch)) & 0xFF);
    behind[ch] = static_cast<std::uint8_t>(std::min(255, over + ((255 - a) * behind[ch] + 127) / 255));
  }
}

}  // namespace excaview::scene
