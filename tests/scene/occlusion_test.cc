#include "scene/occlusion_pass.h"

#include <cstdio>

#include <gtest/gtest.h>

#include "calib/calib_io.h"
#include "scene/virtual_camera.h"

namespace excaview::scene {
namespace {

struct BoxOccluder {
  std::vector<Eigen::Vector3f> positions;
  std::vector<std::uint32_t> indices;
  std::vector<Eigen::Vector3f> triangles;  // 3 vertices per triangle, for the brute force
};

BoxOccluder MakeBox(const Eigen::Vector3f& center, const Eigen::Vector3f& size) {
  BoxOccluder box;
  for (int i = 0; i < 8; ++i) {
    box.positions.push_back(center + 0.5f * Eigen::Vector3f((i & 1) ? size.x() : -size.x(),
                                                            (i & 2) ? size.y() : -size.y(),
                                                            (i & 4) ? size.z() : -size.z()));
  }
  const std::uint32_t quads[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4}, {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  for (const auto& q : quads) box.indices.insert(box.indices.end(), {q[0], q[1], q[2], q[0], q[2], q[3]});
  for (std::uint32_t i : box.indices) box.triangles.push_back(box.positions[i]);
  return box;
}

RigCamera MakeCamera(const std::string& id, const Eigen::Vector3d& eye, const Eigen::Vector3d& target) {
  RigCamera cam;
  cam.id = id;
  cam.model_kind = "ocam";
  cam.model = calib::MakeEquidistantOCam(512, 512, 185.0, 250.0);
  cam.upper_from_cam = LookAt(eye, target);
  return cam;
}

class OcclusionPassTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto device = EmbreeDevice::Create(1);
    ASSERT_TRUE(device.ok());
    device_ = *device;
    DomeOptions o;
    o.target_vertices = 40000;
    auto dome = DomeMesh::Build(o);
    ASSERT_TRUE(dome.ok());
    dome_ = *dome;
    cameras_ = {MakeCamera("front", {0, 0, 3}, {6, 0, 0}), MakeCamera("left", {0, 2, 3}, {0, 8, 0})};
    map_ = DomeCameraMap::Build(dome_, cameras_, nullptr);
  }

