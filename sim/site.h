// The simulated dig site: true 3D geometry and materials in the `base` frame.
//
// Everything here is real geometry traced by Embree, never the dome: textured ground with an
// excavated pit, a checkerboard calibration cloth, a dump truck, a standing person, a pipe and
// far walls. Materials are view-independent (albedo times a fixed sun, no shadows, no specular)
// so that every camera and every ground-truth view sees a surface point in the same colour.
// Textures are procedural and filtered by the ray's footprint, so the finest detail (about
// 1 cm) fades out where a pixel covers more than it instead of aliasing.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "scene/embree_device.h"
#include "sim/planar_texture.h"

namespace excaview::sim {

struct ClothSpec {
  Eigen::Vector2d center{4.0, 4.5};  // base frame, on the ground
  int rows = 6;                       // squares along x
  int cols = 8;                       // squares along y
  double square_m = 0.30;
};

struct PitSpec {
  Eigen::Vector2d center{6.8, 0.0};
  Eigen::Vector2d half_extent{1.6, 1.3};  // floor plus walls, along x and y
  double depth_m = 0.9;
  double wall_m = 0.6;  // horizontal width of the sloped rim
};

struct BoxSpec {
  std::string name;
  Eigen::Vector3d center;  // base frame
  Eigen::Vector3d size;
  double yaw_rad = 0.0;
  Eigen::Vector3f albedo;  // 0..1
};

struct SiteSpec {
  ClothSpec cloth;
  PitSpec pit;
  std::vector<BoxSpec> boxes;  // dump truck parts, person, walls
  // Pipe: a cylinder lying on the ground.
  Eigen::Vector2d pipe_center{-5.5, -4.0};
  double pipe_yaw_rad = 0.4;
  double pipe_radius_m = 0.35;
  double pipe_length_m = 5.0;
  double ground_half_size_m = 80.0;
  double detail_ground_half_size_m = 11.0;  // the fine ground grid (holds the pit)
  double detail_spacing_m = 0.05;
  // Flat patterns lying on the ground (calibration markers, boards): grey albedo that replaces
  // the ground's and the cloth's where a decal lies; the first decal that covers a point wins.
  std::vector<GroundDecal> decals;

  static SiteSpec Default();
  // The site as JSON (cloth, pit, obstacles), for --describe-site and the docs.
  std::string ToJson() const;
};

// Pit depth below the ground plane at (x, y) in the base frame (0 outside the pit): the true
// ground surface is z = -PitDepth(x, y).
double PitDepth(const PitSpec& pit, double x, double y);
// The pit's flat floor, at z = -pit.depth_m: the box (base frame, x and y) inside the walls.
Eigen::AlignedBox2d PitFloorFootprint(const PitSpec& pit);

enum class Material : unsigned { kGround = 0, kBox = 1, kPipe = 2 };

class Site {
 public:
  Site(std::shared_ptr<scene::EmbreeDevice> device, SiteSpec spec);

  RTCScene scene() const { return scene_.get(); }
  const SiteSpec& spec() const { return spec_; }

  // Lit colour (0..255 per channel) of the site surface hit at `p` (base frame) on geometry
  // `geom_id`, primitive `prim`, with shading normal `n` and pixel footprint `footprint_m`.
  Eigen::Vector3f Shade(unsigned geom_id, unsigned prim, const Eigen::Vector3f& p,
                        const Eigen::Vector3f& n, float footprint_m) const;
  // Ground albedo (0..1) including the cloth: exposed for the fidelity tests.
  Eigen::Vector3f GroundAlbedo(float x, float y, float footprint_m) const;

  // The fixed sun: lighting is albedo * (ambient + diffuse * max(0, n.sun)).
  static Eigen::Vector3f SunDirection();
  static float Lighting(const Eigen::Vector3f& n);

 private:
  struct GeometryInfo {
    Material material;
    Eigen::Vector3f albedo;
  };
  std::shared_ptr<scene::EmbreeDevice> device_;
  SiteSpec spec_;
  scene::ScenePtr scene_;
  std::vector<GeometryInfo> geometries_;
  std::vector<Eigen::Vector3f> box_albedo_;  // per box (12 triangles each)
};

}  // namespace excaview::sim
