// The depth mesh on synthetic depth images with known answers: Eq. 12-13, grid topology,
// discontinuities, holes, decimation, bad frames, and the two Embree update modes.
#include "scene/depth_mesh.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "scene/virtual_camera.h"

namespace excaview::scene {
namespace {

RgbdSensor SmallSensor(int step = 1) {
  RgbdSensor sensor;
  sensor.intrinsics = {60.0, 62.0, 32.3, 23.7, 64, 48};
  sensor.mesh.step = step;
  return sensor;
}

// A frame with every pixel at `depth_mm` and a colour that encodes the pixel (r = x, g = y).
RgbdFrame PlaneFrame(const RgbdSensor& sensor, std::uint16_t depth_mm) {
  RgbdFrame frame;
  frame.depth_mm = cv::Mat(sensor.intrinsics.height, sensor.intrinsics.width, CV_16UC1, cv::Scalar(depth_mm));
  frame.rgb.create(sensor.intrinsics.height, sensor.intrinsics.width, CV_8UC3);
  for (int y = 0; y < frame.rgb.rows; ++y)
    for (int x = 0; x < frame.rgb.cols; ++x) frame.rgb.at<cv::Vec3b>(y, x) = cv::Vec3b(x, y, 7);
  frame.capture_us = 1000;
  return frame;
}

// The sensor 3 m above the ground looking straight down: a plane at depth 3 m is the ground.
const Eigen::Isometry3d kUpperFromSensorDown =
    LookAt(Eigen::Vector3d(1.0, 2.0, 3.0), Eigen::Vector3d(1.0, 2.0, 0.0), Eigen::Vector3d::UnitX());

TEST(DepthPoints, Eq12And13RoundTripOverTheImage) {
  const calib::PinholeModel k = SmallSensor().intrinsics;
  double worst_pixel = 0.0, worst_point = 0.0;
  for (double v = 0.0; v <= k.height; v += 0.37) {
    for (double u = 0.0; u <= k.width; u += 0.41) {
      for (double z : {0.3, 1.7, 9.9}) {
        const Eigen::Vector3d p = SensorFromPixelDepth(k, {u, v}, z);
        EXPECT_DOUBLE_EQ(p.z(), z);
        Eigen::Vector2d pixel;
        double depth = 0.0;
        ASSERT_TRUE(PixelDepthFromSensor(k, p, &pixel, &depth));
        worst_pixel = std::max(worst_pixel, (pixel - Eigen::Vector2d(u, v)).norm());
        worst_point = std::max(worst_point, (SensorFromPixelDepth(k, pixel, depth) - p).norm());
      }
    }
  }
  EXPECT_LT(worst_pixel, 1e-9);
  EXPECT_LT(worst_point, 1e-9);
  // Point -> pixel -> point for random points in front of the sensor (fixed seed).
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> xy(-3.0, 3.0), zs(0.2, 10.0);
  for (int i = 0; i < 1000; ++i) {
    const Eigen::Vector3d p(xy(rng), xy(rng), zs(rng));
    Eigen::Vector2d pixel;
    double depth = 0.0;
    ASSERT_TRUE(PixelDepthFromSensor(k, p, &pixel, &depth));
    EXPECT_LT((SensorFromPixelDepth(k, pixel, depth) - p).norm(), 1e-9);
  }
  // The principal point looks along the axis; Eq. 13 scales x by (u - cx) / fx.
  EXPECT_LT((SensorFromPixelDepth(k, {k.cx, k.cy}, 2.0) - Eigen::Vector3d(0, 0, 2)).norm(), 1e-12);
  EXPECT_NEAR(SensorFromPixelDepth(k, {k.cx + k.fx, k.cy}, 2.0).x(), 2.0, 1e-12);
  EXPECT_NEAR(SensorFromPixelDepth(k, {k.cx, k.cy - k.fy}, 2.0).y(), -2.0, 1e-12);
  Eigen::Vector2d pixel;
  double depth;
  EXPECT_FALSE(PixelDepthFromSensor(k, Eigen::Vector3d(0, 0, -1), &pixel, &depth));
}

TEST(DepthMesh, PlaneGivesTheFullGridAtGroundHeight) {
  const RgbdSensor sensor = SmallSensor();
  auto builder = DepthMeshBuilder::Create(sensor);
  ASSERT_TRUE(builder.ok()) << builder.status();
  DepthMesh mesh;
  ASSERT_TRUE(builder->Build(PlaneFrame(sensor, 3000), kUpperFromSensorDown, Eigen::Isometry3d::Identity(), &mesh).ok());
  EXPECT_EQ(mesh.cols, 64);
  EXPECT_EQ(mesh.rows, 48);
  EXPECT_EQ(mesh.valid_vertex_count(), 64u * 48u);
  EXPECT_EQ(mesh.triangle_count(), 2u * 63 * 47);
  EXPECT_EQ(mesh.triangle_count(), mesh.max_triangle_count());
  for (size_t k = 0; k < mesh.vertex_count(); ++k) {
    ASSERT_NEAR(mesh.height_m[k], 0.0f, 1e-5f) << k;
    ASSERT_FLOAT_EQ(mesh.positions_in_upper[k].z(), mesh.height_m[k]);
  }
  // Vertex (i, j) is pixel (i, j): its point is Eq. 13 at the pixel centre, and its colour the
  // pixel's.
  const int i = 50, j = 9;
  const size_t v = static_cast<size_t>(j) * mesh.cols + i;
  const Eigen::Vector3d expected = kUpperFromSensorDown * SensorFromPixelDepth(sensor.intrinsics, {i + 0.5, j + 0.5}, 3.0);
  EXPECT_LT((mesh.positions_in_upper[v].cast<double>() - expected).norm(), 1e-5);
  EXPECT_EQ(mesh.rgb[v][0], i);
  EXPECT_EQ(mesh.rgb[v][1], j);
  // Triangles face the sensor: (v1 - v0) x (v2 - v0) points up, towards the sensor above.
  for (size_t t = 0; t < mesh.triangle_count(); t += 97) {
    const Eigen::Vector3f& a = mesh.positions_in_upper[mesh.indices[3 * t]];
    const Eigen::Vector3f n = (mesh.positions_in_upper[mesh.indices[3 * t + 1]] - a)
                                  .cross(mesh.positions_in_upper[mesh.indices[3 * t + 2]] - a);
    EXPECT_GT(n.z(), 0.0f) << t;
  }
}

TEST(DepthMesh, NoTriangleAcrossADepthStep) {
  const RgbdSensor sensor = SmallSensor();
  auto builder = DepthMeshBuilder::Create(sensor);
  ASSERT_TRUE(builder.ok());
  RgbdFrame frame = PlaneFrame(sensor, 2000);
  frame.depth_mm.colRange(40, 64).setTo(2500);  // a 0.5 m step between columns 39 and 40
  DepthMesh mesh;
  ASSERT_TRUE(builder->Build(frame, Eigen::Isometry3d::Identity(), Eigen::Isometry3d::Identity(), &mesh).ok());
  // Exactly the column of quads between grid columns 39 and 40 goes.
  EXPECT_EQ(mesh.triangle_count(), 2u * 63 * 47 - 2u * 47);
  for (size_t t = 0; t < mesh.triangle_count(); ++t) {
    float lo = 1e9f, hi = -1e9f;
    for (int c = 0; c < 3; ++c) {
      lo = std::min(lo, mesh.depth_m[mesh.indices[3 * t + c]]);
      hi = std::max(hi, mesh.depth_m[mesh.indices[3 * t + c]]);
    }
    ASSERT_LT(hi - lo, 0.01f) << "triangle " << t << " bridges the step";
  }
  // A small jump within the rule's tolerance (0.05 m + 1 % per pixel of 2 m) stays joined.
  frame.depth_mm.colRange(40, 64).setTo(2060);
  ASSERT_TRUE(builder->Build(frame, Eigen::Isometry3d::Identity(), Eigen::Isometry3d::Identity(), &mesh).ok());
  EXPECT_EQ(mesh.triangle_count(), 2u * 63 * 47);
  // The relative part scales with range: a 0.13 m jump splits the mesh at 2 m (limit 0.07 m)
  // but not at 9 m (limit 0.14 m), where 0.16 m does.
  frame.depth_mm.colRange(40, 64).setTo(2130);
  ASSERT_TRUE(builder->Build(frame, Eigen::Isometry3d::Identity(), Eigen::Isometry3d::Identity(), &mesh).ok());
  EXPECT_EQ(mesh.triangle_count(), 2u * 63 * 47 - 2u * 47);
  frame.depth_mm.setTo(9000);
  frame.depth_mm.colRange(40, 64).setTo(9130);
  ASSERT_TRUE(builder->Build(frame, Eigen::Isometry3d::Identity(), Eigen::Isometry3d::Identity(), &mesh).ok());
  EXPECT_EQ(mesh.triangle_count(), 2u * 63 * 47);
  frame.depth_mm.colRange(40, 64).setTo(9160);
  ASSERT_TRUE(builder->Build(frame, Eigen::Isometry3d::Identity(), Eigen::Isometry3d::Identity(), &mesh).ok());
  EXPECT_EQ(mesh.triangle_count(), 2u * 63 * 47 - 2u * 47);
}

TEST(DepthMesh, MissingReturnsMakeHoles) {
  const RgbdSensor sensor = SmallSensor(2);
  auto builder = DepthMeshBuilder::Create(sensor);
  ASSERT_TRUE(builder.ok());
  RgbdFrame frame = PlaneFrame(sensor, 2000);
  DepthMesh mesh;
  ASSERT_TRUE(builder->Build(frame, Eigen::Isometry3d::Identity(), Eigen::Isometry3d::Identity(), &mesh).ok());
  const size_t full = mesh.triangle_count();
  ASSERT_EQ(full, 2u * 31 * 23);
  // An interior grid vertex without a return takes its six triangles with it.
  frame.depth_mm.at<std::uint16_t>(10, 20) = 0;
  ASSERT_TRUE(builder->Build(frame, Eigen::Isometry3d::Identity(), Eigen::Isometry3d::Identity(), &mesh).ok());
  EXPECT_EQ(mesh.triangle_count(), full - 6);
  const size_t hole = 5 * mesh.cols + 10;
  EXPECT_EQ(mesh.valid[hole], 0);
  for (std::uint32_t index : mesh.indices) ASSERT_NE(index, hole);
  EXPECT_TRUE(mesh.positions_in_upper[hole].allFinite());
  // The top-left corner lies on its quad's diagonal, so both of that quad's triangles go; a
  // pixel between grid vertices is not sampled at all.
  frame.depth_mm.at<std::uint16_t>(0, 0) = 0;
  frame.depth_mm.at<std::uint16_t>(11, 21) = 0;
  ASSERT_TRUE(builder->Build(frame, Eigen::Isometry3d::Identity(), Eigen::Isometry3d::Identity(), &mesh).ok());
  EXPECT_EQ(mesh.triangle_count(), full - 6 - 2);
  // Returns outside the sensor's range are no returns.
  frame = PlaneFrame(sensor, 2000);
  frame.depth_mm.row(0).setTo(200);     // nearer than 0.3 m
  frame.depth_mm.row(46).setTo(12000);  // farther than 10 m (row 46 = grid row 23, the last)
  ASSERT_TRUE(builder->Build(frame, Eigen::Isometry3d::Identity(), Eigen::Isometry3d::Identity(), &mesh).ok());
  EXPECT_EQ(mesh.triangle_count(), 2u * 31 * 21);
}

TEST(DepthMesh, DecimationSamplesEveryStepPixels) {
  for (int step : {1, 2, 3, 4, 8}) {
    const RgbdSensor sensor = SmallSensor(step);
    auto builder = DepthMeshBuilder::Create(sensor);
    ASSERT_TRUE(builder.ok());
    RgbdFrame frame = PlaneFrame(sensor, 2000);
    // Depth varies per pixel so a vertex shows which pixel it read.
    for (int y = 0; y < 48; ++y)
      for (int x = 0; x < 64; ++x) frame.depth_mm.at<std::uint16_t>(y, x) = static_cast<std::uint16_t>(2000 + x + 3 * y);
    DepthMesh mesh;
    ASSERT_TRUE(builder->Build(frame, Eigen::Isometry3d::Identity(), Eigen::Isometry3d::Identity(), &mesh).ok());
    const int cols = (64 - 1) / step + 1, rows = (48 - 1) / step + 1;
    EXPECT_EQ(mesh.cols, cols);
    EXPECT_EQ(mesh.rows, rows);
    EXPECT_EQ(mesh.triangle_count(), 2u * (cols - 1) * (rows - 1)) << "step " << step;
    for (int j = 0; j < rows; ++j) {
      for (int i = 0; i < cols; ++i) {
        const size_t v = static_cast<size_t>(j) * cols + i;
        const int x = i * step, y = j * step;
        ASSERT_NEAR(mesh.depth_m[v], (2000 + x + 3 * y) * 1e-3f, 1e-6f);
        const Eigen::Vector3d expected = SensorFromPixelDepth(sensor.intrinsics, {x + 0.5, y + 0.5}, mesh.depth_m[v]);
        ASSERT_LT((mesh.positions_in_upper[v].cast<double>() - expected).norm(), 1e-5);
        ASSERT_EQ(mesh.rgb[v][0], x);
      }
    }
  }
}

TEST(DepthMesh, CoarserGridsTakeEveryOtherVertexByTheSameRules) {
  const RgbdSensor sensor = SmallSensor();  // 64 x 48 vertices
  auto builder = DepthMeshBuilder::Create(sensor);
  ASSERT_TRUE(builder.ok());
  RgbdFrame frame = PlaneFrame(sensor, 2000);
  DepthMesh mesh;
  ASSERT_TRUE(builder->Build(frame, kUpperFromSensorDown, Eigen::Isometry3d::Identity(), &mesh).ok());
  ASSERT_EQ(mesh.coarser.size(), 3u);
  // Every 2nd vertex of the one before, and its last: columns 0, 2, ..., 62, 63 of the full
  // grid, then 0, 4, ..., 60, 63, then 0, 8, ..., 56, 63.
  const int dims[3][2] = {{33, 25}, {17, 13}, {9, 7}};
  for (size_t l = 0; l < 3; ++l) {
    const DepthMeshLevel& g = mesh.coarser[l];
    SCOPED_TRACE(l + 1);
    EXPECT_EQ(g.stride, 2 << l);
    ASSERT_EQ(g.cols, dims[l][0]);
    ASSERT_EQ(g.rows, dims[l][1]);
    EXPECT_EQ(g.triangle_count(), 2u * (g.cols - 1) * (g.rows - 1));
    for (int j = 0; j < g.rows; ++j) {
      for (int i = 0; i < g.cols; ++i) {
        const size_t k = static_cast<size_t>(j) * g.cols + i;
        const size_t full = static_cast<size_t>(std::min(j * g.stride, 47)) * mesh.cols + std::min(i * g.stride, 63);
        ASSERT_EQ(g.full_vertex[k], full);
        ASSERT_EQ(g.positions_in_upper[k], mesh.positions_in_upper[full]);
        ASSERT_EQ(g.height_m[k], mesh.height_m[full]);
        ASSERT_EQ(g.valid[k], 1);
      }
    }
    // Wound as the full grid: towards the sensor above.
    const Eigen::Vector3f& a = g.positions_in_upper[g.indices[0]];
    EXPECT_GT((g.positions_in_upper[g.indices[1]] - a).cross(g.positions_in_upper[g.indices[2]] - a).z(), 0.0f);
  }
  const size_t full_grid[3] = {2u * 32 * 24, 2u * 16 * 12, 2u * 8 * 6};
  // A hole on a vertex of every 2nd (not every 4th) takes six of that grid's triangles; one
  // between its vertices none.
  frame.depth_mm.at<std::uint16_t>(10, 20) = 0;
  frame.depth_mm.at<std::uint16_t>(11, 21) = 0;
  ASSERT_TRUE(builder->Build(frame, kUpperFromSensorDown, Eigen::Isometry3d::Identity(), &mesh).ok());
  EXPECT_EQ(mesh.coarser[0].triangle_count(), full_grid[0] - 6);
  EXPECT_EQ(mesh.coarser[0].valid[5 * 33 + 10], 0);
  EXPECT_EQ(mesh.coarser[1].triangle_count(), full_grid[1]);
  // A 0.5 m step between columns 39 and 40 cuts every grid between its vertices around it.
  frame = PlaneFrame(sensor, 2000);
  frame.depth_mm.colRange(40, 64).setTo(2500);
  ASSERT_TRUE(builder->Build(frame, kUpperFromSensorDown, Eigen::Isometry3d::Identity(), &mesh).ok());
  EXPECT_EQ(mesh.coarser[0].triangle_count(), full_grid[0] - 2u * 24);
  EXPECT_EQ(mesh.coarser[1].triangle_count(), full_grid[1] - 2u * 12);
  EXPECT_EQ(mesh.coarser[2].triangle_count(), full_grid[2] - 2u * 6);
  // The jump's relative part grows with the grid's step, as the depth between neighbours on
  // a slanted surface does: 8 cm at 2 m exceeds the full grid's limit (5 cm + 1 % per pixel
  // of 2 m = 7 cm) but not that of every 2nd vertex (9 cm).
  frame.depth_mm.colRange(40, 64).setTo(2080);
  ASSERT_TRUE(builder->Build(frame, kUpperFromSensorDown, Eigen::Isometry3d::Identity(), &mesh).ok());
  EXPECT_EQ(mesh.triangle_count(), 2u * 63 * 47 - 2u * 47);
  EXPECT_EQ(mesh.coarser[0].triangle_count(), full_grid[0]);
  // A grid too small to halve three times has fewer coarser ones.
  const RgbdSensor small = SmallSensor(16);  // 4 x 3 vertices, then 3 x 2, 2 x 2
  auto small_builder = DepthMeshBuilder::Create(small);
  ASSERT_TRUE(small_builder.ok());
  ASSERT_TRUE(small_builder->Build(PlaneFrame(small, 2000), kUpperFromSensorDown, Eigen::Isometry3d::Identity(), &mesh)
                  .ok());
  ASSERT_EQ(mesh.coarser.size(), 2u);
  EXPECT_EQ(mesh.coarser[1].cols, 2);
  EXPECT_EQ(mesh.coarser[1].rows, 2);
  EXPECT_EQ(mesh.coarser[1].triangle_count(), 2u);
}

TEST(DepthMesh, CoarserGridsFilterTheColoursWithinASurface) {
  const RgbdSensor sensor = SmallSensor();
  auto builder = DepthMeshBuilder::Create(sensor);
  ASSERT_TRUE(builder.ok());
  // Stripes one pixel wide: sampling every 2nd vertex would see only the dark ones.
  RgbdFrame frame = PlaneFrame(sensor, 2000);
  for (int y = 0; y < 48; ++y)
    for (int x = 0; x < 64; ++x) frame.rgb.at<cv::Vec3b>(y, x) = x % 2 ? cv::Vec3b(240, 0, 60) : cv::Vec3b(0, 0, 60);
  DepthMesh mesh;
  ASSERT_TRUE(builder->Build(frame, kUpperFromSensorDown, Eigen::Isometry3d::Identity(), &mesh).ok());
  for (const DepthMeshLevel& g : mesh.coarser) {
    // Inside (a tent over the border is one-sided) every vertex averages to the stripes' mean.
    for (int j = 1; j + 1 < g.rows; ++j) {
      for (int i = 1; i + 1 < g.cols; ++i) {
        const auto& c = g.rgb[static_cast<size_t>(j) * g.cols + i];
        ASSERT_EQ(c[0], 120) << "stride " << g.stride << " at " << i << ", " << j;
        ASSERT_EQ(c[2], 60);
      }
    }
  }
  // Across a depth jump colours do not mix: the bucket's edge keeps its colour over the
  // ground. Columns from 40 on are 0.5 m farther, and blue.
  frame = PlaneFrame(sensor, 2000);
  frame.rgb.setTo(cv::Vec3b(250, 0, 0));
  frame.depth_mm.colRange(40, 64).setTo(2500);
  frame.rgb.colRange(40, 64).setTo(cv::Vec3b(0, 0, 250));
  ASSERT_TRUE(builder->Build(frame, kUpperFromSensorDown, Eigen::Isometry3d::Identity(), &mesh).ok());
  for (const DepthMeshLevel& g : mesh.coarser) {
    for (size_t k = 0; k < g.rgb.size(); ++k) {
      const bool far = static_cast<int>(g.full_vertex[k] % mesh.cols) >= 40;
      ASSERT_EQ(g.rgb[k], (far ? std::array<std::uint8_t, 3>{0, 0, 250} : std::array<std::uint8_t, 3>{250, 0, 0}))
          << "stride " << g.stride << " vertex " << k;
    }
  }
}

TEST(DepthMesh, BlocksListEveryGridsTrianglesOnceWithTheirEdges) {
  const RgbdSensor sensor = SmallSensor();  // 64 x 48 vertices: 4 x 3 blocks of 16 x 16 quads
  auto builder = DepthMeshBuilder::Create(sensor);
  ASSERT_TRUE(builder.ok());
  RgbdFrame frame = PlaneFrame(sensor, 2000);
  frame.depth_mm.at<std::uint16_t>(10, 20) = 0;    // a hole
  frame.depth_mm.colRange(40, 64).setTo(2500);     // a step: every grid cut there
  frame.depth_mm.rowRange(32, 48).setTo(0);        // the last row of blocks without returns
  DepthMesh mesh;
  ASSERT_TRUE(builder->Build(frame, kUpperFromSensorDown, Eigen::Isometry3d::Identity(), &mesh).ok());
  const DepthMeshBlocks& blocks = mesh.blocks;
  ASSERT_EQ(blocks.cols, 4);
  ASSERT_EQ(blocks.rows, 3);
  ASSERT_EQ(blocks.grids.size(), 1 + mesh.coarser.size());
  using Tri = std::array<std::uint32_t, 3>;
  for (size_t g = 0; g < blocks.grids.size(); ++g) {
    SCOPED_TRACE(g);
    // The grid's own triangles in full-grid vertices.
    const std::vector<std::uint32_t>& own = g == 0 ? mesh.indices : mesh.coarser[g - 1].indices;
    std::vector<Tri> expected;
    for (size_t t = 0; t < own.size(); t += 3) {
      Tri tri;
      for (int c = 0; c < 3; ++c) tri[c] = g == 0 ? own[t + c] : mesh.coarser[g - 1].full_vertex[own[t + c]];
      expected.push_back(tri);
    }
    std::vector<Tri> listed;
    for (int b = 0; b < blocks.cols * blocks.rows; ++b) {
      const int i0 = 16 * (b % blocks.cols), j0 = 16 * (b / blocks.cols);
      const int i1 = std::min(i0 + 16, mesh.cols - 1), j1 = std::min(j0 + 16, mesh.rows - 1);
      std::vector<std::uint32_t> t;
      const size_t n = mesh.AppendBlock(static_cast<int>(g), b, DepthMeshBlocks::kOwn, &t);
      ASSERT_EQ(t.size(), 3 * n);
      // Along each edge: exactly the block's triangles that touch it.
      size_t along[DepthMeshBlocks::kRight + 1] = {};
      for (size_t k = 0; k < n; ++k) {
        const Tri tri{t[3 * k], t[3 * k + 1], t[3 * k + 2]};
        listed.push_back(tri);
        int lo_i = mesh.cols, hi_i = -1, lo_j = mesh.rows, hi_j = -1;
        for (const std::uint32_t v : tri) {
          const int i = static_cast<int>(v) % mesh.cols, j = static_cast<int>(v) / mesh.cols;
          ASSERT_TRUE(i >= i0 && i <= i1 && j >= j0 && j <= j1) << "block " << b << " vertex " << v;
          ASSERT_TRUE(blocks.bounds[static_cast<size_t>(b)].contains(mesh.positions_in_upper[v]));
          lo_i = std::min(lo_i, i), hi_i = std::max(hi_i, i), lo_j = std::min(lo_j, j), hi_j = std::max(hi_j, j);
        }
        along[DepthMeshBlocks::kTop] += lo_j == j0;
        along[DepthMeshBlocks::kBottom] += hi_j == j1;
        along[DepthMeshBlocks::kLeft] += lo_i == i0;
        along[DepthMeshBlocks::kRight] += hi_i == i1;
      }
      for (const auto part : {DepthMeshBlocks::kTop, DepthMeshBlocks::kBottom, DepthMeshBlocks::kLeft, DepthMeshBlocks::kRight}) {
        std::vector<std::uint32_t> strip;
        const size_t m = mesh.AppendBlock(static_cast<int>(g), b, part, &strip);
        EXPECT_EQ(m, along[part]) << "block " << b << " part " << part;
        // Each of them one of the block's own.
        for (size_t k = 0; k < m; ++k) {
          bool found = false;
          for (size_t q = 0; q < n && !found; ++q) found = std::equal(&strip[3 * k], &strip[3 * k + 3], &t[3 * q]);
          ASSERT_TRUE(found) << "block " << b << " part " << part;
        }
      }
      // The last row of blocks has no returns: no triangle and an empty box.
      if (j0 >= 32) {
        EXPECT_EQ(n, 0u);
        EXPECT_TRUE(blocks.bounds[static_cast<size_t>(b)].isEmpty());
      }
    }
    std::sort(expected.begin(), expected.end());
    std::sort(listed.begin(), listed.end());
    EXPECT_EQ(listed, expected);
  }
}

TEST(DepthMesh, ReusesItsBuffers) {
  const RgbdSensor sensor = SmallSensor(2);
  auto builder = DepthMeshBuilder::Create(sensor);
  ASSERT_TRUE(builder.ok());
  DepthMesh mesh;
  RgbdFrame frame = PlaneFrame(sensor, 2000);
  ASSERT_TRUE(builder->Build(frame, Eigen::Isometry3d::Identity(), Eigen::Isometry3d::Identity(), &mesh).ok());
  const void* positions = mesh.positions_in_upper.data();
  const void* indices = mesh.indices.data();
  const void* block_indices = mesh.blocks.grids[1].indices.data();
  frame.depth_mm.colRange(0, 10).setTo(0);  // fewer triangles, same buffers
  ASSERT_TRUE(builder->Build(frame, Eigen::Isometry3d::Identity(), Eigen::Isometry3d::Identity(), &mesh).ok());
  frame.depth_mm.setTo(2500);
  ASSERT_TRUE(builder->Build(frame, Eigen::Isometry3d::Identity(), Eigen::Isometry3d::Identity(), &mesh).ok());
  EXPECT_EQ(mesh.positions_in_upper.data(), positions);
  EXPECT_EQ(mesh.indices.data(), indices);
  EXPECT_EQ(mesh.blocks.grids[1].indices.data(), block_indices);
}

void ExpectError(const absl::Status& status, absl::StatusCode code, const std::string& needle) {
  EXPECT_EQ(status.code(), code) << status;
  EXPECT_NE(status.message().find(needle), std::string::npos) << status.message();
}

TEST(DepthMesh, BadFramesAreClearErrors) {
  const RgbdSensor sensor = SmallSensor(2);
  auto builder = DepthMeshBuilder::Create(sensor);
  ASSERT_TRUE(builder.ok());
  DepthMesh mesh;
  const Eigen::Isometry3d id = Eigen::Isometry3d::Identity();
  RgbdFrame frame = PlaneFrame(sensor, 2000);
  frame.depth_mm = cv::Mat(480, 640, CV_16UC1, cv::Scalar(2000));
  ExpectError(builder->Build(frame, id, id, &mesh), absl::StatusCode::kInvalidArgument,
              "depth frame is 640x480 but the intrinsics are for 64x48");
  frame = PlaneFrame(sensor, 2000);
  frame.depth_mm.convertTo(frame.depth_mm, CV_32F);
  ExpectError(builder->Build(frame, id, id, &mesh), absl::StatusCode::kInvalidArgument, "16-bit");
  frame = PlaneFrame(sensor, 2000);
  frame.rgb = cv::Mat(24, 32, CV_8UC3);
  ExpectError(builder->Build(frame, id, id, &mesh), absl::StatusCode::kInvalidArgument, "registered");
  frame = PlaneFrame(sensor, 0);
  ExpectError(builder->Build(frame, id, id, &mesh), absl::StatusCode::kInvalidArgument, "no returns");
  frame = PlaneFrame(sensor, 15000);  // all beyond the range
  ExpectError(builder->Build(frame, id, id, &mesh), absl::StatusCode::kInvalidArgument, "no returns");
  // Returns, but only on isolated grid vertices: nothing to triangulate.
  frame = PlaneFrame(sensor, 0);
  frame.depth_mm.at<std::uint16_t>(10, 10) = 2000;
  ExpectError(builder->Build(frame, id, id, &mesh), absl::StatusCode::kInvalidArgument, "no triangle");

  RgbdSensor bad = sensor;
  bad.mesh.step = 0;
  ExpectError(DepthMeshBuilder::Create(bad).status(), absl::StatusCode::kInvalidArgument, "step");
  bad = sensor;
  bad.min_depth_m = 5.0;
  bad.max_depth_m = 4.0;
  ExpectError(DepthMeshBuilder::Create(bad).status(), absl::StatusCode::kInvalidArgument, "depth range");
}

// Rays from the sensor through pixel centres, traced against the geometry: distance per ray
// (inf for a miss).
std::vector<float> TraceFromSensor(RTCScene scene, const RgbdSensor& sensor, const Eigen::Isometry3d& upper_from_sensor) {
  std::vector<float> out;
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  for (int y = 0; y < sensor.intrinsics.height; y += 3) {
    for (int x = 0; x < sensor.intrinsics.width; x += 3) {
      const Eigen::Vector3d dir = upper_from_sensor.linear() * sensor.intrinsics.CamFromImg({x + 1.0, y + 1.0});
      RTCRayHit rh = MakeRayHit(upper_from_sensor.translation().cast<float>(), dir.cast<float>());
      rtcIntersect1(scene, &context, &rh);
      out.push_back(rh.hit.geomID == RTC_INVALID_GEOMETRY_ID ? INFINITY : rh.ray.tfar);
    }
  }
  return out;
}

TEST(DepthMeshGeometry, RefitAndRebuildTraceTheSameChangingMeshes) {
  auto device = EmbreeDevice::Create(1);
  ASSERT_TRUE(device.ok());
  const RgbdSensor sensor = SmallSensor(2);
  auto builder = DepthMeshBuilder::Create(sensor);
  ASSERT_TRUE(builder.ok());
  const size_t max_vertices = static_cast<size_t>(builder->cols()) * builder->rows();
  const size_t max_triangles = 2u * (builder->cols() - 1) * (builder->rows() - 1);
  auto refit = DepthMeshGeometry::Create(*device, max_vertices, max_triangles, DepthBvhUpdate::kRefit);
  auto rebuild = DepthMeshGeometry::Create(*device, max_vertices, max_triangles, DepthBvhUpdate::kRebuild);
  ASSERT_TRUE(refit.ok() && rebuild.ok());
  // kNone means no Embree scene at all (DepthMeshUpdater makes no geometry): not a geometry mode.
  EXPECT_EQ(DepthMeshGeometry::Create(*device, max_vertices, max_triangles, DepthBvhUpdate::kNone).status().code(),
            absl::StatusCode::kInvalidArgument);
  std::mt19937 rng(3);
  DepthMesh mesh;
  for (int f = 0; f < 6; ++f) {
    // A tilted plane moving away, with a changing hole and a changing step: topology changes
    // every frame, which a refit must follow as well as a rebuild does.
    RgbdFrame frame = PlaneFrame(sensor, 0);
    for (int y = 0; y < 48; ++y)
      for (int x = 0; x < 64; ++x)
        frame.depth_mm.at<std::uint16_t>(y, x) = static_cast<std::uint16_t>(1500 + 200 * f + 10 * x + (x > 30 + f ? 800 : 0));
    const int hx = 4 + 6 * f, hy = 30 - 3 * f;
    frame.depth_mm(cv::Rect(hx, hy, 9, 7)).setTo(0);
    ASSERT_TRUE(builder->Build(frame, kUpperFromSensorDown, Eigen::Isometry3d::Identity(), &mesh).ok());
    ASSERT_TRUE((*refit)->Update(mesh).ok());
    ASSERT_TRUE((*rebuild)->Update(mesh).ok());
    EXPECT_EQ((*refit)->primitive_count(), max_triangles);
    EXPECT_EQ((*rebuild)->primitive_count(), mesh.triangle_count());
    const std::vector<float> a = TraceFromSensor((*refit)->scene(), sensor, kUpperFromSensorDown);
    const std::vector<float> b = TraceFromSensor((*rebuild)->scene(), sensor, kUpperFromSensorDown);
    ASSERT_EQ(a.size(), b.size());
    int hits = 0, misses = 0;
    for (size_t r = 0; r < a.size(); ++r) {
      if (std::isinf(b[r])) {
        ASSERT_TRUE(std::isinf(a[r])) << "frame " << f << " ray " << r << ": refit hits a dropped triangle";
        ++misses;
      } else {
        ASSERT_NEAR(a[r], b[r], 1e-4f) << "frame " << f << " ray " << r;
        ++hits;
      }
    }
    // Both the hole and the step leave rays that miss; most rays hit.
    EXPECT_GT(misses, 5) << f;
    EXPECT_GT(hits, static_cast<int>(a.size()) * 3 / 4) << f;
  }
  // Hits name triangles by prim id; both modes map them back to the mesh's vertices.
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  const Eigen::Vector3d dir = kUpperFromSensorDown.linear() * sensor.intrinsics.CamFromImg({10.0, 10.0});
  for (DepthMeshGeometry* g : {refit->get(), rebuild->get()}) {
    RTCRayHit rh = MakeRayHit(kUpperFromSensorDown.translation().cast<float>(), dir.cast<float>());
    rtcIntersect1(g->scene(), &context, &rh);
    ASSERT_NE(rh.hit.geomID, RTC_INVALID_GEOMETRY_ID);
    const auto tri = g->Triangle(rh.hit.primID);
    const Eigen::Vector3f p = kUpperFromSensorDown.translation().cast<float>() + rh.ray.tfar * dir.cast<float>();
    for (std::uint32_t v : tri) EXPECT_LT((mesh.positions_in_upper[v] - p).norm(), 0.25f);
  }
  // A mesh larger than the capacity is refused.
  const RgbdSensor big = SmallSensor(1);
  auto big_builder = DepthMeshBuilder::Create(big);
  ASSERT_TRUE(big_builder.ok());
  ASSERT_TRUE(big_builder->Build(PlaneFrame(big, 2000), kUpperFromSensorDown, Eigen::Isometry3d::Identity(), &mesh).ok());
  EXPECT_EQ((*refit)->Update(mesh).code(), absl::StatusCode::kOutOfRange);
  EXPECT_EQ((*rebuild)->Update(mesh).code(), absl::StatusCode::kOutOfRange);
}

}  // namespace
}  // namespace excaview::scene