  std::shared_ptr<EmbreeDevice> device_;
  DomeMesh dome_;
  std::vector<RigCamera> cameras_;
  DomeCameraMap map_;
};

TEST_F(OcclusionPassTest, MatchesTheBruteForceTestAndCullsMostRays) {
  // A 1 m box in front of the front camera, out of sight of the left one's centre.
  const BoxOccluder box = MakeBox({3.0f, 0.0f, 1.5f}, {1.0f, 1.0f, 1.0f});
  ScenePtr scene = device_->MakeTriangleScene(box.positions, box.indices);
  const std::vector<BoundingSphere> spheres = {{{3.0f, 0.0f, 1.5f}, 0.87f}};

  std::vector<CameraMask> fast, brute;
  const OcclusionStats stats = RunOcclusionPass(map_, scene.get(), spheres, &fast);
  RunBruteForceOcclusion(map_, box.triangles, &brute);
  ASSERT_EQ(fast.size(), dome_.num_vertices());
  ASSERT_EQ(brute.size(), dome_.num_vertices());

  size_t blocked_front = 0, mismatches = 0;
  for (size_t v = 0; v < fast.size(); ++v) {
    if ((map_.static_mask[v] & 1) && !(fast[v] & 1)) ++blocked_front;
    if (fast[v] != brute[v]) ++mismatches;
  }
  EXPECT_GT(blocked_front, 200u);  // the box really hides a patch of ground
  // Rays that graze an edge may go either way in float arithmetic; nothing more.
  EXPECT_LE(mismatches, blocked_front / 200 + 2);
  EXPECT_EQ(stats.rays_blocked, blocked_front + [&] {
    size_t left = 0;
    for (size_t v = 0; v < fast.size(); ++v) left += (map_.static_mask[v] & 2) && !(fast[v] & 2);
    return left;
  }());
  // The cone test keeps only rays near the box's silhouette.
  EXPECT_LT(stats.rays_cast * 10, stats.candidate_vertices);
  EXPECT_GE(stats.rays_cast, stats.rays_blocked);
}

TEST_F(OcclusionPassTest, CullingNeverChangesTheResult) {
  // A long bar seen from both cameras, bounded tightly by several spheres versus one huge one
  // that contains both cameras (no culling at all): the masks must agree exactly.
  const BoxOccluder bar = MakeBox({2.5f, 1.0f, 1.2f}, {0.4f, 3.0f, 0.4f});
  ScenePtr scene = device_->MakeTriangleScene(bar.positions, bar.indices);
  std::vector<BoundingSphere> tight;
  for (int i = 0; i < 6; ++i) tight.push_back({{2.5f, 1.0f - 1.5f + 0.25f + 0.5f * i, 1.2f}, 0.42f});
  const std::vector<BoundingSphere> everything = {{{0.0f, 0.0f, 0.0f}, 100.0f}};
  std::vector<CameraMask> culled, unculled;
  const OcclusionStats a = RunOcclusionPass(map_, scene.get(), tight, &culled);
  const OcclusionStats b = RunOcclusionPass(map_, scene.get(), everything, &unculled);
  EXPECT_EQ(b.rays_cast, b.candidate_vertices);
  EXPECT_LT(a.rays_cast, b.rays_cast / 5);
  EXPECT_GT(a.rays_blocked, 100u);
  EXPECT_EQ(culled, unculled);
}

TEST_F(OcclusionPassTest, WholeBinsCastTheRaysTheVertexTestCasts) {
  // The pass takes or drops a direction bin whole when the bin's own cone lies inside or
  // outside a sphere's cone; it must cast exactly the rays that testing every vertex against
  // every sphere selects (a vertex in the cone and beyond the sphere's near side), selected
  // here in double precision over all vertices, flagged bins or not. A 1 cm cube around each
  // camera blocks every ray cast, so the mask names each cast ray. Sets: a tight row of
  // spheres, 90 small ones (more than the 64 bits that name spheres per bin), one that holds
  // the left camera, one under the ground whose cone holds ground vertices that end their rays
  // before it, and a large one whose near side falls among the rays' ends within its bins.
  std::vector<std::vector<BoundingSphere>> sets;
  sets.emplace_back();
  for (int i = 0; i < 6; ++i) sets.back().push_back({{2.5f, -0.25f + 0.5f * i, 1.2f}, 0.42f});
  sets.emplace_back();
  for (int i = 0; i < 90; ++i) {
    sets.back().push_back({{1.0f + 0.07f * i, -2.0f + 0.045f * i, 0.5f + 0.02f * (i % 17)}, 0.05f + 0.003f * (i % 7)});
  }
  sets.push_back({{{0.2f, 2.1f, 3.0f}, 0.5f}, {{4.0f, 0.5f, 1.0f}, 0.8f}});
  sets.push_back({{{2.0f, 0.0f, -4.0f}, 1.5f}});
  sets.push_back({{{7.0f, 0.5f, -3.0f}, 3.0f}});
  BoxOccluder cubes;
  for (const Eigen::Vector3f& centre : map_.camera_centers) {
    const BoxOccluder cube = MakeBox(centre, {0.01f, 0.01f, 0.01f});
    const auto first = static_cast<std::uint32_t>(cubes.positions.size());
    cubes.positions.insert(cubes.positions.end(), cube.positions.begin(), cube.positions.end());
    for (std::uint32_t i : cube.indices) cubes.indices.push_back(first + i);
  }
  ScenePtr scene = device_->MakeTriangleScene(cubes.positions, cubes.indices);
  for (size_t set = 0; set < sets.size(); ++set) {
    SCOPED_TRACE(set);
    std::vector<CameraMask> mask;
    const OcclusionStats stats = RunOcclusionPass(map_, scene.get(), sets[set], &mask);
    EXPECT_EQ(stats.rays_blocked, stats.rays_cast);  // the cubes block every ray
    std::vector<CameraMask> expected = map_.static_mask;
    std::uint64_t selected = 0, in_cones = 0, short_of_sphere = 0;
    for (size_t c = 0; c < map_.bins.size(); ++c) {
      const CameraDirectionBins& bins = map_.bins[c];
      const Eigen::Vector3d centre = map_.camera_centers[c].cast<double>();
      for (size_t i = 0; i < bins.vertex.size(); ++i) {
        const Eigen::Vector3d dir = bins.direction[i].cast<double>();
        bool candidate = false, in_cone = false;
        for (const BoundingSphere& s : sets[set]) {
          const Eigen::Vector3d d = s.center.cast<double>() - centre;
          const double dist = d.norm(), r = s.radius;
          const bool inside = dist <= r || dir.dot(d / dist) >= std::cos(std::asin(r / dist));
          in_cone = in_cone || inside;
          candidate = candidate || dist <= r || (inside && bins.ray_length[i] > dist - r);
        }
        in_cones += in_cone;
        short_of_sphere += in_cone && !candidate;
        if (candidate) {
          ++selected;
          expected[bins.vertex[i]] &= static_cast<CameraMask>(~(1u << c));
        }
      }
    }
    size_t differing = 0;
    for (size_t v = 0; v < mask.size(); ++v) differing += __builtin_popcount(mask[v] ^ expected[v]);
    std::printf("sphere set %zu: %llu rays cast, %llu selected vertex by vertex (of %llu in the cones, %llu short of "
                "their sphere), %zu vertex-camera pairs differ\n",
                set, static_cast<unsigned long long>(stats.rays_cast), static_cast<unsigned long long>(selected),
                static_cast<unsigned long long>(in_cones), static_cast<unsigned long long>(short_of_sphere), differing);
    EXPECT_GT(in_cones, 100u);  // each set reaches many vertices
    // Rounding at a cone's very edge may go either way, for a pair or two.
    EXPECT_LE(differing, 2u);
  }
}

TEST_F(OcclusionPassTest, StaticMapKeepsOnlyWhatTheCameraImages) {
  // The front camera looks forward: it must not image the dome far behind it.
  size_t behind_seen = 0, ahead_seen = 0;
  for (size_t v = 0; v < dome_.num_vertices(); ++v) {
    const Eigen::Vector3f& p = dome_.positions[v];
    if (p.z() == 0.0f && p.x() < -8.0f && std::abs(p.y()) < 1.0f) behind_seen += map_.fov_mask[v] & 1;
    if (p.z() == 0.0f && p.x() > 4.0f && std::abs(p.y()) < 1.0f) ahead_seen += map_.fov_mask[v] & 1;
  }
  EXPECT_EQ(behind_seen, 0u);
  EXPECT_GT(ahead_seen, 100u);
  EXPECT_EQ(map_.fov_mask, map_.static_mask);  // no static occluders given
}

}  // namespace
}  // namespace excaview::scene
