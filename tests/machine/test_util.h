// Helpers shared by the machine tests: brute-force ray casts and scratch files.
#pragma once

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <string>

#include <Eigen/Core>
#include <gtest/gtest.h>

#include "scene/mesh.h"

namespace excaview::scene::testing {

// Distance along the ray to the nearest triangle of `mesh` (either side), or +inf. A plain loop
// over all triangles with the Moller-Trumbore test: slow, but obviously right, which is what an
// independent check of the inflated hulls needs.
inline float FirstHit(const TriangleMesh& mesh, const Eigen::Vector3f& origin,
                      const Eigen::Vector3f& direction) {
  float best = std::numeric_limits<float>::infinity();
  for (size_t t = 0; t + 2 < mesh.indices.size(); t += 3) {
    const Eigen::Vector3f& p0 = mesh.positions[mesh.indices[t]];
    const Eigen::Vector3f e1 = mesh.positions[mesh.indices[t + 1]] - p0;
    const Eigen::Vector3f e2 = mesh.positions[mesh.indices[t + 2]] - p0;
    const Eigen::Vector3f p = direction.cross(e2);
    const float det = e1.dot(p);
    if (std::abs(det) < 1e-12f) continue;
    const float inv = 1.0f / det;
    const Eigen::Vector3f s = origin - p0;
    const float u = s.dot(p) * inv;
    if (u < 0.0f || u > 1.0f) continue;
    const Eigen::Vector3f q = s.cross(e1);
    const float v = direction.dot(q) * inv;
    if (v < 0.0f || u + v > 1.0f) continue;
    const float distance = e2.dot(q) * inv;
    if (distance > 0.0f && distance < best) best = distance;
  }
  return best;
}

// Number of crossings of the ray with the mesh: odd means `origin` is inside a closed mesh.
inline int Crossings(const TriangleMesh& mesh, const Eigen::Vector3f& origin,
                     const Eigen::Vector3f& direction) {
  int count = 0;
  for (size_t t = 0; t + 2 < mesh.indices.size(); t += 3) {
    TriangleMesh one;
    one.positions = {mesh.positions[mesh.indices[t]], mesh.positions[mesh.indices[t + 1]],
                     mesh.positions[mesh.indices[t + 2]]};
    one.indices = {0, 1, 2};
    if (std::isfinite(FirstHit(one, origin, direction))) ++count;
  }
  return count;
}

// Closest distance from `point` to triangle (a, b, c): inside the face its plane distance,
// otherwise the nearest of the three edges.
inline float PointTriangleDistance(const Eigen::Vector3f& point, const Eigen::Vector3f& a,
                                   const Eigen::Vector3f& b, const Eigen::Vector3f& c) {
  const Eigen::Vector3f normal = (b - a).cross(c - a).normalized();
  const Eigen::Vector3f projected = point - normal.dot(point - a) * normal;
  // Inside when the projection is on the inner side of all three edges.
  const bool inside = (b - a).cross(projected - a).dot(normal) >= 0.0f &&
                      (c - b).cross(projected - b).dot(normal) >= 0.0f &&
                      (a - c).cross(projected - c).dot(normal) >= 0.0f;
  if (inside) return std::abs(normal.dot(point - a));
  auto segment = [&point](const Eigen::Vector3f& p, const Eigen::Vector3f& q) {
    const float t = std::clamp((point - p).dot(q - p) / (q - p).squaredNorm(), 0.0f, 1.0f);
    return (p + t * (q - p) - point).norm();
  };
  return std::min({segment(a, b), segment(b, c), segment(c, a)});
}

inline float DistanceToMesh(const TriangleMesh& mesh, const Eigen::Vector3f& point) {
  float best = std::numeric_limits<float>::infinity();
  for (size_t t = 0; t + 2 < mesh.indices.size(); t += 3) {
    best = std::min(best, PointTriangleDistance(point, mesh.positions[mesh.indices[t]],
                                                mesh.positions[mesh.indices[t + 1]],
                                                mesh.positions[mesh.indices[t + 2]]));
  }
  return best;
}

// A fresh folder for the running test's scratch files.
inline std::filesystem::path ScratchDir() {
  const ::testing::TestInfo* info = ::testing::UnitTest::GetInstance()->current_test_info();
  const std::filesystem::path dir = std::filesystem::path(::testing::TempDir()) /
                                    "excaview_machine" /
                                    (std::string(info->test_suite_name()) + "." + info->name());
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

inline std::filesystem::path WriteFile(const std::filesystem::path& path, const std::string& text) {
  std::filesystem::create_directories(path.parent_path());
  std::ofstream(path) << text;
  return path;
}

inline std::filesystem::path Zx200Urdf() {
  return std::filesystem::path(EXCAVIEW_ASSETS_DIR) / "zx200_description/urdf/zx200.urdf";
}

}  // namespace excaview::scene::testing
