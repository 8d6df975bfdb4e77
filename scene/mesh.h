// Triangle meshes as the scene keeps them: flat arrays ready to hand to Embree.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "absl/status/statusor.h"

namespace excaview::scene {

// An RGB8 texture shared by every mesh that uses it (the machine's links share one bake).
struct Texture {
  // CV_8UC3, RGB order, row 0 is the image's top row. Texture coordinates follow OpenGL (v = 0
  // at the bottom), so (u, v) lands on pixel (u * cols, (1 - v) * rows).
  cv::Mat rgb;
};

struct TriangleMesh {
  std::vector<Eigen::Vector3f> positions;
  std::vector<Eigen::Vector3f> normals;  // per vertex; empty if the mesh has none
  std::vector<Eigen::Vector2f> uvs;      // per vertex; empty if untextured. OpenGL convention:
                                         // v = 0 is the texture's bottom row.
  std::vector<std::uint32_t> indices;    // 3 per triangle, counter-clockwise seen from outside
  std::shared_ptr<const Texture> texture;
  Eigen::Vector3f base_color{0.6f, 0.6f, 0.6f};  // linear RGB in 0..1, used without a texture

  size_t num_triangles() const { return indices.size() / 3; }
  bool empty() const { return indices.empty(); }
  // The box around all positions; an empty box (isEmpty()) for a mesh without vertices.
  Eigen::AlignedBox3f Bounds() const;
  // Surface colour (0..255 per channel) at barycentric (u, v) of triangle `prim` (Embree's
  // convention: p = (1 - u - v) p0 + u p1 + v p2): the texture, bilinearly, or base_color.
  Eigen::Vector3f AlbedoAt(unsigned prim, float u, float v) const;
};

// An occluder hull: the mesh with every vertex pushed out so that the surface clears the input
// by about `margin`.
// - Vertices are welded by position (within `weld_tolerance`), so that seams where a mesh
//   repeats a vertex for another UV do not tear open.
// - Each vertex moves along its angle-weighted normal (independent of how a face is
//   triangulated), far enough that every face around it moves out by `margin`: a cube's corner
//   goes to the inflated cube's corner, not margin/sqrt(3) short of it. The push is capped at
//   4 * margin, so knife edges sharper than ~30 degrees get less than `margin` on their faces.
// - Where the faces around a vertex look to opposite sides (zero-thickness plates drawn from
//   both sides, sheets meeting at an edge), the faces facing away get their own copy of the
//   vertex, so both sides are inflated.
// The result encloses closed parts of the input with that clearance. Near open boundaries and
// non-manifold edges it can fall short (on the zx200's boom and crawler ~0.3% of surface
// samples, seen along random rays, are not covered; the arm, bucket and body are fully covered).
// Self-intersections where the offset folds are harmless for occlusion tests, which only ask
// whether a ray hits anything. No UVs, no texture; normals recomputed.
TriangleMesh InflateMesh(const TriangleMesh& mesh, float margin, float weld_tolerance = 1e-4f);

// Recomputes area-weighted vertex normals from the triangles (unit length; zero for a vertex
// that no non-degenerate triangle uses).
void ComputeVertexNormals(TriangleMesh* mesh);

// Loads textures once per file, so every mesh that names the same image shares one copy.
class TextureCache {
 public:
  // imread -> RGB8. NotFound / InvalidArgument naming the file when it cannot be read.
  absl::StatusOr<std::shared_ptr<const Texture>> Load(const std::filesystem::path& path);

 private:
  std::map<std::filesystem::path, std::shared_ptr<const Texture>> textures_;
};

// Reads a mesh file with assimp (COLLADA, OBJ, STL, glTF, ...) into one triangle mesh in the
// file's root frame: node transforms and the file's unit are applied, a COLLADA file's up axis
// is NOT (URDF meshes are authored in their link frame whatever they declare). Points and lines
// are dropped. The diffuse texture of the materials, if any, comes from `textures` (relative
// paths against the mesh file's folder; embedded images are decoded). Errors name the file:
// unreadable, no triangles, or parts that use different textures (one texture per mesh).
absl::StatusOr<TriangleMesh> ReadMeshFile(const std::filesystem::path& path,
                                          TextureCache* textures);

// Appends `part`, transformed by `to_from_part` (any affine map; a mirroring one flips the
// winding back), to `mesh`. Texture and UVs must agree: both untextured, or the same texture.
absl::Status AppendMesh(const TriangleMesh& part, const Eigen::Affine3f& to_from_part,
                        TriangleMesh* mesh);

}  // namespace excaview::scene
