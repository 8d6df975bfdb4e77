#include "scene/machine_scene.h"

#include <algorithm>

namespace excaview::scene {
namespace {

// The hull is cut into a grid of roughly cubic cells (about `cells` of them, more along the
// longer axes): a long boom gets a row of small spheres, the wide crawler a grid, so each
// sphere's cone seen from a nearby camera stays narrow. Triangles are assigned to cells by
// centroid and each cell's sphere bounds all three vertices of its triangles, so every triangle
// lies inside its cell's (convex) sphere.
std::vector<BoundingSphere> CellSpheres(const TriangleMesh& mesh, int cells) {
  std::vector<BoundingSphere> spheres;
  if (mesh.num_triangles() == 0) return spheres;
  const Eigen::AlignedBox3f box = mesh.Bounds();
  const Eigen::Vector3f extent = box.sizes().cwiseMax(1e-3f);
  const float edge = std::cbrt(extent.prod() / static_cast<float>(cells));
  Eigen::Vector3i n;
  for (int k = 0; k < 3; ++k) n[k] = std::max(1, static_cast<int>(std::lround(extent[k] / edge)));
  // Flat or thin parts round some axes to 1 cell: spend the budget on the others.
  while (n.prod() < cells / 2) {
    int k = 0;
    (extent.array() / n.cast<float>().array()).maxCoeff(&k);
    ++n[k];
  }
  std::vector<std::vector<std::uint32_t>> members(n.prod());
  for (size_t t = 0; t < mesh.num_triangles(); ++t) {
    const Eigen::Vector3f centroid = (mesh.positions[mesh.indices[3 * t]] +
                                      mesh.positions[mesh.indices[3 * t + 1]] +
                                      mesh.positions[mesh.indices[3 * t + 2]]) / 3.0f;
    int cell = 0;
    for (int k = 2; k >= 0; --k) {
      const int i = std::clamp(static_cast<int>((centroid[k] - box.min()[k]) / extent[k] * n[k]), 0, n[k] - 1);
      cell = cell * n[k] + i;
    }
    members[cell].push_back(static_cast<std::uint32_t>(t));
  }
  for (const auto& tris : members) {
    if (tris.empty()) continue;
    Eigen::AlignedBox3f cell_box;
    for (std::uint32_t t : tris)
      for (int k = 0; k < 3; ++k) cell_box.extend(mesh.positions[mesh.indices[3 * t + k]]);
    const Eigen::Vector3f center = cell_box.center();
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
    if (link.visual.num_triangles() > 0) scenes.visual_spheres = CellSpheres(link.visual, spheres_per_link);
    if (link.occluder.num_triangles() > 0) {
      scenes.occluder = device_->MakeTriangleScene(link.occluder.positions, link.occluder.indices);
      scenes.occluder_spheres = CellSpheres(link.occluder, spheres_per_link);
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

std::vector<BoundingSphere> MachineScenes::PosedSpheres(const std::vector<Eigen::Isometry3d>& upper_from_links,
                                                       Representation representation, bool moving_only) const {
  std::vector<BoundingSphere> out;
  for (int link : InstanceLinks(representation, moving_only)) {
    const Eigen::Isometry3f upper_from_link = upper_from_links[link].cast<float>();
    const auto& spheres = representation == Representation::kVisual ? links_[link].visual_spheres
                                                                     : links_[link].occluder_spheres;
    for (const BoundingSphere& s : spheres) out.push_back({upper_from_link * s.center, s.radius});
  }
  return out;
}

}  // namespace excaview::scene
