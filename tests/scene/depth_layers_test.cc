// The depth layers on a synthetic flat ground seen from above, where the answer is known: the
// colour map's stops, the wireframe's and the dots' sizes in pixels, the surface's colours,
// raster and trace agreeing, the legend, and the mesh export read back.
#include "scene/depth_layers.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>

#include <assimp/Importer.hpp>
#include <assimp/postprocess.h>
#include <assimp/scene.h>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <unistd.h>

#include "scene/mesh_export.h"
#include "scene/rgbd_sensor.h"
#include "scene/virtual_camera.h"

namespace excaview::scene {
namespace {

namespace fs = std::filesystem;

// The default 640 x 480 sensor 3 m above the ground looking straight down over the origin, the
// image's x along the upper frame's x.
const Eigen::Isometry3d kUpperFromSensorDown =
    LookAt(Eigen::Vector3d(0.0, 0.0, 3.0), Eigen::Vector3d(0.0, 0.0, 0.0), Eigen::Vector3d::UnitX());

// A depth frame with every pixel at `depth_mm` and a colour that encodes the pixel.
RgbdFrame PlaneFrame(const RgbdSensor& sensor, std::uint16_t depth_mm) {
  RgbdFrame frame;
  frame.depth_mm = cv::Mat(sensor.intrinsics.height, sensor.intrinsics.width, CV_16UC1, cv::Scalar(depth_mm));
  frame.rgb.create(sensor.intrinsics.height, sensor.intrinsics.width, CV_8UC3);
  for (int y = 0; y < frame.rgb.rows; ++y)
    for (int x = 0; x < frame.rgb.cols; ++x) frame.rgb.at<cv::Vec3b>(y, x) = cv::Vec3b(x / 3, y / 2, 90);
  frame.capture_us = 1000;
  return frame;
}

struct Fixture {
  std::shared_ptr<EmbreeDevice> device;
  DepthMeshFrame depth;
};

// The mesh of PlaneFrame at `depth_mm` (depth 3000: the ground itself).
Fixture FlatMesh(std::uint16_t depth_mm) {
  Fixture f;
  f.device = *EmbreeDevice::Create(2);
  const RgbdSensor sensor;
  auto builder = DepthMeshBuilder::Create(sensor);
  EXPECT_TRUE(builder.ok());
  EXPECT_TRUE(builder->Build(PlaneFrame(sensor, depth_mm), kUpperFromSensorDown, Eigen::Isometry3d::Identity(),
                             &f.depth.mesh)
                  .ok());
  auto geometry = DepthMeshGeometry::Create(f.device, f.depth.mesh.vertex_count(), f.depth.mesh.max_triangle_count());
  EXPECT_TRUE(geometry.ok());
  f.depth.geometry = std::move(*geometry);
  EXPECT_TRUE(f.depth.geometry->Update(f.depth.mesh).ok());
  return f;
}

// Straight down over the origin at 1 cm per pixel.
VirtualCamera TopView() {
  VirtualCamera view;
  view.projection = Projection::kOrthographic;
  view.width = 600;
  view.height = 440;
  view.metres_per_pixel = 0.01;
  view.parent_from_view = LookAt(Eigen::Vector3d(0.0, 0.0, 10.0), Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitX());
  return view;
}

// Draws `f`'s mesh, where it was built, into the top view by the raster.
void DrawTop(const Fixture& f, const DepthLayerStyle& style, DepthLayerImage* image) {
  image->Draw(f.depth, Eigen::Isometry3f::Identity(), TopView(), TopView().parent_from_view, style,
              DepthLayerImage::Method::kRaster);
}

// Sum of coverage over the view, in pixels, and the number of pixels with any.
struct Cover {
  double alpha_px = 0.0;
  int pixels = 0;
};
Cover Measure(const DepthLayerImage& image) {
  Cover c;
  for (size_t p = 0; p < static_cast<size_t>(image.width()) * image.height(); ++p) {
    const int a = static_cast<int>(image.rgba(p) >> 24);
    c.alpha_px += a / 255.0;
    c.pixels += a > 0;
  }
  return c;
}

// Over the pixels opaque in both images: how many, their mean colour difference (levels per
// channel), and the largest difference of their distances, in metres and relative to b's.
struct Compared {
  int both = 0;
  double mean_colour = 0.0;
  double distance_m = 0.0, distance_rel = 0.0;
};
Compared Compare(const DepthLayerImage& a, const DepthLayerImage& b) {
  Compared c;
  double diff = 0.0;
  for (size_t p = 0; p < static_cast<size_t>(b.width()) * b.height(); ++p) {
    const std::uint32_t x = a.rgba(p), y = b.rgba(p);
    if ((x >> 24) != 255 || (y >> 24) != 255) continue;
    ++c.both;
    for (int ch = 0; ch < 3; ++ch) diff += std::abs(static_cast<int>((x >> (8 * ch)) & 0xFF) - static_cast<int>((y >> (8 * ch)) & 0xFF));
    const double d = std::abs(static_cast<double>(a.distance(p)) - b.distance(p));
    c.distance_m = std::max(c.distance_m, d);
    c.distance_rel = std::max(c.distance_rel, d / b.distance(p));
  }
  c.mean_colour = diff / (3.0 * std::max(1, c.both));
  return c;
}

TEST(HeightColour, StopsAndClamping) {
  using C = std::array<std::uint8_t, 3>;
  EXPECT_EQ(HeightColour(-1.0f, 1.0f), (C{0, 0, 255}));
  EXPECT_EQ(HeightColour(-0.5f, 1.0f), (C{0, 255, 255}));
  EXPECT_EQ(HeightColour(0.0f, 1.0f), (C{0, 255, 0}));
  EXPECT_EQ(HeightColour(0.5f, 1.0f), (C{255, 255, 0}));
  EXPECT_EQ(HeightColour(1.0f, 1.0f), (C{255, 0, 0}));
  EXPECT_EQ(HeightColour(-7.0f, 1.0f), (C{0, 0, 255}));
  EXPECT_EQ(HeightColour(7.0f, 1.0f), (C{255, 0, 0}));
  EXPECT_EQ(HeightColour(1.0f, 2.0f), (C{255, 255, 0}));  // the range scales the map
  EXPECT_EQ(HeightColour(-0.25f, 1.0f), (C{0, 255, 128}));
  EXPECT_EQ(HeightColour(std::numeric_limits<float>::quiet_NaN(), 1.0f), (C{0, 255, 0}));
}

TEST(DepthLayers, SurfaceCoversTheSensorFootprintInItsColours) {
  Fixture f = FlatMesh(3000);
  DepthLayerImage image;
  DepthLayerStyle style;
  style.layers = kDepthSurface;
  DrawTop(f, style, &image);
  ASSERT_TRUE(image.drawn());
  // The footprint of the grid's vertices: (639 - 0) px * 3 m / 457 px by 638 px rows... in
  // metres, i.e. 4.19 m x 3.13 m, 1 cm pixels.
  const double fx = 457.0, z = 3.0;
  const double along_x = (638.0) * z / fx, along_y = (478.0) * z / fx;
  const Cover c = Measure(image);
  EXPECT_NEAR(c.pixels, along_x * along_y * 1e4, 0.01 * along_x * along_y * 1e4);
  // Opaque, at the distance from the view's plane (10 m) to the ground.
  const size_t centre = static_cast<size_t>(220) * 600 + 300;
  EXPECT_EQ(image.rgba(centre) >> 24, 255u);
  EXPECT_NEAR(image.distance(centre), 10.0f, 1e-4);
  // The colour is the colour image's at the sensor pixel above the point: the point under the
  // view's centre is the sensor's principal point (320, 240).
  const std::uint32_t c0 = image.rgba(centre);
  EXPECT_NEAR(static_cast<int>(c0 & 0xFF), 320 / 3, 1);
  EXPECT_NEAR(static_cast<int>((c0 >> 8) & 0xFF), 240 / 2, 1);
  EXPECT_EQ(static_cast<int>((c0 >> 16) & 0xFF), 90);
  // Outside the footprint nothing.
  EXPECT_EQ(image.rgba(5), 0u);
  EXPECT_TRUE(std::isinf(image.distance(5)));
}

TEST(DepthLayers, WireframeLinesHaveTheirWidthInPixelsAndTheHeightColour) {
  Fixture f = FlatMesh(3000);
  DepthLayerImage surface, wire;
  DepthLayerStyle style;
  style.layers = kDepthSurface;
  DrawTop(f, style, &surface);
  style.layers = kDepthWireframe;
  DrawTop(f, style, &wire);
  // Lines every wire_every vertices of step 2 pixels: 12 * 2 * 3 m / 457 px = 15.76 cm apart,
  // 1.5 px wide, in both directions: 1 - (1 - 1.5 / 15.76)^2 of the area.
  const double period_px = style.wire_every * 2 * 3.0 / 457.0 / 0.01;
  const double expected = 1.0 - std::pow(1.0 - style.wire_width_px / period_px, 2);
  const double area = Measure(surface).pixels;
  const double fraction = Measure(wire).alpha_px / area;
  RecordProperty("wire_fraction", std::to_string(fraction));
  EXPECT_NEAR(fraction, expected, 0.08 * expected);
  // Where a line is fully drawn it has the ground's colour (height 0: green), and the mesh's
  // distance; between lines nothing, so the dome shows.
  int opaque = 0;
  for (size_t p = 0; p < static_cast<size_t>(600) * 440; ++p) {
    const std::uint32_t c = wire.rgba(p);
    if ((c >> 24) == 0) {
      EXPECT_TRUE(std::isinf(wire.distance(p)));
      continue;
    }
    EXPECT_NEAR(wire.distance(p), 10.0f, 1e-3);
    if ((c >> 24) == 255) {
      ++opaque;
      EXPECT_EQ(c & 0xFFFFFF, 0x00FF00u);
    }
  }
  EXPECT_GT(opaque, 1000);
}

TEST(DepthLayers, WireframeColourFollowsHeight) {
  Fixture f = FlatMesh(2500);  // a plane 0.5 m above the ground
  DepthLayerImage wire;
  DepthLayerStyle style;
  style.layers = kDepthWireframe;
  DrawTop(f, style, &wire);
  int opaque = 0;
  for (size_t p = 0; p < static_cast<size_t>(600) * 440; ++p) {
    const std::uint32_t c = wire.rgba(p);
    if ((c >> 24) != 255) continue;
    ++opaque;
    EXPECT_EQ(c & 0xFFFFFF, 0x00FFFFu);  // +0.5 of the 1 m range: yellow (R, G = 255)
    EXPECT_NEAR(wire.distance(p), 9.5f, 1e-3);
  }
  EXPECT_GT(opaque, 500);
}

TEST(DepthLayers, PointsAreDotsOfTheirRadius) {
  Fixture f = FlatMesh(3000);
  DepthLayerImage surface, points;
  DepthLayerStyle style;
  style.layers = kDepthSurface;
  DrawTop(f, style, &surface);
  style.layers = kDepthPoints;
  style.point_every = 8;
  DrawTop(f, style, &points);
  // One dot per 8 x 8 vertices, each pi r^2 (plus the ramp's pi / 12) pixels.
  const double period_px = style.point_every * 2 * 3.0 / 457.0 / 0.01;
  const double r = style.point_radius_px;
  const double expected = M_PI * (r * r + 1.0 / 12.0) / (period_px * period_px);
  const double fraction = Measure(points).alpha_px / Measure(surface).pixels;
  RecordProperty("point_fraction", std::to_string(fraction));
  EXPECT_NEAR(fraction, expected, 0.1 * expected);
}

TEST(DepthLayers, RasterAndTraceDrawTheSamePicture) {
  Fixture f = FlatMesh(3000);
  // A wavy surface so that triangles are not coplanar: heights from the depth image.
  const RgbdSensor sensor;
  RgbdFrame frame = PlaneFrame(sensor, 3000);
  for (int y = 0; y < frame.depth_mm.rows; ++y)
    for (int x = 0; x < frame.depth_mm.cols; ++x)
      frame.depth_mm.at<std::uint16_t>(y, x) =
          static_cast<std::uint16_t>(3000 + 300 * std::sin(x * 0.03) * std::cos(y * 0.02));
  auto builder = DepthMeshBuilder::Create(sensor);
  ASSERT_TRUE(builder->Build(frame, kUpperFromSensorDown, Eigen::Isometry3d::Identity(), &f.depth.mesh).ok());
  ASSERT_TRUE(f.depth.geometry->Update(f.depth.mesh).ok());

  VirtualCamera oblique;
  oblique.projection = Projection::kPinhole;
  oblique.width = 480;
  oblique.height = 270;
  oblique.horizontal_fov_deg = 70.0;
  oblique.parent_from_view = LookAt(Eigen::Vector3d(-4.0, -3.0, 2.5), Eigen::Vector3d(0.0, 0.0, -0.2));
  for (const VirtualCamera& view : {TopView(), oblique}) {
    DepthLayerImage raster, trace;
    DepthLayerStyle style;  // surface and wireframe, on the full grid as the trace draws it
    style.shape_grid_max_px = style.colour_grid_max_px = 0.0f;
    raster.Draw(f.depth, Eigen::Isometry3f::Identity(), view, view.parent_from_view, style, DepthLayerImage::Method::kRaster);
    trace.Draw(f.depth, Eigen::Isometry3f::Identity(), view, view.parent_from_view, style, DepthLayerImage::Method::kTrace);
    const size_t n = static_cast<size_t>(view.width) * view.height;
    size_t covered = 0, differ = 0;
    double worst_distance = 0.0;
    for (size_t p = 0; p < n; ++p) {
      const std::uint32_t a = raster.rgba(p), b = trace.rgba(p);
      covered += (a >> 24) > 0;
      int d = 0;
      for (int ch = 0; ch < 4; ++ch) d = std::max(d, std::abs(static_cast<int>((a >> (8 * ch)) & 0xFF) - static_cast<int>((b >> (8 * ch)) & 0xFF)));
      // A pixel on a silhouette may see the front surface in one and the one behind in the
      // other: such pixels count as differing too.
      const bool far_apart = (a >> 24) > 0 && (b >> 24) > 0 && std::abs(raster.distance(p) - trace.distance(p)) > 1e-3f;
      differ += d > 2 || far_apart;
      if ((a >> 24) > 0 && (b >> 24) > 0 && !far_apart) {
        worst_distance = std::max(worst_distance, static_cast<double>(std::abs(raster.distance(p) - trace.distance(p))));
      }
    }
    RecordProperty(view.projection == Projection::kPinhole ? "differ_pinhole" : "differ_ortho", std::to_string(differ));
    EXPECT_GT(covered, n / 10);
    // Only pixels on a triangle's edge, where the two pick different neighbours, may differ.
    EXPECT_LT(differ, covered / 200) << "of " << covered;
    EXPECT_LT(worst_distance, 1e-3);
  }
}

TEST(DepthLayers, GridLevelFollowsTheTrianglesSizeInTheView) {
  Fixture f = FlatMesh(3000);
  const DepthMesh& mesh = f.depth.mesh;
  ASSERT_EQ(mesh.coarser.size(), 3u);
  // The full grid's step is 2 px * 3 m / 457 px = 1.31 cm on the ground, its quads' diagonal
  // 1.86 cm. Straight down through a pinhole of focal 554 px from height h that is 10.3 / h
  // px; the coarsest grid whose diagonal stays within the limit (mostly 3 px here) is picked.
  auto pinhole_level = [&](double h, float max_px) {
    VirtualCamera view;
    view.width = 640;
    view.height = 480;
    view.horizontal_fov_deg = 60.0;
    view.parent_from_view = LookAt(Eigen::Vector3d(0.0, 0.0, h), Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitX());
    return DepthGridLevel(mesh, view, view.parent_from_view.inverse().cast<float>(), max_px);
  };
  EXPECT_EQ(pinhole_level(2.0, 3.0f), 0);   // 5.1 px
  EXPECT_EQ(pinhole_level(4.0, 3.0f), 0);   // 2.6 px, every 2nd vertex 5.1
  EXPECT_EQ(pinhole_level(8.0, 3.0f), 1);   // 2.6 px every 2nd
  EXPECT_EQ(pinhole_level(16.0, 3.0f), 2);  // 2.6 px every 4th
  EXPECT_EQ(pinhole_level(32.0, 3.0f), 3);
  EXPECT_EQ(pinhole_level(90.0, 3.0f), 3);  // there is no coarser grid
  EXPECT_EQ(pinhole_level(8.0, 6.0f), 2);
  EXPECT_EQ(pinhole_level(90.0, 0.0f), 0);  // 0: always the full grid
  // Orthographic: 1.86 cm / mpp.
  VirtualCamera top = TopView();
  auto ortho_level = [&](double mpp) {
    top.metres_per_pixel = mpp;
    return DepthGridLevel(mesh, top, top.parent_from_view.inverse().cast<float>(), 3.0f);
  };
  EXPECT_EQ(ortho_level(0.01), 0);
  EXPECT_EQ(ortho_level(0.02), 1);
  EXPECT_EQ(ortho_level(0.04), 2);
  // A mesh wholly outside the view: nothing to judge by, the full grid.
  top.metres_per_pixel = 0.04;
  top.parent_from_view = LookAt(Eigen::Vector3d(50.0, 0.0, 10.0), Eigen::Vector3d(50.0, 0.0, 0.0), Eigen::Vector3d::UnitX());
  EXPECT_EQ(DepthGridLevel(mesh, top, top.parent_from_view.inverse().cast<float>(), 3.0f), 0);
}

TEST(DepthLayers, AFarViewDrawsACoarserGridOfTheSamePicture) {
  Fixture f = FlatMesh(3000);
  VirtualCamera oblique;
  oblique.projection = Projection::kPinhole;
  oblique.width = 480;
  oblique.height = 270;
  oblique.horizontal_fov_deg = 70.0;
  oblique.parent_from_view = LookAt(Eigen::Vector3d(-5.0, -4.0, 3.0), Eigen::Vector3d(0.0, 0.0, 0.0));
  for (const unsigned layers : {unsigned{kDepthSurface}, unsigned{kDepthWireframe}}) {
    SCOPED_TRACE(layers == kDepthSurface ? "surface" : "wireframe");
    DepthLayerStyle style;
    style.layers = layers;
    DepthLayerImage coarse, full;
    coarse.Draw(f.depth, Eigen::Isometry3f::Identity(), oblique, oblique.parent_from_view, style,
                DepthLayerImage::Method::kRaster);
    style.shape_grid_max_px = style.colour_grid_max_px = 0.0f;
    full.Draw(f.depth, Eigen::Isometry3f::Identity(), oblique, oblique.parent_from_view, style,
              DepthLayerImage::Method::kRaster);
    // Every 8th vertex for the triangles, every 4th for the colours, from this far.
    EXPECT_EQ(coarse.level(), 3);
    EXPECT_EQ(coarse.colour_level(), 2);
    EXPECT_EQ(full.level(), 0);
    const Cover a = Measure(coarse), b = Measure(full);
    RecordProperty(layers == kDepthSurface ? "surface_alpha_full" : "wire_alpha_full", std::to_string(b.alpha_px));
    RecordProperty(layers == kDepthSurface ? "surface_alpha_coarse" : "wire_alpha_coarse", std::to_string(a.alpha_px));
    // The same footprint, and for the wireframe the same lines: grid lines counted in the
    // full grid's vertices, every 12 of them, whichever grid draws them.
    EXPECT_NEAR(a.alpha_px, b.alpha_px, 0.03 * b.alpha_px);
    if (layers != kDepthSurface) continue;
    // The same colours where both draw: the colour image is smooth here, so what a coarser
    // grid filters away is below a level.
    const Compared c = Compare(coarse, full);
    ASSERT_GT(c.both, 5000);
    EXPECT_LT(c.distance_m, 0.01);
    RecordProperty("mean_colour_difference", std::to_string(c.mean_colour));
    EXPECT_LT(c.mean_colour, 1.0);
  }
}

// Looking down at 40 degrees from 3 m behind the mesh's middle: the near blocks' triangles
// are several pixels wide, the far ones' slivers, and the mesh runs past the view's sides
// (a seventh of its blocks lie wholly outside).
VirtualCamera SlantedView() {
  VirtualCamera view;
  view.projection = Projection::kPinhole;
  view.width = 640;
  view.height = 360;
  view.horizontal_fov_deg = 60.0;
  view.parent_from_view = LookAt(Eigen::Vector3d(-3.0, 0.0, 2.5), Eigen::Vector3d(0.5, 0.0, 0.0));
  return view;
}

// Pixels inside `full`'s picture (the surface opaque over a 9 x 9 neighbourhood: away from the
// mesh's outline, where a coarser grid's straight edges cut the curve of the full one's) that
// `blocks` leaves uncovered, and how many are inside.
std::pair<int, int> Cracks(const DepthLayerImage& blocks, const DepthLayerImage& full) {
  cv::Mat inside(full.height(), full.width(), CV_8U), covered(full.height(), full.width(), CV_8U);
  for (int y = 0; y < full.height(); ++y) {
    for (int x = 0; x < full.width(); ++x) {
      const size_t p = static_cast<size_t>(y) * full.width() + x;
      inside.at<std::uint8_t>(y, x) = (full.rgba(p) >> 24) == 255 ? 255 : 0;
      covered.at<std::uint8_t>(y, x) = (blocks.rgba(p) >> 24) == 255 ? 255 : 0;
    }
  }
  cv::erode(inside, inside, cv::Mat::ones(9, 9, CV_8U));
  cv::Mat cracks;
  cv::bitwise_and(inside, ~covered, cracks);
  return {cv::countNonZero(cracks), cv::countNonZero(inside)};
}

TEST(DepthLayers, ASlantedViewDrawsEachBlockOnItsOwnGridWithoutCracks) {
  const VirtualCamera view = SlantedView();
  DepthLayerStyle style;
  style.layers = kDepthSurface;
  DepthLayerStyle full_grid = style;
  full_grid.shape_grid_max_px = full_grid.colour_grid_max_px = 0.0f;
  auto draw = [&](const Fixture& f, const DepthLayerStyle& s, DepthLayerImage* image) {
    image->Draw(f.depth, Eigen::Isometry3f::Identity(), view, view.parent_from_view, s, DepthLayerImage::Method::kRaster);
    ASSERT_TRUE(image->drawn());
  };
  {
    SCOPED_TRACE("flat");
    Fixture f = FlatMesh(3000);
    DepthLayerImage blocks, full;
    draw(f, style, &blocks);
    draw(f, full_grid, &full);
    EXPECT_EQ(blocks.finest_level(), 0);
    EXPECT_EQ(blocks.level(), 2);
    EXPECT_EQ(full.level(), 0);
    const auto [cracks, inside] = Cracks(blocks, full);
    EXPECT_GT(inside, view.width * view.height / 4);
    EXPECT_EQ(cracks, 0) << "of " << inside;
    // The same colours and distances where both draw.
    const Compared c = Compare(blocks, full);
    EXPECT_GT(c.both, inside);
    EXPECT_LT(c.distance_rel, 0.01);
    RecordProperty("mean_colour_difference", std::to_string(c.mean_colour));
    EXPECT_LT(c.mean_colour, 1.0);
  }
  {
    // Waves 40 depth pixels long and 0.1 m high: between two vertices of a coarser grid the
    // finer one bends away from the coarser one's straight edge by centimetres, so where a
    // fine block meets a coarse one the two edges part. The coarser neighbour's strip over the
    // seam must close that.
    SCOPED_TRACE("waves");
    const RgbdSensor sensor;
    RgbdFrame frame = PlaneFrame(sensor, 3000);
    for (int y = 0; y < frame.depth_mm.rows; ++y) {
      for (int x = 0; x < frame.depth_mm.cols; ++x) {
        frame.depth_mm.at<std::uint16_t>(y, x) =
            static_cast<std::uint16_t>(3000.0 + 100.0 * std::sin(2.0 * M_PI * x / 40.0) * std::cos(2.0 * M_PI * y / 40.0));
      }
    }
    Fixture f = FlatMesh(3000);
    auto builder = DepthMeshBuilder::Create(sensor);
    ASSERT_TRUE(builder->Build(frame, kUpperFromSensorDown, Eigen::Isometry3d::Identity(), &f.depth.mesh).ok());
    DepthLayerImage blocks, full;
    draw(f, style, &blocks);
    draw(f, full_grid, &full);
    EXPECT_EQ(blocks.finest_level(), 0);
    EXPECT_EQ(blocks.level(), 2);
    const auto [cracks, inside] = Cracks(blocks, full);
    EXPECT_GT(inside, view.width * view.height / 4);
    EXPECT_EQ(cracks, 0) << "of " << inside;
  }
}

TEST(DepthLayers, CoarseTrianglesKeepTheColourGridsDetail) {
  // Stripes 4 depth pixels wide (2 grid vertices at step 2), 1.3 px apart in the top view: a
  // detail the full grid's colours hold and every 4th vertex's would average away.
  Fixture f = FlatMesh(3000);
  const RgbdSensor sensor;
  RgbdFrame frame = PlaneFrame(sensor, 3000);
  for (int y = 0; y < frame.rgb.rows; ++y)
    for (int x = 0; x < frame.rgb.cols; ++x) frame.rgb.at<cv::Vec3b>(y, x) = (x / 4) % 2 ? cv::Vec3b(220, 180, 40) : cv::Vec3b(30, 60, 90);
  auto builder = DepthMeshBuilder::Create(sensor);
  ASSERT_TRUE(builder->Build(frame, kUpperFromSensorDown, Eigen::Isometry3d::Identity(), &f.depth.mesh).ok());
  DepthLayerStyle style;
  style.layers = kDepthSurface;
  auto draw = [&](float shape_px, float colour_px, DepthLayerImage* image) {
    style.shape_grid_max_px = shape_px;
    style.colour_grid_max_px = colour_px;
    DrawTop(f, style, image);
  };
  DepthLayerImage full, coarse, blended;
  draw(0.0f, 0.0f, &full);
  draw(DepthLayerStyle().shape_grid_max_px, DepthLayerStyle().colour_grid_max_px, &coarse);
  draw(8.0f, 8.0f, &blended);  // the coarse triangles' own corners
  EXPECT_EQ(coarse.level(), 2);
  EXPECT_EQ(coarse.colour_level(), 0);
  EXPECT_EQ(blended.level(), 2);
  EXPECT_EQ(blended.colour_level(), 2);
  auto mean_difference = [&](const DepthLayerImage& image) {
    const Compared c = Compare(image, full);
    EXPECT_GT(c.both, 100000);
    return c.mean_colour;
  };
  const double kept = mean_difference(coarse), lost = mean_difference(blended);
  RecordProperty("mean_difference_colour_grid", std::to_string(kept));
  RecordProperty("mean_difference_corners", std::to_string(lost));
  // Measured 0.01 and 44.9 levels: the stripes run along the grid's rows, where bilinear
  // and barycentric interpolation of the full grid's colours agree.
  EXPECT_LT(kept, 1.0);
  EXPECT_GT(lost, 10.0);
}

TEST(DepthLayers, MeshPlacedByUpperFromMesh) {
  // A mesh kept from an earlier frame is drawn where the machine has turned it to.
  Fixture f = FlatMesh(3000);
  DepthLayerImage image;
  DepthLayerStyle style;
  style.layers = kDepthSurface;
  const Eigen::Isometry3f shift(Eigen::Translation3f(0.5f, 0.0f, 0.0f));
  image.Draw(f.depth, shift, TopView(), TopView().parent_from_view, style, DepthLayerImage::Method::kRaster);
  DepthLayerImage unshifted;
  DrawTop(f, style, &unshifted);
  // The top view has the upper frame's x up in the image: 0.5 m is 50 rows.
  for (int y = 100; y < 300; y += 17) {
    for (int x = 100; x < 500; x += 23) {
      const std::uint32_t a = image.rgba(static_cast<size_t>(y - 50) * 600 + x);
      const std::uint32_t b = unshifted.rgba(static_cast<size_t>(y) * 600 + x);
      ASSERT_EQ(a >> 24, 255u);
      for (int ch = 0; ch < 3; ++ch) {
        EXPECT_NEAR(static_cast<int>((a >> (8 * ch)) & 0xFF), static_cast<int>((b >> (8 * ch)) & 0xFF), 1) << x << "," << y;
      }
    }
  }
}

TEST(DepthLayers, ANewFrameInTheSameBuffersIsDrawnAgain) {
  // The updater reuses its pooled frames: the same object with a new capture time is a new
  // mesh, while the same object, time, view and style is the picture already drawn.
  Fixture f = FlatMesh(3000);
  DepthLayerImage image;
  DepthLayerStyle style;
  style.layers = kDepthSurface;
  const size_t centre = static_cast<size_t>(220) * 600 + 300;
  DrawTop(f, style, &image);
  EXPECT_NEAR(image.distance(centre), 10.0f, 1e-3);
  const RgbdSensor sensor;
  RgbdFrame higher = PlaneFrame(sensor, 2000);
  higher.capture_us = 2000;
  auto builder = DepthMeshBuilder::Create(sensor);
  ASSERT_TRUE(builder->Build(higher, kUpperFromSensorDown, Eigen::Isometry3d::Identity(), &f.depth.mesh).ok());
  ASSERT_TRUE(f.depth.geometry->Update(f.depth.mesh).ok());
  DrawTop(f, style, &image);
  EXPECT_NEAR(image.distance(centre), 9.0f, 1e-3);
  // The nearer mesh's footprint is smaller: the redraw clears what the larger one left around
  // it, as if drawn into a new image.
  DepthLayerImage fresh;
  DrawTop(f, style, &fresh);
  int left_over = 0;
  for (size_t p = 0; p < static_cast<size_t>(image.width()) * image.height(); ++p) {
    left_over += image.rgba(p) != fresh.rgba(p) || image.distance(p) != fresh.distance(p);
  }
  EXPECT_EQ(left_over, 0);
  // A different style redraws too: lines cover a fraction of what the surface does.
  const double surface_px = Measure(image).alpha_px;
  style.layers = kDepthWireframe;
  DrawTop(f, style, &image);
  EXPECT_LT(Measure(image).alpha_px, 0.4 * surface_px);
}

TEST(DepthLayers, NoLayersDrawsNothing) {
  Fixture f = FlatMesh(3000);
  DepthLayerImage image;
  DepthLayerStyle style;
  style.layers = 0;
  DrawTop(f, style, &image);
  EXPECT_FALSE(image.drawn());
  EXPECT_EQ(Measure(image).pixels, 0);
}

TEST(DepthLayers, CompositeIsPremultipliedOver) {
  std::uint8_t behind[3] = {200, 100, 0};
  CompositeDepthLayer(0u, behind);  // nothing over it
  EXPECT_EQ(behind[0], 200);
  // Half-covered green (premultiplied: 0, 128, 0) over it.
  CompositeDepthLayer((128u << 24) | (128u << 8), behind);
  EXPECT_NEAR(behind[0], 100, 1);
  EXPECT_NEAR(behind[1], 128 + 50, 1);
  EXPECT_EQ(behind[2], 0);
  // Opaque replaces it.
  CompositeDepthLayer((255u << 24) | (30u << 16) | (20u << 8) | 10u, behind);
  EXPECT_EQ(behind[0], 10);
  EXPECT_EQ(behind[1], 20);
  EXPECT_EQ(behind[2], 30);
}

TEST(HeightLegend, DrawsTheColourMapBottomLeft) {
  cv::Mat rgb(480, 640, CV_8UC3, cv::Scalar(255, 255, 255));
  DrawHeightLegend(1.0f, &rgb);
  // Somewhere in the lower left there is the red top, green middle and blue bottom of the bar.
  auto find = [&](cv::Vec3b colour) {
    for (int y = rgb.rows / 2; y < rgb.rows; ++y)
      for (int x = 0; x < 60; ++x)
        if (rgb.at<cv::Vec3b>(y, x) == colour) return true;
    return false;
  };
  EXPECT_TRUE(find({255, 0, 0}));
  EXPECT_TRUE(find({0, 255, 0}));
  EXPECT_TRUE(find({0, 0, 255}));
  // The top right stays as it was.
  EXPECT_EQ(rgb.at<cv::Vec3b>(10, 630), cv::Vec3b(255, 255, 255));
  cv::Mat tiny(40, 40, CV_8UC3, cv::Scalar(1, 2, 3));
  const cv::Mat before = tiny.clone();
  DrawHeightLegend(1.0f, &tiny);  // no room: left alone
  EXPECT_EQ(cv::norm(tiny, before, cv::NORM_INF), 0.0);
}

class MeshExport : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("excaview_mesh_export_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

TEST_F(MeshExport, PlyAndGlbReadBackInTheBaseFrame) {
  Fixture f = FlatMesh(3000);
  // Holes: a block without returns; their vertices must not be written.
  const RgbdSensor sensor;
  RgbdFrame frame = PlaneFrame(sensor, 3000);
  frame.depth_mm(cv::Rect(100, 100, 200, 100)).setTo(0);
  auto builder = DepthMeshBuilder::Create(sensor);
  // Swung by 90 degrees: the base frame is the upper frame turned.
  const Eigen::Isometry3d base_from_upper(Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ()));
  ASSERT_TRUE(builder->Build(frame, kUpperFromSensorDown, base_from_upper, &f.depth.mesh).ok());
  std::vector<Eigen::Vector3f> in_base;
  f.depth.mesh.PositionsInBase(&in_base);
  Eigen::AlignedBox3f expected_box;
  std::vector<bool> used(f.depth.mesh.vertex_count(), false);
  for (std::uint32_t k : f.depth.mesh.indices) used[k] = true;
  size_t used_count = 0;
  for (size_t k = 0; k < used.size(); ++k) {
    if (!used[k]) continue;
    ++used_count;
    expected_box.extend(in_base[k]);
  }
  for (const char* name : {"mesh.ply", "mesh.glb", "MESH.GLTF", "mesh.obj"}) {
    SCOPED_TRACE(name);
    const fs::path path = dir_ / name;
    ASSERT_TRUE(ExportDepthMesh(f.depth.mesh, path).ok());
    EXPECT_FALSE(fs::exists(path.string() + ".partial"));
    Assimp::Importer importer;
    const aiScene* scene = importer.ReadFile(path.string(), 0);
    ASSERT_NE(scene, nullptr) << importer.GetErrorString();
    ASSERT_EQ(scene->mNumMeshes, 1u);
    const aiMesh* m = scene->mMeshes[0];
    EXPECT_EQ(m->mNumFaces, f.depth.mesh.triangle_count());
    // OBJ readers merge nothing either, but count positions per face corner as they come.
    if (std::string(name) != "mesh.obj") {
      EXPECT_EQ(m->mNumVertices, used_count);
      ASSERT_TRUE(m->HasVertexColors(0));
    }
    Eigen::AlignedBox3f box;
    for (unsigned i = 0; i < m->mNumVertices; ++i) box.extend(Eigen::Vector3f(m->mVertices[i].x, m->mVertices[i].y, m->mVertices[i].z));
    EXPECT_LT((box.min() - expected_box.min()).norm(), 1e-4) << box.min().transpose() << " / " << box.max().transpose()
                                                              << " vs " << expected_box.min().transpose() << " / "
                                                              << expected_box.max().transpose();
    EXPECT_LT((box.max() - expected_box.max()).norm(), 1e-4);
  }
  // The footprint's long side (the sensor's image x) lies along the upper frame's y and, swung
  // by 90 degrees, along base x: the export is in base, not upper.
  Eigen::AlignedBox3f upper_box;
  for (size_t k = 0; k < used.size(); ++k)
    if (used[k]) upper_box.extend(f.depth.mesh.positions_in_upper[k]);
  EXPECT_GT(upper_box.sizes().y(), upper_box.sizes().x() + 0.5f);
  EXPECT_GT(expected_box.sizes().x(), expected_box.sizes().y() + 0.5f);
}

TEST_F(MeshExport, BadRequestsAreClearErrors) {
  Fixture f = FlatMesh(3000);
  auto s = ExportDepthMesh(f.depth.mesh, dir_ / "mesh.stl");
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find(".ply"), std::string::npos) << s.message();
  s = ExportDepthMesh(f.depth.mesh, dir_ / "no_such_dir" / "mesh.ply");
  EXPECT_FALSE(s.ok());
  EXPECT_NE(s.message().find("no_such_dir"), std::string::npos) << s.message();
  EXPECT_FALSE(fs::exists(dir_ / "no_such_dir"));
  DepthMesh empty;
  EXPECT_EQ(ExportDepthMesh(empty, dir_ / "empty.ply").code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_FALSE(fs::exists(dir_ / "empty.ply"));
}

TEST_F(MeshExport, RgbdFilesReadBackWithClearErrors) {
  const RgbdSensor sensor;
  const RgbdFrame frame = PlaneFrame(sensor, 2345);
  ASSERT_TRUE(cv::imwrite((dir_ / "depth.png").string(), frame.depth_mm));
  auto read = ReadRgbdFiles(sensor, dir_ / "depth.png", "");
  ASSERT_TRUE(read.ok()) << read.status();
  EXPECT_EQ(read->depth_mm.at<std::uint16_t>(10, 10), 2345);
  EXPECT_EQ(read->rgb.at<cv::Vec3b>(10, 10), cv::Vec3b(128, 128, 128));
  EXPECT_EQ(ReadRgbdFiles(sensor, dir_ / "missing.png", "").status().code(), absl::StatusCode::kNotFound);
  cv::Mat eight_bit(480, 640, CV_8UC1, cv::Scalar(3));
  ASSERT_TRUE(cv::imwrite((dir_ / "eight.png").string(), eight_bit));
  auto bad = ReadRgbdFiles(sensor, dir_ / "eight.png", "");
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(bad.status().message().find("16-bit"), std::string::npos) << bad.status();
  cv::Mat small(100, 100, CV_16UC1, cv::Scalar(1000));
  ASSERT_TRUE(cv::imwrite((dir_ / "small.png").string(), small));
  auto wrong = ReadRgbdFiles(sensor, dir_ / "small.png", "");
  EXPECT_EQ(wrong.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(wrong.status().message().find("small.png"), std::string::npos) << wrong.status();
}

}  // namespace
}  // namespace excaview::scene
