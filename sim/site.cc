#include "sim/site.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <sstream>

namespace excaview::sim {
namespace {

struct Mesh {
  std::vector<Eigen::Vector3f> positions;
  std::vector<std::uint32_t> indices;
  void Quad(std::uint32_t a, std::uint32_t b, std::uint32_t c, std::uint32_t d) {
    indices.insert(indices.end(), {a, b, c, a, c, d});
  }
};

void AddBox(const BoxSpec& box, Mesh* mesh) {
  const std::uint32_t base = static_cast<std::uint32_t>(mesh->positions.size());
  const Eigen::Matrix3f rot = Eigen::AngleAxisf(static_cast<float>(box.yaw_rad), Eigen::Vector3f::UnitZ()).toRotationMatrix();
  for (int i = 0; i < 8; ++i) {
    const Eigen::Vector3f corner(((i & 1) ? 0.5f : -0.5f) * static_cast<float>(box.size.x()),
                                 ((i & 2) ? 0.5f : -0.5f) * static_cast<float>(box.size.y()),
                                 ((i & 4) ? 0.5f : -0.5f) * static_cast<float>(box.size.z()));
    mesh->positions.push_back(rot * corner + box.center.cast<float>());
  }
  mesh->Quad(base + 0, base + 2, base + 3, base + 1);  // bottom
  mesh->Quad(base + 4, base + 5, base + 7, base + 6);  // top
  mesh->Quad(base + 0, base + 1, base + 5, base + 4);
  mesh->Quad(base + 2, base + 6, base + 7, base + 3);
  mesh->Quad(base + 0, base + 4, base + 6, base + 2);
  mesh->Quad(base + 1, base + 3, base + 7, base + 5);
}

Mesh MakePipe(const SiteSpec& spec) {
  Mesh mesh;
  constexpr int kSegments = 48;
  const float r = static_cast<float>(spec.pipe_radius_m);
  const float half = static_cast<float>(spec.pipe_length_m) / 2;
  const Eigen::Matrix3f rot = Eigen::AngleAxisf(static_cast<float>(spec.pipe_yaw_rad), Eigen::Vector3f::UnitZ()).toRotationMatrix();
  const Eigen::Vector3f center(static_cast<float>(spec.pipe_center.x()), static_cast<float>(spec.pipe_center.y()), r);
  for (int s = 0; s < kSegments; ++s) {
    const float a = 2.0f * static_cast<float>(M_PI) * s / kSegments;
    for (float x : {-half, half}) mesh.positions.push_back(rot * Eigen::Vector3f(x, r * std::cos(a), r * std::sin(a)) + center);
  }
  for (int s = 0; s < kSegments; ++s) {
    const std::uint32_t a = 2 * s, b = 2 * ((s + 1) % kSegments);
    mesh.Quad(a, b, b + 1, a + 1);
  }
  // End caps as fans around their centres.
  for (int end = 0; end < 2; ++end) {
    const std::uint32_t c = static_cast<std::uint32_t>(mesh.positions.size());
    mesh.positions.push_back(rot * Eigen::Vector3f(end ? half : -half, 0, 0) + center);
    for (int s = 0; s < kSegments; ++s) {
      mesh.indices.insert(mesh.indices.end(), {c, static_cast<std::uint32_t>(2 * s + end),
                                               static_cast<std::uint32_t>(2 * ((s + 1) % kSegments) + end)});
    }
  }
  return mesh;
}

// The fine ground grid (with the pit) plus four large flat quads around it out to the horizon.
Mesh MakeGround(const SiteSpec& spec) {
  Mesh mesh;
  const double h = spec.detail_ground_half_size_m;
  const int n = static_cast<int>(std::ceil(2 * h / spec.detail_spacing_m));
  for (int j = 0; j <= n; ++j) {
    for (int i = 0; i <= n; ++i) {
      const double x = -h + 2 * h * i / n;
      const double y = -h + 2 * h * j / n;
      mesh.positions.emplace_back(static_cast<float>(x), static_cast<float>(y), static_cast<float>(-PitDepth(spec.pit, x, y)));
    }
  }
  for (int j = 0; j < n; ++j) {
    for (int i = 0; i < n; ++i) {
      const std::uint32_t a = j * (n + 1) + i;
      mesh.Quad(a, a + 1, a + n + 2, a + n + 1);
    }
  }
  const float H = static_cast<float>(spec.ground_half_size_m);
  const float g = static_cast<float>(h);
  auto rect = [&](float x0, float y0, float x1, float y1) {
    const std::uint32_t b = static_cast<std::uint32_t>(mesh.positions.size());
    mesh.positions.insert(mesh.positions.end(), {{x0, y0, 0}, {x1, y0, 0}, {x1, y1, 0}, {x0, y1, 0}});
    mesh.Quad(b, b + 1, b + 2, b + 3);
  };
  rect(-H, -H, H, -g);
  rect(-H, g, H, H);
  rect(-H, -g, -g, g);
  rect(g, -g, H, g);
  return mesh;
}

// Integer lattice hash -> [0, 1).
float Hash(int x, int y, int seed) {
  std::uint32_t h = static_cast<std::uint32_t>(x) * 0x8da6b343u ^ static_cast<std::uint32_t>(y) * 0xd8163841u ^
                    static_cast<std::uint32_t>(seed) * 0xcb1ab31fu;
  h ^= h >> 13;
  h *= 0x5bd1e995u;
  h ^= h >> 15;
  return (h & 0xFFFFFF) / 16777216.0f;
}

// Smoothly interpolated value noise in [0, 1) with unit lattice spacing.
float ValueNoise(float x, float y, int seed) {
  const float fx = std::floor(x), fy = std::floor(y);
  const int ix = static_cast<int>(fx), iy = static_cast<int>(fy);
  float tx = x - fx, ty = y - fy;
  tx = tx * tx * (3 - 2 * tx);
  ty = ty * ty * (3 - 2 * ty);
  const float a = Hash(ix, iy, seed), b = Hash(ix + 1, iy, seed);
  const float c = Hash(ix, iy + 1, seed), d = Hash(ix + 1, iy + 1, seed);
  return (a + (b - a) * tx) + ((c + (d - c) * tx) - (a + (b - a) * tx)) * ty;
}

// Octaves of value noise, each faded out once its wavelength nears the pixel footprint.
float FilteredNoise(float x, float y, float footprint_m, int seed) {
  // wavelength (m), amplitude: most energy is at coarse scales, a little at 1-2 cm.
  static constexpr float kOctaves[][2] = {{3.0f, 0.30f}, {0.8f, 0.22f}, {0.25f, 0.18f},
                                          {0.08f, 0.14f}, {0.03f, 0.10f}, {0.012f, 0.06f}};
  float sum = 0.0f, weight_sum = 0.0f;
  int k = 0;
  for (const auto& o : kOctaves) {
    const float fade = std::clamp(o[0] / (2.0f * std::max(footprint_m, 1e-5f)) - 1.0f, 0.0f, 1.0f);
    const float v = fade > 0.0f ? ValueNoise(x / o[0], y / o[0], seed + 17 * k) : 0.5f;
    sum += o[1] * (fade * v + (1.0f - fade) * 0.5f);
    weight_sum += o[1];
    ++k;
  }
  return sum / weight_sum;
}

// Box-filtered 1D square wave: the share of [p - w/2, p + w/2] (in squares) on even squares.
float FilteredEven(float p, float w) {
  auto integral = [](float t) {
    const float period = std::floor(t / 2.0f);
    return period + std::min((t - 2.0f * period), 1.0f);
  };
  if (w < 1e-6f) return (static_cast<long>(std::floor(p)) % 2 == 0) ? 1.0f : 0.0f;
  return (integral(p + 0.5f * w) - integral(p - 0.5f * w)) / w;
}

}  // namespace

double PitDepth(const PitSpec& pit, double x, double y) {
  // A rounded-rectangle bowl: flat floor, cosine walls of width `wall_m`.
  const double dx = std::abs(x - pit.center.x()) - (pit.half_extent.x() - pit.wall_m);
  const double dy = std::abs(y - pit.center.y()) - (pit.half_extent.y() - pit.wall_m);
  const double outside = std::hypot(std::max(dx, 0.0), std::max(dy, 0.0));
  if (outside >= pit.wall_m) return 0.0;
  return pit.depth_m * 0.5 * (1.0 + std::cos(M_PI * outside / pit.wall_m));
}

Eigen::AlignedBox2d PitFloorFootprint(const PitSpec& pit) {
  // PitDepth is the full depth exactly where both distances past the floor's edges are <= 0.
  const Eigen::Vector2d half = pit.half_extent - Eigen::Vector2d::Constant(pit.wall_m);
  return Eigen::AlignedBox2d(pit.center - half, pit.center + half);
}

SiteSpec SiteSpec::Default() {
  SiteSpec s;
  const Eigen::Vector3f yellow(0.85f, 0.62f, 0.10f), grey(0.45f, 0.45f, 0.47f), dark(0.12f, 0.12f, 0.13f);
  // Dump truck to the machine's right, parallel to x.
  s.boxes.push_back({"truck_chassis", {1.5, -7.5, 0.9}, {7.5, 2.4, 0.6}, 0.0, dark});
  s.boxes.push_back({"truck_bed", {0.5, -7.5, 2.2}, {5.2, 2.5, 1.6}, 0.0, yellow});
  s.boxes.push_back({"truck_cab", {4.3, -7.5, 2.2}, {1.8, 2.4, 2.2}, 0.0, Eigen::Vector3f(0.75f, 0.55f, 0.1f)});
  for (double x : {-1.5, 0.5, 4.3})
    for (double y : {-8.6, -6.4}) s.boxes.push_back({"truck_wheel", {x, y, 0.55}, {1.1, 0.4, 1.1}, 0.0, dark});
  // A person in a high-visibility vest, behind-left of the machine.
  s.boxes.push_back({"person_legs", {-3.5, 5.0, 0.45}, {0.3, 0.4, 0.9}, 0.3, Eigen::Vector3f(0.1f, 0.12f, 0.35f)});
  s.boxes.push_back({"person_torso", {-3.5, 5.0, 1.2}, {0.3, 0.5, 0.6}, 0.3, Eigen::Vector3f(0.95f, 0.45f, 0.05f)});
  s.boxes.push_back({"person_head", {-3.5, 5.0, 1.62}, {0.22, 0.2, 0.24}, 0.3, Eigen::Vector3f(0.8f, 0.6f, 0.5f)});
  // Far walls: a square enclosure, beyond the dome's ground disk.
  for (int side = 0; side < 4; ++side) {
    const double a = side * M_PI / 2;
    s.boxes.push_back({"wall", {26.0 * std::cos(a), 26.0 * std::sin(a), 4.0}, {1.0, 54.0, 8.0}, a, grey});
  }
  return s;
}

std::string SiteSpec::ToJson() const {
  std::ostringstream o;
  o.precision(6);
  o << "{\n  \"frame\": \"base (ground plane z = 0, origin under the swing axis, x forward, y left, metres)\",\n";
  o << "  \"cloth\": {\"center\": [" << cloth.center.x() << ", " << cloth.center.y() << "], \"rows\": " << cloth.rows
    << ", \"cols\": " << cloth.cols << ", \"square_m\": " << cloth.square_m
    << ", \"rows_along\": \"x\", \"cols_along\": \"y\"},\n";
  o << "  \"pit\": {\"center\": [" << pit.center.x() << ", " << pit.center.y() << "], \"half_extent\": ["
    << pit.half_extent.x() << ", " << pit.half_extent.y() << "], \"depth_m\": " << pit.depth_m
    << ", \"wall_m\": " << pit.wall_m << "},\n";
  o << "  \"pipe\": {\"center\": [" << pipe_center.x() << ", " << pipe_center.y() << "], \"yaw_rad\": " << pipe_yaw_rad
    << ", \"radius_m\": " << pipe_radius_m << ", \"length_m\": " << pipe_length_m << "},\n";
  o << "  \"obstacles\": [\n";
  for (size_t i = 0; i < boxes.size(); ++i) {
    const BoxSpec& b = boxes[i];
    o << "    {\"name\": \"" << b.name << "\", \"center\": [" << b.center.x() << ", " << b.center.y() << ", "
      << b.center.z() << "], \"size\": [" << b.size.x() << ", " << b.size.y() << ", " << b.size.z()
      << "], \"yaw_rad\": " << b.yaw_rad << "}" << (i + 1 < boxes.size() ? "," : "") << "\n";
  }
  o << "  ]\n}\n";
  return o.str();
}

Site::Site(std::shared_ptr<scene::EmbreeDevice> device, SiteSpec spec) : device_(std::move(device)), spec_(std::move(spec)) {
  const Mesh ground = MakeGround(spec_);
  Mesh boxes;
  for (const BoxSpec& b : spec_.boxes) AddBox(b, &boxes);
  const Mesh pipe = MakePipe(spec_);
  geometries_ = {{Material::kGround, Eigen::Vector3f::Ones()},
                 {Material::kBox, Eigen::Vector3f::Ones()},
                 {Material::kPipe, Eigen::Vector3f(0.25f, 0.35f, 0.6f)}};
  box_albedo_.clear();
  for (const BoxSpec& b : spec_.boxes) box_albedo_.push_back(b.albedo);
  scene_ = device_->MakeTriangleScene({{&ground.positions, &ground.indices},
                                       {&boxes.positions, &boxes.indices},
                                       {&pipe.positions, &pipe.indices}});
}

Eigen::Vector3f Site::SunDirection() { return Eigen::Vector3f(0.35f, 0.25f, 0.9f).normalized(); }

float Site::Lighting(const Eigen::Vector3f& n) { return 0.45f + 0.55f * std::max(0.0f, n.dot(SunDirection())); }

Eigen::Vector3f Site::GroundAlbedo(float x, float y, float footprint_m) const {
  for (const GroundDecal& decal : spec_.decals) {
    float albedo = 0.0f;
    if (decal.Sample(x, y, footprint_m, &albedo)) return Eigen::Vector3f::Constant(albedo);
  }
  const ClothSpec& cloth = spec_.cloth;
  const float cx = static_cast<float>(cloth.center.x()), cy = static_cast<float>(cloth.center.y());
  const float sq = static_cast<float>(cloth.square_m);
  const float half_x = 0.5f * cloth.rows * sq, half_y = 0.5f * cloth.cols * sq;
  const float border = 0.5f * sq;
  const float lx = x - cx, ly = y - cy;
  if (std::abs(lx) <= half_x + border && std::abs(ly) <= half_y + border) {
    if (std::abs(lx) > half_x || std::abs(ly) > half_y) return Eigen::Vector3f(0.9f, 0.9f, 0.88f);  // white border
    const float w = footprint_m / sq;
    const float ex = FilteredEven((lx + half_x) / sq, w);
    const float ey = FilteredEven((ly + half_y) / sq, w);
    const float dark = ex * ey + (1 - ex) * (1 - ey);  // square (0, 0) is dark
    return Eigen::Vector3f::Constant(0.9f - 0.8f * dark);
  }
  const float n = FilteredNoise(x, y, footprint_m, 1);
  const float m = FilteredNoise(x + 100.0f, y - 50.0f, std::max(footprint_m, 0.2f), 2);
  // Soil: brown with greyer gravel patches; contrast 2.2x around the mean.
  const Eigen::Vector3f soil(0.52f, 0.40f, 0.28f), gravel(0.50f, 0.49f, 0.46f);
  const Eigen::Vector3f base = soil + (gravel - soil) * std::clamp((m - 0.4f) * 3.0f, 0.0f, 1.0f);
  const float depth = static_cast<float>(PitDepth(spec_.pit, x, y));
  const float wet = 1.0f - 0.35f * depth / static_cast<float>(spec_.pit.depth_m);
  return base * (0.35f + 1.3f * n) * wet;
}

Eigen::Vector3f Site::Shade(unsigned geom_id, unsigned prim, const Eigen::Vector3f& p, const Eigen::Vector3f& n,
                            float footprint_m) const {
  Eigen::Vector3f albedo = Eigen::Vector3f::Constant(0.5f);
  switch (geometries_.at(geom_id).material) {
    case Material::kGround:
      albedo = GroundAlbedo(p.x(), p.y(), footprint_m);
      break;
    case Material::kBox: {
      const Eigen::Vector3f base = box_albedo_.at(prim / 12);
      albedo = base * (0.85f + 0.3f * FilteredNoise(p.x() + p.z(), p.y() - p.z(), footprint_m, 7));
      break;
    }
    case Material::kPipe:
      albedo = geometries_[geom_id].albedo * (0.8f + 0.4f * FilteredNoise(p.x() * 2, p.y() * 2 + p.z(), footprint_m, 9));
      break;
  }
  return (albedo * Lighting(n) * 255.0f).cwiseMin(255.0f);
}

}  // namespace excaview::sim
