#include "scene/machine_scene.h"

#include <algorithm>

namespace excaview::scene {
namespace {

// Triangles are assigned to slices by centroid, and each slice's sphere bounds all three
// vertices of its triangles, so every triangle lies inside its slice's (convex) sphere.
std::vector<BoundingSphere> SliceSpheres(const TriangleMesh& mesh, int slices) {
  std::vector<BoundingSphere> spheres;
  if (mesh.num_triangles() == 0) return spheres;
  const Eigen::AlignedBox3f box = mesh.Bounds();
  int axis = 0;
  box.sizes().maxCoeff(&axis);
  const float lo = box.min()[axis];
  const float extent = std::max(box.sizes()[axis], 1e-6f);
  std::vector<std::vector<std::uint32_t>> members(slices);
  for (size_t t = 0; t < mesh.num_triangles(); ++t) {
    const Eigen::Vector3f centroid = (mesh.positions[mesh.indices[3 * t]] +
                                      mesh.positions[mesh.indices[3 * t + 1]] +
                                      mesh.positions[mesh.indices[3 * t + 2]]) / 3.0f;
    const int s = std::clamp(static_cast<int>((centroid[axis] - lo) / extent * slices), 0, slices - 1);
    members[s].push_back(static_cast<std::uint32_t>(t));
  }
  for (const auto& tris : members) {
    if (tris.empty()) continue;
    Eigen::AlignedBox3f slice_box;
    for (std::uint32_t t : tris)
      for (int k = 0; k < 3; ++k) slice_box.extend(mesh.positions[mesh.indices[3 * t + k]]);
    const Eigen::Vector3f center = slice_box.center();
    float r2 = 0.0f;
    for (std::uint32_t t : tris)
      for (int k = 0; k < 3; ++k)
        r2 = std::max(r2, (mesh.positions[mesh.indices[3 * t + k]] - center).squaredNorm());
    spheres.push_back({center, std::sqrt(r2) * 1.0001f + 1e-4f});
  }
  return spheres;
}

}  // namespace

MachineScenes::MachineScenes(std::shared_ptr<EmbreeDevice> device, const MachineModel& model,
                             int spheres_per_link)
    : device_(std::move(device)), model_(&model) {
  for (size_t i = 0; i < model.links().size(); ++i) {
    const MachineLink& link = model.links()[i];
    LinkScenes scenes;
    scenes.link_index = static_cast<int>(i);
    if (link.visual.num_triangles() > 0) {
      scenes.visual = device_->MakeTriangleScene(link.visual.positions, link.visual.indices);
    }
    if (link.occluder.num_triangles() > 0) {
      scenes.occluder = device_->MakeTriangleScene(link.occluder.positions, link.occluder.indices);
      scenes.occluder_spheres = SliceSpheres(link.occluder, spheres_per_link);
    }
    links_.push_back(std::move(scenes));
  }
}

std::vector<EmbreeDevice::Instance> MachineScenes::Instances(
    const std::vector<Eigen::Isometry3d>& upper_from_links, Representation representation,
    bool moving_only) const {
  std::vector<EmbreeDevice::Instance> instances;
  for (int link : InstanceLinks(representation, moving_only)) {
    const ScenePtr& child = representation == Representation::kVisual ? links_[link].visual
                                                                       : links_[link].occluder;
    instances.push_back({child.get(), upper_from_links[link]});
  }
  return instances;
}

std::vector<int> MachineScenes::InstanceLinks(Representation representation,
                                              bool moving_only) const {
  std::vector<int> out;
  for (const LinkScenes& l : links_) {
    const ScenePtr& child = representation == Representation::kVisual ? l.visual : l.occluder;
    if (!child) continue;
    if (moving_only && model_->links()[l.link_index].fixed_in_upper) continue;
    out.push_back(l.link_index);
  }
  return out;
}

}  // namespace excaview::scene
