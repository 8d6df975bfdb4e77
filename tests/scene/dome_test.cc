#include "scene/dome.h"

#include <cmath>
#include <map>
#include <utility>

#include <Eigen/Geometry>
#include <gtest/gtest.h>

namespace excaview::scene {
namespace {

TEST(DomeMesh, MeetsVertexTargetAndShape) {
  DomeOptions o;
  o.ground_radius_m = 12.0;
  o.radius_m = 18.0;
  o.target_vertices = 50000;
  auto dome = DomeMesh::Build(o);
  ASSERT_TRUE(dome.ok()) << dome.status();
  EXPECT_NEAR(static_cast<double>(dome->num_vertices()), 50000.0, 5000.0);
  const double h = std::sqrt(18.0 * 18.0 - 12.0 * 12.0);
  for (size_t v = 0; v < dome->num_vertices(); ++v) {
    const Eigen::Vector3f& p = dome->positions[v];
    if (v < dome->num_ground_vertices) {
      ASSERT_EQ(p.z(), 0.0f) << v;
      ASSERT_LE(p.head<2>().norm(), 12.0f + 1e-3f) << v;
    } else {
      // Wall vertices lie on the sphere that passes through the ground rim.
      ASSERT_NEAR((p - Eigen::Vector3f(0, 0, static_cast<float>(h))).norm(), 18.0f, 1e-3f) << v;
      ASSERT_GT(p.z(), 0.0f) << v;
    }
  }
  // The ground is a real share of the vertices and reaches the rim.
  EXPECT_NEAR(static_cast<double>(dome->num_ground_vertices) / dome->num_vertices(), o.ground_share, 0.05);
}

TEST(DomeMesh, IsAClosedManifoldWithoutDegenerateTriangles) {
  auto dome = DomeMesh::Build(DomeOptions{});
  ASSERT_TRUE(dome.ok());
  std::map<std::pair<std::uint32_t, std::uint32_t>, int> edges;
  for (size_t t = 0; t < dome->num_triangles(); ++t) {
    const std::uint32_t* tri = &dome->indices[3 * t];
    const Eigen::Vector3f& a = dome->positions[tri[0]];
    const Eigen::Vector3f& b = dome->positions[tri[1]];
    const Eigen::Vector3f& c = dome->positions[tri[2]];
    ASSERT_GT((b - a).cross(c - a).norm(), 1e-8f) << "degenerate triangle " << t;
    for (int k = 0; k < 3; ++k) {
      const std::uint32_t i = tri[k], j = tri[(k + 1) % 3];
      ++edges[{std::min(i, j), std::max(i, j)}];
    }
    // Ground triangles come first and only use ground vertices.
    if (dome->IsGroundTriangle(static_cast<std::uint32_t>(t))) {
      ASSERT_LT(tri[0], dome->num_ground_vertices);
      ASSERT_LT(tri[1], dome->num_ground_vertices);
      ASSERT_LT(tri[2], dome->num_ground_vertices);
    }
  }
  // Disk + cap enclose a volume: every edge is shared by exactly two triangles.
  for (const auto& [edge, count] : edges) ASSERT_EQ(count, 2) << edge.first << "-" << edge.second;
  // Euler characteristic of a sphere.
  EXPECT_EQ(static_cast<long>(dome->num_vertices()) - static_cast<long>(edges.size()) +
                static_cast<long>(dome->num_triangles()),
            2);
}

TEST(DomeMesh, GroundSpacingIsFinerNearTheMachine) {
  auto dome = DomeMesh::Build(DomeOptions{});
  ASSERT_TRUE(dome.ok());
  int inner = 0, outer = 0;  // vertices in two annuli of equal area
  const double r1 = 5.0, r2 = std::sqrt(2.0) * 5.0, r3 = 13.0, r4 = std::sqrt(13.0 * 13.0 + r2 * r2 - r1 * r1);
  for (std::uint32_t v = 0; v < dome->num_ground_vertices; ++v) {
    const double r = dome->positions[v].head<2>().norm();
    if (r >= r1 && r < r2) ++inner;
    if (r >= r3 && r < r4) ++outer;
  }
  EXPECT_GT(inner, 2 * outer);
  // About 100k vertices by default, most on the ground near the machine: a 5 cm spacing or finer
  // within 3 m of the swing axis.
  int near = 0;
  for (std::uint32_t v = 0; v < dome->num_ground_vertices; ++v) near += dome->positions[v].head<2>().norm() < 3.0;
  EXPECT_GT(near / (M_PI * 9.0), 1.0 / (0.05 * 0.05) * 0.8);
}

TEST(DomeMesh, RejectsBadOptions) {
  DomeOptions o;
  o.radius_m = 5.0;
  o.ground_radius_m = 10.0;
  EXPECT_FALSE(DomeMesh::Build(o).ok());
  o = DomeOptions{};
  o.target_vertices = 10;
  EXPECT_FALSE(DomeMesh::Build(o).ok());
  o = DomeOptions{};
  o.ground_radius_m = std::nan("");
  EXPECT_FALSE(DomeMesh::Build(o).ok());
}

}  // namespace
}  // namespace excaview::scene
