#include "scene/mesh.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <random>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "test_util.h"

namespace excaview::scene {
namespace {

using testing::Crossings;
using testing::DistanceToMesh;
using testing::FirstHit;
using ::testing::HasSubstr;

// A unit cube centred on the origin, outward winding. With `split_faces` every face has its own
// four vertices, as a mesh with per-face UVs or normals has: the weld must join them again.
TriangleMesh UnitCube(bool split_faces) {
  TriangleMesh mesh;
  // Each face: outward normal axis, and two in-plane axes with u x v = normal.
  const Eigen::Vector3f normals[6] = {Eigen::Vector3f::UnitX(), -Eigen::Vector3f::UnitX(),
                                      Eigen::Vector3f::UnitY(), -Eigen::Vector3f::UnitY(),
                                      Eigen::Vector3f::UnitZ(), -Eigen::Vector3f::UnitZ()};
  for (const Eigen::Vector3f& n : normals) {
    const Eigen::Vector3f u = n.unitOrthogonal();
    const Eigen::Vector3f v = n.cross(u);
    const auto base = static_cast<std::uint32_t>(mesh.positions.size());
    for (auto [a, b] : {std::pair{-1, -1}, std::pair{1, -1}, std::pair{1, 1}, std::pair{-1, 1}}) {
      mesh.positions.push_back(0.5f * (n + a * u + b * v));
    }
    mesh.indices.insert(mesh.indices.end(), {base, base + 1, base + 2, base, base + 2, base + 3});
  }
  if (!split_faces) {
    // Weld by hand (exact duplicates) so that this variant has 8 shared vertices.
    std::vector<Eigen::Vector3f> unique;
    for (std::uint32_t& index : mesh.indices) {
      const Eigen::Vector3f p = mesh.positions[index];
      auto it = std::find_if(unique.begin(), unique.end(),
                             [&p](const Eigen::Vector3f& q) { return q == p; });
      if (it == unique.end()) it = unique.insert(unique.end(), p);
      index = static_cast<std::uint32_t>(it - unique.begin());
    }
    mesh.positions = unique;
  }
  return mesh;
}

// An icosphere of radius 1, subdivided `levels` times (outward winding).
TriangleMesh UnitSphere(int levels) {
  const float t = (1.0f + std::sqrt(5.0f)) / 2.0f;
  TriangleMesh mesh;
  mesh.positions = {{-1, t, 0},  {1, t, 0},  {-1, -t, 0}, {1, -t, 0}, {0, -1, t},  {0, 1, t},
                    {0, -1, -t}, {0, 1, -t}, {t, 0, -1},  {t, 0, 1},  {-t, 0, -1}, {-t, 0, 1}};
  mesh.indices = {0, 11, 5,  0, 5,  1, 0, 1, 7, 0, 7,  10, 0, 10, 11, 1, 5, 9, 5, 11,
                  4, 11, 10, 2, 10, 7, 6, 7, 1, 8, 3,  9,  4, 3,  4,  2, 3, 2, 6, 3,
                  6, 8,  3,  8, 9,  4, 9, 5, 2, 4, 11, 6,  2, 10, 8,  6, 7, 9, 8, 1};
  for (Eigen::Vector3f& p : mesh.positions) p.normalize();
  for (int level = 0; level < levels; ++level) {
    std::map<std::pair<std::uint32_t, std::uint32_t>, std::uint32_t> midpoints;
    auto midpoint = [&](std::uint32_t a, std::uint32_t b) {
      auto key = std::minmax(a, b);
      auto [it, inserted] =
          midpoints.emplace(key, static_cast<std::uint32_t>(mesh.positions.size()));
      if (inserted) mesh.positions.push_back((mesh.positions[a] + mesh.positions[b]).normalized());
      return it->second;
    };
    std::vector<std::uint32_t> next;
    for (size_t i = 0; i < mesh.indices.size(); i += 3) {
      const std::uint32_t a = mesh.indices[i], b = mesh.indices[i + 1], c = mesh.indices[i + 2];
      const std::uint32_t ab = midpoint(a, b), bc = midpoint(b, c), ca = midpoint(c, a);
      next.insert(next.end(), {a, ab, ca, b, bc, ab, c, ca, bc, ab, bc, ca});
    }
    mesh.indices = next;
  }
  return mesh;
}

TEST(TriangleMesh, Bounds) {
  EXPECT_TRUE(TriangleMesh().Bounds().isEmpty());
  const Eigen::AlignedBox3f box = UnitCube(false).Bounds();
  EXPECT_TRUE(box.min().isApprox(Eigen::Vector3f::Constant(-0.5f)));
  EXPECT_TRUE(box.max().isApprox(Eigen::Vector3f::Constant(0.5f)));
}

TEST(ComputeVertexNormals, SphereNormalsPointOutward) {
  TriangleMesh sphere = UnitSphere(2);
  ComputeVertexNormals(&sphere);
  ASSERT_EQ(sphere.normals.size(), sphere.positions.size());
  for (size_t i = 0; i < sphere.positions.size(); ++i) {
    EXPECT_NEAR(sphere.normals[i].norm(), 1.0f, 1e-5f);
    EXPECT_GT(sphere.normals[i].dot(sphere.positions[i]), 0.995f) << i;
  }
}

TEST(InflateMesh, CubeGrowsByTheMarginOnEveryFace) {
  constexpr float kMargin = 0.1f;
  for (bool split : {false, true}) {
    SCOPED_TRACE(split ? "split faces" : "shared vertices");
    const TriangleMesh cube = UnitCube(split);
    const TriangleMesh inflated = InflateMesh(cube, kMargin);
    EXPECT_EQ(inflated.positions.size(), 8u);  // the weld closed the seams
    EXPECT_EQ(inflated.num_triangles(), 12u);
    const Eigen::AlignedBox3f box = inflated.Bounds();
    EXPECT_TRUE(box.min().isApprox(Eigen::Vector3f::Constant(-0.5f - kMargin), 1e-5f)) << box.min();
    EXPECT_TRUE(box.max().isApprox(Eigen::Vector3f::Constant(0.5f + kMargin), 1e-5f)) << box.max();
    // Every original vertex lies inside, at the margin from the inflated surface.
    for (const Eigen::Vector3f& p : cube.positions) {
      EXPECT_NEAR(DistanceToMesh(inflated, p), kMargin, 1e-5f) << p.transpose();
      EXPECT_EQ(Crossings(inflated, p, Eigen::Vector3f(0.3f, 0.5f, 0.81f).normalized()) % 2, 1);
    }
  }
}

TEST(InflateMesh, SphereEnclosesTheOriginalWithTheMargin) {
  constexpr float kMargin = 0.05f;
  const TriangleMesh sphere = UnitSphere(3);
  const TriangleMesh inflated = InflateMesh(sphere, kMargin);
  ASSERT_EQ(inflated.positions.size(), sphere.positions.size());
  float min_clearance = 1e9f, max_clearance = 0.0f;
  for (const Eigen::Vector3f& p : sphere.positions) {
    const float clearance = DistanceToMesh(inflated, p);
    min_clearance = std::min(min_clearance, clearance);
    max_clearance = std::max(max_clearance, clearance);
  }
  // Faces of the fine icosphere are nearly tangent: the clearance is the margin within a few %.
  EXPECT_GT(min_clearance, 0.97f * kMargin);
  EXPECT_LT(max_clearance, 1.05f * kMargin);
  for (const Eigen::Vector3f& p : inflated.positions) EXPECT_LT(p.norm(), 1.0f + 1.05f * kMargin);
  // Outward: rays from the centre cross the inflated surface once, about the margin beyond
  // the original.
  std::mt19937 random(3);
  std::normal_distribution<float> gauss;
  for (int i = 0; i < 20; ++i) {
    const Eigen::Vector3f direction =
        Eigen::Vector3f(gauss(random), gauss(random), gauss(random)).normalized();
    const float gap = FirstHit(inflated, Eigen::Vector3f::Zero(), direction) -
                      FirstHit(sphere, Eigen::Vector3f::Zero(), direction);
    EXPECT_GT(gap, 0.97f * kMargin) << direction.transpose();
    EXPECT_LT(gap, 1.05f * kMargin) << direction.transpose();
    EXPECT_EQ(Crossings(inflated, Eigen::Vector3f::Zero(), direction), 1);
  }
}

TEST(AppendMesh, MirroringKeepsFacesOutward) {
  TriangleMesh merged;
  const TriangleMesh cube = UnitCube(false);
  Eigen::Affine3f mirror = Eigen::Affine3f::Identity();
  mirror.linear() = Eigen::Vector3f(-1.0f, 1.0f, 1.0f).asDiagonal();
  mirror.translation() = Eigen::Vector3f(3.0f, 0.0f, 0.0f);
  ASSERT_TRUE(AppendMesh(cube, mirror, &merged).ok());
  ComputeVertexNormals(&merged);
  for (size_t i = 0; i < merged.positions.size(); ++i) {
    EXPECT_GT(merged.normals[i].dot(merged.positions[i] - Eigen::Vector3f(3, 0, 0)), 0.0f);
  }
}

TEST(AppendMesh, RefusesToMixTextures) {
  TriangleMesh textured = UnitCube(false);
  textured.texture = std::make_shared<Texture>();
  textured.uvs.assign(textured.positions.size(), Eigen::Vector2f::Zero());
  TriangleMesh merged;
  ASSERT_TRUE(AppendMesh(textured, Eigen::Affine3f::Identity(), &merged).ok());
  const absl::Status status = AppendMesh(UnitCube(false), Eigen::Affine3f::Identity(), &merged);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(status.message(), HasSubstr("textures"));
}

TEST(ReadMeshFile, Zx200ArmInItsLinkFrameWithTexture) {
  const std::filesystem::path meshes =
      std::filesystem::path(EXCAVIEW_ASSETS_DIR) / "zx200_description/meshes";
  TextureCache textures;
  absl::StatusOr<TriangleMesh> arm = ReadMeshFile(meshes / "zx200-arm.dae", &textures);
  ASSERT_TRUE(arm.ok()) << arm.status();
  EXPECT_EQ(arm->num_triangles(), 1418u);
  EXPECT_EQ(arm->uvs.size(), arm->positions.size());
  EXPECT_EQ(arm->normals.size(), arm->positions.size());
  ASSERT_NE(arm->texture, nullptr);
  EXPECT_EQ(arm->texture->rgb.type(), CV_8UC3);
  EXPECT_EQ(arm->texture->rgb.cols, 2048);
  EXPECT_EQ(arm->texture->rgb.rows, 2048);
  // Z_UP kept: the arm runs from its pivot up and forward to the bucket pivot at (1.90, 2.18)
  // in x-z; assimp's default Y-up conversion would put that extent on y instead.
  const Eigen::AlignedBox3f box = arm->Bounds();
  EXPECT_NEAR(box.max().z(), 2.30f, 0.01f);
  EXPECT_NEAR(box.max().x(), 2.02f, 0.01f);
  EXPECT_LT(box.sizes().y(), 0.6f);

  // The texture is read once for every mesh that names it.
  absl::StatusOr<TriangleMesh> boom = ReadMeshFile(meshes / "zx200-boom.dae", &textures);
  ASSERT_TRUE(boom.ok()) << boom.status();
  EXPECT_EQ(boom->texture, arm->texture);
}

TEST(ReadMeshFile, Errors) {
  const std::filesystem::path dir = testing::ScratchDir();
  TextureCache textures;
  EXPECT_EQ(ReadMeshFile(dir / "none.dae", &textures).status().code(), absl::StatusCode::kNotFound);
  const absl::Status garbage =
      ReadMeshFile(testing::WriteFile(dir / "garbage.dae", "<COLLADA>broken"), &textures).status();
  EXPECT_EQ(garbage.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(garbage.message(), HasSubstr("garbage.dae"));
}

}  // namespace
}  // namespace excaview::scene
