// The machine in Embree: each link's visual mesh and occluder hull as its own child scene,
// built once; a pose only changes the transforms of instances in a fresh top-level scene.
#pragma once

#include <memory>
#include <vector>

#include <Eigen/Geometry>

#include "scene/embree_device.h"
#include "scene/machine_model.h"

namespace excaview::scene {

// A sphere bounding part of a link's occluder hull, in the link frame. A link gets several,
// one per cell of a grid over its bounds, so that its silhouette's angular bounds are tight
// enough to cull most occlusion rays (a single sphere around a 6 m boom would keep them all).
struct BoundingSphere {
  Eigen::Vector3f center;
  float radius;
};

struct LinkScenes {
  int link_index = -1;   // into MachineModel::links()
  ScenePtr visual;       // null when the link has no mesh
  ScenePtr occluder;     // null when the link has no mesh
  std::vector<BoundingSphere> occluder_spheres;
  std::vector<BoundingSphere> visual_spheres;  // the same for the visual mesh
};

class MachineScenes {
 public:
  MachineScenes(std::shared_ptr<EmbreeDevice> device, const MachineModel& model,
                int spheres_per_link = 12);

  const std::vector<LinkScenes>& links() const { return links_; }
  const MachineModel& model() const { return *model_; }
  EmbreeDevice& device() const { return *device_; }

  // Instances for the posed links of one representation. `moving_only` skips links fixed in
  // the upper frame (their occlusion is baked into the dome-camera map once).
  enum class Representation { kVisual, kOccluder };
  std::vector<EmbreeDevice::Instance> Instances(const std::vector<Eigen::Isometry3d>& upper_from_links,
                                                Representation representation,
                                                bool moving_only) const;
  // For each instance returned by Instances() with the same arguments: its link index.
  std::vector<int> InstanceLinks(Representation representation, bool moving_only) const;
  // The bounding spheres of the same links, posed in the upper frame.
  std::vector<BoundingSphere> PosedSpheres(const std::vector<Eigen::Isometry3d>& upper_from_links,
                                           Representation representation, bool moving_only) const;

 private:
  std::shared_ptr<EmbreeDevice> device_;
  const MachineModel* model_;
  std::vector<LinkScenes> links_;
};

}  // namespace excaview::scene
