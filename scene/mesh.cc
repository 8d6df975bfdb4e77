#include "scene/mesh.h"

#include "scene/image_io.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <functional>
#include <string>
#include <unordered_map>

#include <assimp/Importer.hpp>
#include <assimp/config.h>
#include <assimp/postprocess.h>
#include <assimp/scene.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "absl/status/status.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"

namespace excaview::scene {
namespace {

// Welds positions closer than `tolerance` onto one representative. A grid of cells of that
// size finds the candidates in O(1) per vertex; two points within tolerance are at most one
// cell apart, so the 27 neighbouring cells are enough.
struct WeldResult {
  std::vector<Eigen::Vector3f> positions;
  std::vector<std::uint32_t> remap;  // input vertex -> welded vertex
};

WeldResult WeldPositions(const std::vector<Eigen::Vector3f>& positions, float tolerance) {
  const float cell = std::max(tolerance, 1e-7f);
  auto cell_of = [cell](const Eigen::Vector3f& p) {
    return Eigen::Vector3i(static_cast<int>(std::floor(p.x() / cell)),
                           static_cast<int>(std::floor(p.y() / cell)),
                           static_cast<int>(std::floor(p.z() / cell)));
  };
  auto key_of = [](const Eigen::Vector3i& c) {
    // 21 bits per axis: unique for meshes within +-1e6 cells, and a collision would only
    // cost a distance test, never a wrong weld.
    const auto part = [](int v) { return static_cast<std::uint64_t>(v) & 0x1fffffu; };
    return (part(c.x()) << 42) | (part(c.y()) << 21) | part(c.z());
  };

  WeldResult result;
  result.remap.resize(positions.size());
  std::unordered_map<std::uint64_t, std::vector<std::uint32_t>> grid;
  grid.reserve(positions.size());
  const float tolerance2 = tolerance * tolerance;
  for (size_t i = 0; i < positions.size(); ++i) {
    const Eigen::Vector3f& p = positions[i];
    const Eigen::Vector3i c = cell_of(p);
    std::int64_t found = -1;
    for (int dx = -1; dx <= 1 && found < 0; ++dx) {
      for (int dy = -1; dy <= 1 && found < 0; ++dy) {
        for (int dz = -1; dz <= 1 && found < 0; ++dz) {
          auto it = grid.find(key_of(c + Eigen::Vector3i(dx, dy, dz)));
          if (it == grid.end()) continue;
          for (std::uint32_t w : it->second) {
            if ((result.positions[w] - p).squaredNorm() <= tolerance2) {
              found = w;
              break;
            }
          }
        }
      }
    }
    if (found < 0) {
      found = static_cast<std::int64_t>(result.positions.size());
      result.positions.push_back(p);
      grid[key_of(c)].push_back(static_cast<std::uint32_t>(found));
    }
    result.remap[i] = static_cast<std::uint32_t>(found);
  }
  return result;
}

// Interior angle of triangle (a, b, c) at a.
float AngleAt(const Eigen::Vector3f& a, const Eigen::Vector3f& b, const Eigen::Vector3f& c) {
  const Eigen::Vector3f u = b - a;
  const Eigen::Vector3f v = c - a;
  return std::atan2(u.cross(v).norm(), u.dot(v));
}

Eigen::Vector3f ToEigen(const aiVector3D& v) { return {v.x, v.y, v.z}; }

Eigen::Matrix4f ToEigen(const aiMatrix4x4& m) {
  Eigen::Matrix4f out;
  out << m.a1, m.a2, m.a3, m.a4, m.b1, m.b2, m.b3, m.b4, m.c1, m.c2, m.c3, m.c4, m.d1, m.d2, m.d3,
      m.d4;
  return out;
}

absl::StatusOr<std::shared_ptr<const Texture>> DecodeEmbeddedTexture(const aiTexture& texture,
                                                                     const std::string& what) {
  cv::Mat bgr;
  if (texture.mHeight == 0) {
    // Compressed (PNG, JPEG...): mWidth is the byte count.
    const cv::Mat bytes(1, static_cast<int>(texture.mWidth), CV_8UC1,
                        const_cast<aiTexel*>(texture.pcData));
    bgr = cv::imdecode(bytes, cv::IMREAD_COLOR);
  } else {
    const cv::Mat bgra(static_cast<int>(texture.mHeight), static_cast<int>(texture.mWidth), CV_8UC4,
                       const_cast<aiTexel*>(texture.pcData));
    cv::cvtColor(bgra, bgr, cv::COLOR_BGRA2BGR);
  }
  if (bgr.empty()) return absl::InvalidArgumentError(absl::StrCat(what, ": cannot decode"));
  auto out = std::make_shared<Texture>();
  cv::cvtColor(bgr, out->rgb, cv::COLOR_BGR2RGB);
  return out;
}

}  // namespace

Eigen::Vector3f TriangleMesh::AlbedoAt(unsigned prim, float u, float v) const {
  if (!texture || uvs.empty()) return base_color * 255.0f;
  const std::uint32_t* tri = indices.data() + 3 * prim;
  const Eigen::Vector2f uv = (1.0f - u - v) * uvs[tri[0]] + u * uvs[tri[1]] + v * uvs[tri[2]];
  const cv::Mat& tex = texture->rgb;
  const float tu = uv.x() - std::floor(uv.x());
  const float tv = uv.y() - std::floor(uv.y());
  return SampleBilinear(tex, tu * tex.cols, (1.0f - tv) * tex.rows);
}

Eigen::AlignedBox3f TriangleMesh::Bounds() const {
  Eigen::AlignedBox3f box;  // empty
  for (const Eigen::Vector3f& p : positions) box.extend(p);
  return box;
}

void ComputeVertexNormals(TriangleMesh* mesh) {
  std::vector<Eigen::Vector3f> sums(mesh->positions.size(), Eigen::Vector3f::Zero());
  for (size_t t = 0; t + 2 < mesh->indices.size(); t += 3) {
    const std::uint32_t i0 = mesh->indices[t], i1 = mesh->indices[t + 1], i2 = mesh->indices[t + 2];
    // The unnormalised cross product is twice the area times the unit normal: area weighting.
    const Eigen::Vector3f n = (mesh->positions[i1] - mesh->positions[i0])
                                  .cross(mesh->positions[i2] - mesh->positions[i0]);
    sums[i0] += n;
    sums[i1] += n;
    sums[i2] += n;
  }
  for (Eigen::Vector3f& n : sums) {
    const float length = n.norm();
    n = length > 0.0f ? Eigen::Vector3f(n / length) : Eigen::Vector3f::Zero();
  }
  mesh->normals = std::move(sums);
}

TriangleMesh InflateMesh(const TriangleMesh& mesh, float margin, float weld_tolerance) {
  WeldResult weld = WeldPositions(mesh.positions, weld_tolerance);
  TriangleMesh out;
  out.base_color = mesh.base_color;
  out.indices.reserve(mesh.indices.size());
  for (size_t t = 0; t + 2 < mesh.indices.size(); t += 3) {
    const std::uint32_t a = weld.remap[mesh.indices[t]];
    const std::uint32_t b = weld.remap[mesh.indices[t + 1]];
    const std::uint32_t c = weld.remap[mesh.indices[t + 2]];
    if (a == b || b == c || a == c) continue;  // collapsed by the weld
    out.indices.insert(out.indices.end(), {a, b, c});
  }
  const size_t num_faces = out.num_triangles();
  std::vector<Eigen::Vector3f>& positions = weld.positions;

  std::vector<Eigen::Vector3f> face_normals(num_faces);
  std::vector<float> corner_angles(3 * num_faces);
  for (size_t f = 0; f < num_faces; ++f) {
    const std::uint32_t* v = &out.indices[3 * f];
    const Eigen::Vector3f cross =
        (positions[v[1]] - positions[v[0]]).cross(positions[v[2]] - positions[v[0]]);
    const float length = cross.norm();
    face_normals[f] = length > 0.0f ? Eigen::Vector3f(cross / length) : Eigen::Vector3f::Zero();
    for (int k = 0; k < 3; ++k) {
      corner_angles[3 * f + k] =
          AngleAt(positions[v[k]], positions[v[(k + 1) % 3]], positions[v[(k + 2) % 3]]);
    }
  }
  // Angle-weighted directions of the current vertices (the face fan's mean normal).
  auto directions_of = [&]() {
    std::vector<Eigen::Vector3f> sums(positions.size(), Eigen::Vector3f::Zero());
    for (size_t c = 0; c < out.indices.size(); ++c) {
      sums[out.indices[c]] += corner_angles[c] * face_normals[c / 3];
    }
    return sums;
  };

  // A vertex whose faces look to opposite sides (a zero-thickness plate drawn from both sides,
  // two sheets meeting at an edge) cannot move out along one direction: the normals cancel and
  // one side stays uncovered. Faces that look away from the vertex's direction get a copy of the
  // vertex of their own, so each side is inflated on its own.
  {
    std::vector<Eigen::Vector3f> sums = directions_of();
    std::vector<float> weights(positions.size(), 0.0f);
    std::vector<Eigen::Vector3f> heaviest(positions.size(), Eigen::Vector3f::Zero());
    std::vector<float> heaviest_weight(positions.size(), 0.0f);
    for (size_t c = 0; c < out.indices.size(); ++c) {
      const std::uint32_t v = out.indices[c];
      weights[v] += corner_angles[c];
      if (corner_angles[c] > heaviest_weight[v]) {
        heaviest_weight[v] = corner_angles[c];
        heaviest[v] = face_normals[c / 3];
      }
    }
    const size_t num_welded = positions.size();
    std::vector<std::int64_t> split(num_welded, -1);
    for (size_t c = 0; c < out.indices.size(); ++c) {
      const std::uint32_t v = out.indices[c];
      // Nearly cancelling sums have no meaningful direction; the heaviest face decides the side.
      const Eigen::Vector3f side = sums[v].norm() > 0.1f * weights[v] ? sums[v] : heaviest[v];
      if (side.dot(face_normals[c / 3]) >= 0.0f) continue;
      if (split[v] < 0) {
        split[v] = static_cast<std::int64_t>(positions.size());
        positions.push_back(positions[v]);
      }
      out.indices[c] = static_cast<std::uint32_t>(split[v]);
    }
  }

  std::vector<Eigen::Vector3f> directions = directions_of();
  for (Eigen::Vector3f& d : directions) {
    const float length = d.norm();
    d = length > 1e-12f ? Eigen::Vector3f(d / length) : Eigen::Vector3f::Zero();
  }
  // Moving a vertex by s along its direction d moves the plane of an adjacent face f by
  // s * (d . n_f); s = margin / min_f(d . n_f) gives every adjacent face at least `margin`.
  constexpr float kMinCosine = 0.25f;  // caps the push at 4 * margin at knife edges
  std::vector<float> min_cosine(positions.size(), 1.0f);
  for (size_t c = 0; c < out.indices.size(); ++c) {
    if (face_normals[c / 3].isZero()) continue;
    const std::uint32_t v = out.indices[c];
    min_cosine[v] = std::min(min_cosine[v], directions[v].dot(face_normals[c / 3]));
  }
  out.positions.resize(positions.size());
  for (size_t v = 0; v < positions.size(); ++v) {
    const float push = margin / std::max(min_cosine[v], kMinCosine);
    out.positions[v] = positions[v] + push * directions[v];
  }
  ComputeVertexNormals(&out);
  return out;
}

absl::Status AppendMesh(const TriangleMesh& part, const Eigen::Affine3f& to_from_part,
                        TriangleMesh* mesh) {
  if (part.positions.empty()) return absl::OkStatus();
  const bool mesh_empty = mesh->positions.empty();
  if (!mesh_empty && part.texture != mesh->texture) {
    return absl::InvalidArgumentError(
        "parts with different textures (or textured and untextured parts) cannot be merged into "
        "one mesh");
  }
  if (part.texture && part.uvs.size() != part.positions.size()) {
    return absl::InvalidArgumentError("a textured part has no texture coordinates");
  }

  // Untextured parts keep one colour per mesh: the area-weighted mean is what a viewer sees
  // from afar, and the first part's colour would be arbitrary.
  auto area_of = [](const TriangleMesh& m) {
    double area = 0.0;
    for (size_t t = 0; t + 2 < m.indices.size(); t += 3) {
      area += 0.5 * (m.positions[m.indices[t + 1]] - m.positions[m.indices[t]])
                        .cross(m.positions[m.indices[t + 2]] - m.positions[m.indices[t]])
                        .norm();
    }
    return area;
  };
  if (mesh_empty) {
    mesh->texture = part.texture;
    mesh->base_color = part.base_color;
  } else if (!part.texture) {
    const double a = area_of(*mesh);
    const double b = area_of(part);
    if (a + b > 0.0) {
      mesh->base_color =
          ((a * mesh->base_color.cast<double>() + b * part.base_color.cast<double>()) / (a + b))
              .cast<float>();
    }
  }

  // Normals: keep them only if every part brings its own; otherwise derive them for the part
  // that lacks them so that the merged mesh stays consistent.
  const bool want_normals = mesh_empty ? !part.normals.empty() : !mesh->normals.empty();
  TriangleMesh with_normals;
  const TriangleMesh* source = &part;
  if (want_normals && part.normals.size() != part.positions.size()) {
    with_normals = part;
    ComputeVertexNormals(&with_normals);
    source = &with_normals;
  }

  const auto offset = static_cast<std::uint32_t>(mesh->positions.size());
  const Eigen::Matrix3f normal_from_part = to_from_part.linear().inverse().transpose();
  const bool mirrored = to_from_part.linear().determinant() < 0.0f;
  for (const Eigen::Vector3f& p : source->positions) mesh->positions.push_back(to_from_part * p);
  if (want_normals) {
    for (const Eigen::Vector3f& normal : source->normals) {
      const Eigen::Vector3f transformed = normal_from_part * normal;
      const float length = transformed.norm();
      mesh->normals.push_back(length > 0.0f ? Eigen::Vector3f(transformed / length)
                                            : Eigen::Vector3f::Zero());
    }
  }
  if (source->texture) mesh->uvs.insert(mesh->uvs.end(), source->uvs.begin(), source->uvs.end());
  for (size_t t = 0; t + 2 < source->indices.size(); t += 3) {
    const std::uint32_t a = source->indices[t] + offset;
    const std::uint32_t b = source->indices[t + 1] + offset;
    const std::uint32_t c = source->indices[t + 2] + offset;
    // A mirror turns counter-clockwise into clockwise; swap two corners to keep faces outward.
    if (mirrored) {
      mesh->indices.insert(mesh->indices.end(), {a, c, b});
    } else {
      mesh->indices.insert(mesh->indices.end(), {a, b, c});
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<std::shared_ptr<const Texture>> TextureCache::Load(
    const std::filesystem::path& path) {
  std::error_code error;
  std::filesystem::path key = std::filesystem::weakly_canonical(path, error);
  if (error) key = path;
  if (auto it = textures_.find(key); it != textures_.end()) return it->second;
  if (!std::filesystem::is_regular_file(key)) {
    return absl::NotFoundError(absl::StrCat("texture not found: ", path.string()));
  }
  const cv::Mat bgr = cv::imread(key.string(), cv::IMREAD_COLOR);
  if (bgr.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("cannot decode texture ", path.string()));
  }
  auto texture = std::make_shared<Texture>();
  cv::cvtColor(bgr, texture->rgb, cv::COLOR_BGR2RGB);
  textures_.emplace(key, texture);
  return std::shared_ptr<const Texture>(texture);
}

absl::StatusOr<TriangleMesh> ReadMeshFile(const std::filesystem::path& path,
                                          TextureCache* textures) {
  const std::string name = path.string();
  if (!std::filesystem::is_regular_file(path)) {
    return absl::NotFoundError(absl::StrCat("mesh file not found: ", name));
  }
  Assimp::Importer importer;
  // assimp turns Z_UP COLLADA files to Y-up by default; URDF meshes are in their link frame.
  importer.SetPropertyBool(AI_CONFIG_IMPORT_COLLADA_IGNORE_UP_DIRECTION, true);
  importer.SetPropertyInteger(AI_CONFIG_PP_SBP_REMOVE,
                              aiPrimitiveType_POINT | aiPrimitiveType_LINE);
  const aiScene* scene = importer.ReadFile(
      name, aiProcess_Triangulate | aiProcess_JoinIdenticalVertices | aiProcess_SortByPType);
  if (scene == nullptr || scene->mRootNode == nullptr) {
    return absl::InvalidArgumentError(
        absl::StrCat("cannot read mesh file ", name, ": ", importer.GetErrorString()));
  }

  // One part per assimp mesh, in its node's frame, with its material's texture or colour.
  std::vector<TriangleMesh> parts(scene->mNumMeshes);
  // Parts naming the same embedded image must share one Texture, or they could not be merged.
  std::map<const aiTexture*, std::shared_ptr<const Texture>> embedded_textures;
  for (unsigned m = 0; m < scene->mNumMeshes; ++m) {
    const aiMesh& source = *scene->mMeshes[m];
    TriangleMesh& part = parts[m];
    part.positions.reserve(source.mNumVertices);
    for (unsigned v = 0; v < source.mNumVertices; ++v)
      part.positions.push_back(ToEigen(source.mVertices[v]));
    if (source.HasNormals()) {
      for (unsigned v = 0; v < source.mNumVertices; ++v)
        part.normals.push_back(ToEigen(source.mNormals[v]));
    }
    for (unsigned f = 0; f < source.mNumFaces; ++f) {
      const aiFace& face = source.mFaces[f];
      if (face.mNumIndices != 3) continue;
      part.indices.insert(part.indices.end(),
                          {face.mIndices[0], face.mIndices[1], face.mIndices[2]});
    }

    const aiMaterial* material = source.mMaterialIndex < scene->mNumMaterials
                                     ? scene->mMaterials[source.mMaterialIndex]
                                     : nullptr;
    if (material == nullptr) continue;
    aiColor3D diffuse(0.6f, 0.6f, 0.6f);
    if (material->Get(AI_MATKEY_COLOR_DIFFUSE, diffuse) == AI_SUCCESS) {
      part.base_color = Eigen::Vector3f(diffuse.r, diffuse.g, diffuse.b);
    }
    aiString texture_name;
    if (material->GetTexture(aiTextureType_DIFFUSE, 0, &texture_name) != AI_SUCCESS) continue;
    const std::string what = absl::StrCat(name, ": mesh '", source.mName.C_Str(), "' texture '",
                                          texture_name.C_Str(), "'");
    if (!source.HasTextureCoords(0)) {
      return absl::InvalidArgumentError(absl::StrCat(what, ": no texture coordinates"));
    }
    for (unsigned v = 0; v < source.mNumVertices; ++v) {
      part.uvs.emplace_back(source.mTextureCoords[0][v].x, source.mTextureCoords[0][v].y);
    }
    if (const aiTexture* embedded = scene->GetEmbeddedTexture(texture_name.C_Str())) {
      auto& decoded = embedded_textures[embedded];
      if (!decoded) {
        absl::StatusOr<std::shared_ptr<const Texture>> texture =
            DecodeEmbeddedTexture(*embedded, what);
        if (!texture.ok()) return texture.status();
        decoded = *std::move(texture);
      }
      part.texture = decoded;
      continue;
    }
    std::string file = texture_name.C_Str();
    if (absl::StartsWith(file, "file://")) file = file.substr(std::strlen("file://"));
    std::filesystem::path texture_path(file);
    if (texture_path.is_relative()) texture_path = path.parent_path() / texture_path;
    absl::StatusOr<std::shared_ptr<const Texture>> texture = textures->Load(texture_path);
    if (!texture.ok()) {
      return absl::Status(texture.status().code(),
                          absl::StrCat(what, ": ", texture.status().message()));
    }
    part.texture = *std::move(texture);
  }

  TriangleMesh mesh;
  absl::Status status;
  std::function<void(const aiNode&, const Eigen::Matrix4f&)> visit =
      [&](const aiNode& node, const Eigen::Matrix4f& file_from_parent) {
        const Eigen::Matrix4f file_from_node = file_from_parent * ToEigen(node.mTransformation);
        for (unsigned i = 0; i < node.mNumMeshes && status.ok(); ++i) {
          if (node.mMeshes[i] >= parts.size()) continue;
          status = AppendMesh(parts[node.mMeshes[i]], Eigen::Affine3f(file_from_node), &mesh);
          if (!status.ok()) {
            status = absl::InvalidArgumentError(
                absl::StrCat(name, ": node '", node.mName.C_Str(), "': ", status.message()));
          }
        }
        for (unsigned c = 0; c < node.mNumChildren && status.ok(); ++c) {
          visit(*node.mChildren[c], file_from_node);
        }
      };
  visit(*scene->mRootNode, Eigen::Matrix4f::Identity());
  if (!status.ok()) return status;
  if (mesh.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(name, ": no triangles"));
  }
  return mesh;
}

}  // namespace excaview::scene
