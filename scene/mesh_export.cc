#include "scene/mesh_export.h"

#include <memory>
#include <string>
#include <system_error>
#include <vector>

#include <assimp/Exporter.hpp>
#include <assimp/scene.h>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"

namespace excaview::scene {
namespace {

// assimp's exporter id for an extension, or null.
const char* FormatFor(const std::string& ext) {
  if (ext == ".ply") return "ply";
  if (ext == ".glb") return "glb2";
  if (ext == ".gltf") return "gltf2";
  if (ext == ".obj") return "objnomtl";
  return nullptr;
}

}  // namespace

absl::Status CheckMeshExportPath(const std::filesystem::path& path) {
  const std::string ext = absl::AsciiStrToLower(path.extension().string());
  if (FormatFor(ext) == nullptr) {
    return absl::InvalidArgumentError(absl::StrCat(path.string(), ": unknown mesh format '", ext,
                                                   "' (use .ply, .glb, .gltf or .obj)"));
  }
  return absl::OkStatus();
}

absl::Status ExportDepthMesh(const DepthMesh& mesh, const std::filesystem::path& path) {
  if (auto s = CheckMeshExportPath(path); !s.ok()) return s;
  const std::string ext = absl::AsciiStrToLower(path.extension().string());
  const char* format = FormatFor(ext);
  if (mesh.triangle_count() == 0) {
    return absl::FailedPreconditionError(absl::StrCat(path.string(), ": the depth mesh has no triangles to write"));
  }

  // Compact: the vertices the triangles use, in grid order.
  std::vector<std::int64_t> remap(mesh.vertex_count(), -1);
  for (std::uint32_t k : mesh.indices) remap[k] = 0;
  unsigned used = 0;
  for (std::int64_t& r : remap) {
    if (r == 0) r = used++;
  }
  std::vector<Eigen::Vector3f> in_base;
  mesh.PositionsInBase(&in_base);

  // The scene owns what it points to and frees it with delete / delete[] (aiScene's destructor).
  auto scene = std::make_unique<aiScene>();
  scene->mRootNode = new aiNode("depth_mesh");
  scene->mRootNode->mNumMeshes = 1;
  scene->mRootNode->mMeshes = new unsigned[1]{0};
  scene->mNumMaterials = 1;
  scene->mMaterials = new aiMaterial*[1]{new aiMaterial()};
  scene->mNumMeshes = 1;
  aiMesh* out = new aiMesh();
  scene->mMeshes = new aiMesh*[1]{out};
  out->mName = "depth_mesh";
  out->mMaterialIndex = 0;
  out->mPrimitiveTypes = aiPrimitiveType_TRIANGLE;
  out->mNumVertices = used;
  out->mVertices = new aiVector3D[used];
  out->mColors[0] = new aiColor4D[used];
  for (size_t k = 0; k < remap.size(); ++k) {
    if (remap[k] < 0) continue;
    const Eigen::Vector3f& p = in_base[k];
    out->mVertices[remap[k]] = aiVector3D(p.x(), p.y(), p.z());
    const auto& c = mesh.rgb[k];
    out->mColors[0][remap[k]] = aiColor4D(c[0] / 255.0f, c[1] / 255.0f, c[2] / 255.0f, 1.0f);
  }
  const unsigned faces = static_cast<unsigned>(mesh.triangle_count());
  out->mNumFaces = faces;
  out->mFaces = new aiFace[faces];
  for (unsigned f = 0; f < faces; ++f) {
    aiFace& face = out->mFaces[f];
    face.mNumIndices = 3;
    face.mIndices = new unsigned[3];
    for (int i = 0; i < 3; ++i) face.mIndices[i] = static_cast<unsigned>(remap[mesh.indices[3 * f + i]]);
  }

  // Written next to the target and renamed over it, so a reader never sees half a file. A
  // .gltf names its buffer file after itself, so it is written in place.
  const bool in_place = ext == ".gltf";
  const std::filesystem::path target = in_place ? path : std::filesystem::path(path.string() + ".partial");
  Assimp::Exporter exporter;
  std::error_code ec;
  if (exporter.Export(scene.get(), format, target.string()) != AI_SUCCESS) {
    std::filesystem::remove(target, ec);
    return absl::UnavailableError(absl::StrCat(path.string(), ": cannot write the mesh: ", exporter.GetErrorString()));
  }
  if (!in_place) {
    std::filesystem::rename(target, path, ec);
    if (ec) {
      std::filesystem::remove(target, ec);
      return absl::UnavailableError(absl::StrCat(path.string(), ": cannot write the mesh: ", ec.message()));
    }
  }
  return absl::OkStatus();
}

}  // namespace excaview::scene
