// Writes a depth mesh to a file other tools open (MeshLab, Blender, CloudCompare, viewers of
// glTF), through assimp's exporters.
//
// What this module promises:
//  - The format follows the file's extension: .ply (ASCII PLY: the binary PLY of Debian's
//    assimp 5.2 does not read back correctly), .glb (binary glTF 2.0),
//    .gltf (glTF 2.0 JSON, its binary buffer beside it as FILE.bin), .obj (Wavefront, positions and faces only:
//    OBJ has no standard vertex colours). Any other extension is InvalidArgument naming the
//    ones that work.
//  - Positions are in the `base` frame, metres (x forward, y left, z up at swing 0; z is the
//    height above the ground plane), with the vertex colours of the RGB-D colour image. Only
//    the vertices the kept triangles use are written, renumbered in grid order.
//  - A mesh without triangles is FailedPrecondition; a file that cannot be written is an error
//    naming it, and no partial file is left under that name (.ply, .glb, .obj are written to a
//    temporary name and renamed).
#pragma once

#include <filesystem>

#include "absl/status/status.h"
#include "scene/depth_mesh.h"

namespace excaview::scene {

absl::Status ExportDepthMesh(const DepthMesh& mesh, const std::filesystem::path& path);

// The extension check alone, for a tool to refuse a bad name before its long work.
absl::Status CheckMeshExportPath(const std::filesystem::path& path);

}  // namespace excaview::scene
