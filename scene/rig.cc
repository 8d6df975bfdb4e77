#include "scene/rig.h"

#include <cstdio>
#include <fstream>
#include <set>

#include <yaml-cpp/yaml.h>

#include "absl/strings/str_cat.h"
#include "calib/calib_io.h"
#include "calib/rigid.h"

namespace excaview::scene {
namespace {

namespace fs = std::filesystem;

std::string Where(const fs::path& file, const YAML::Node& node) {
  const YAML::Mark mark = node.Mark();
  if (mark.line < 0) return file.string();
  return absl::StrCat(file.string(), ":", mark.line + 1);
}

absl::Status Unknown(const fs::path& file, const YAML::Node& map, const std::set<std::string>& allowed,
                     const std::string& section) {
  for (const auto& kv : map) {
    const std::string key = kv.first.as<std::string>();
    if (!allowed.count(key)) {
      return absl::InvalidArgumentError(
          absl::StrCat(Where(file, kv.first), ": unknown key '", key, "' in ", section));
    }
  }
  return absl::OkStatus();
}

template <typename T>
absl::StatusOr<T> Get(const fs::path& file, const YAML::Node& map, const std::string& key,
                      const std::string& section) {
  const YAML::Node node = map[key];
  if (!node) {
    return absl::InvalidArgumentError(
        absl::StrCat(Where(file, map), ": missing '", key, "' in ", section));
  }
  try {
    return node.as<T>();
  } catch (const YAML::Exception&) {
    return absl::InvalidArgumentError(
        absl::StrCat(Where(file, node), ": '", key, "' in ", section, " has the wrong type"));
  }
}

template <typename T>
absl::Status GetOptional(const fs::path& file, const YAML::Node& map, const std::string& key,
                         const std::string& section, T* out) {
  if (!map[key]) return absl::OkStatus();
  auto value = Get<T>(file, map, key, section);
  if (!value.ok()) return value.status();
  *out = *value;
  return absl::OkStatus();
}

absl::StatusOr<Eigen::Vector3d> GetVector3(const fs::path& file, const YAML::Node& map,
                                           const std::string& key, const std::string& section) {
  auto v = Get<std::vector<double>>(file, map, key, section);
  if (!v.ok()) return v.status();
  if (v->size() != 3) {
    return absl::InvalidArgumentError(
        absl::StrCat(Where(file, map[key]), ": '", key, "' needs 3 numbers, got ", v->size()));
  }
  return Eigen::Vector3d((*v)[0], (*v)[1], (*v)[2]);
}

absl::StatusOr<Eigen::Isometry3d> ParsePose(const fs::path& file, const YAML::Node& node,
                                            const std::string& section) {
  if (!node.IsMap()) {
    return absl::InvalidArgumentError(absl::StrCat(Where(file, node), ": ", section,
                                                   " must be a map {xyz: [...], rpy_deg: [...]}"));
  }
  if (auto s = Unknown(file, node, {"xyz", "rpy_deg"}, section); !s.ok()) return s;
  auto xyz = GetVector3(file, node, "xyz", section);
  if (!xyz.ok()) return xyz.status();
  auto rpy = GetVector3(file, node, "rpy_deg", section);
  if (!rpy.ok()) return rpy.status();
  return calib::IsometryFromXyzRpy(*xyz, *rpy * (M_PI / 180.0));
}

// `pinhole: {fx, fy, cx, cy, width, height}` inside `node` (project pixel convention).
absl::StatusOr<calib::PinholeModel> ParsePinhole(const fs::path& file, const YAML::Node& node, const std::string& section) {
  const YAML::Node p = node["pinhole"];
  if (!p || !p.IsMap()) return absl::InvalidArgumentError(absl::StrCat(Where(file, node), ": ", section, ": pinhole camera needs 'pinhole: {fx, fy, cx, cy, width, height}'"));
  if (auto s = Unknown(file, p, {"fx", "fy", "cx", "cy", "width", "height"}, section + ".pinhole"); !s.ok()) return s;
  calib::PinholeModel m;
  auto fx = Get<double>(file, p, "fx", section); if (!fx.ok()) return fx.status();
  auto fy = Get<double>(file, p, "fy", section); if (!fy.ok()) return fy.status();
  auto cx = Get<double>(file, p, "cx", section); if (!cx.ok()) return cx.status();
  auto cy = Get<double>(file, p, "cy", section); if (!cy.ok()) return cy.status();
  auto w = Get<int>(file, p, "width", section); if (!w.ok()) return w.status();
  auto h = Get<int>(file, p, "height", section); if (!h.ok()) return h.status();
  m.fx = *fx; m.fy = *fy; m.cx = *cx; m.cy = *cy; m.width = *w; m.height = *h;
  if (!(m.fx > 0 && m.fy > 0 && m.width > 0 && m.height > 0)) return absl::InvalidArgumentError(absl::StrCat(Where(file, p), ": pinhole needs positive fx, fy, width, height"));
  return m;
}

absl::StatusOr<RigCamera> ParseCamera(const fs::path& file, const YAML::Node& node, size_t index) {
  const std::string section = absl::StrCat("cameras[", index, "]");
  if (!node.IsMap()) return absl::InvalidArgumentError(absl::StrCat(Where(file, node), ": ", section, " must be a map"));
  if (auto s = Unknown(file, node, {"id", "model", "file", "upper_from_cam", "max_incidence_deg", "pinhole"}, section); !s.ok()) return s;
  RigCamera cam;
  auto id = Get<std::string>(file, node, "id", section);
  if (!id.ok()) return id.status();
  cam.id = *id;
  auto kind = Get<std::string>(file, node, "model", section);
  if (!kind.ok()) return kind.status();
  cam.model_kind = *kind;
  const fs::path dir = file.parent_path();
  if (cam.model_kind == "ocam" || cam.model_kind == "opencv_fisheye") {
    auto rel = Get<std::string>(file, node, "file", section);
    if (!rel.ok()) return rel.status();
    cam.model_file = fs::absolute(dir / *rel).lexically_normal();
    if (cam.model_kind == "ocam") {
      auto m = calib::ReadOCamCalib(cam.model_file);
      if (!m.ok()) return absl::InvalidArgumentError(absl::StrCat(Where(file, node["file"]), ": camera '", cam.id, "': ", m.status().message()));
      double max_deg = 0.0;
      if (auto s = GetOptional(file, node, "max_incidence_deg", section, &max_deg); !s.ok()) return s;
      if (max_deg > 0.0) m->max_incidence_rad = max_deg * M_PI / 180.0;
      cam.model = *m;
    } else {
      auto m = calib::ReadOpenCvFisheyeYaml(cam.model_file);
      if (!m.ok()) return absl::InvalidArgumentError(absl::StrCat(Where(file, node["file"]), ": camera '", cam.id, "': ", m.status().message()));
      double max_deg = 0.0;
      if (auto s = GetOptional(file, node, "max_incidence_deg", section, &max_deg); !s.ok()) return s;
      if (max_deg > 0.0) m->max_incidence_rad = max_deg * M_PI / 180.0;
      cam.model = *m;
    }
  } else if (cam.model_kind == "pinhole") {
    auto m = ParsePinhole(file, node, section);
    if (!m.ok()) return m.status();
    cam.model = *m;
  } else {
    return absl::InvalidArgumentError(absl::StrCat(Where(file, node["model"]), ": unknown camera model '", cam.model_kind, "' (ocam, opencv_fisheye or pinhole)"));
  }
  if (!node["upper_from_cam"]) return absl::InvalidArgumentError(absl::StrCat(Where(file, node), ": camera '", cam.id, "' has no upper_from_cam"));
  auto pose = ParsePose(file, node["upper_from_cam"], section + ".upper_from_cam");
  if (!pose.ok()) return pose.status();
  cam.upper_from_cam = *pose;
  return cam;
}

// The optional `rgbd` section: the depth sensor on the arm (docs/RIG.md).
absl::StatusOr<RgbdSensor> ParseRgbd(const fs::path& file, const YAML::Node& node) {
  const std::string section = "rgbd";
  if (!node.IsMap()) return absl::InvalidArgumentError(absl::StrCat(Where(file, node), ": rgbd must be a map"));
  if (auto s = Unknown(file, node, {"id", "link", "arm_from_sensor", "pinhole", "rate_hz", "depth_range_m", "mesh"}, section); !s.ok()) return s;
  RgbdSensor sensor;
  if (auto s = GetOptional(file, node, "id", section, &sensor.id); !s.ok()) return s;
  if (auto s = GetOptional(file, node, "link", section, &sensor.link); !s.ok()) return s;
  if (!node["arm_from_sensor"]) return absl::InvalidArgumentError(absl::StrCat(Where(file, node), ": rgbd has no arm_from_sensor"));
  auto pose = ParsePose(file, node["arm_from_sensor"], "rgbd.arm_from_sensor");
  if (!pose.ok()) return pose.status();
  sensor.link_from_sensor = *pose;
  auto intrinsics = ParsePinhole(file, node, section);
  if (!intrinsics.ok()) return intrinsics.status();
  sensor.intrinsics = *intrinsics;
  if (auto s = GetOptional(file, node, "rate_hz", section, &sensor.rate_hz); !s.ok()) return s;
  if (node["depth_range_m"]) {
    auto range = Get<std::vector<double>>(file, node, "depth_range_m", section);
    if (!range.ok()) return range.status();
    if (range->size() != 2) return absl::InvalidArgumentError(absl::StrCat(Where(file, node["depth_range_m"]), ": 'depth_range_m' needs 2 numbers [min, max], got ", range->size()));
    sensor.min_depth_m = (*range)[0];
    sensor.max_depth_m = (*range)[1];
  }
  if (const YAML::Node mesh = node["mesh"]) {
    if (!mesh.IsMap()) return absl::InvalidArgumentError(absl::StrCat(Where(file, mesh), ": rgbd.mesh must be a map"));
    if (auto s = Unknown(file, mesh, {"step", "jump_abs_m", "jump_rel_per_px", "max_joint_skew_ms", "keep_ms"}, "rgbd.mesh"); !s.ok()) return s;
    DepthMeshOptions& m = sensor.mesh;
    if (auto s = GetOptional(file, mesh, "step", "rgbd.mesh", &m.step); !s.ok()) return s;
    if (auto s = GetOptional(file, mesh, "jump_abs_m", "rgbd.mesh", &m.jump_abs_m); !s.ok()) return s;
    if (auto s = GetOptional(file, mesh, "jump_rel_per_px", "rgbd.mesh", &m.jump_rel_per_px); !s.ok()) return s;
    double skew_ms = m.max_joint_skew_s * 1e3, keep_ms = m.keep_s * 1e3;
    if (auto s = GetOptional(file, mesh, "max_joint_skew_ms", "rgbd.mesh", &skew_ms); !s.ok()) return s;
    if (auto s = GetOptional(file, mesh, "keep_ms", "rgbd.mesh", &keep_ms); !s.ok()) return s;
    m.max_joint_skew_s = skew_ms * 1e-3;
    m.keep_s = keep_ms * 1e-3;
  }
  if (auto s = ValidateRgbdSensor(sensor); !s.ok()) return absl::InvalidArgumentError(absl::StrCat(Where(file, node), ": ", s.message()));
  return sensor;
}

}  // namespace

int Rig::FindCamera(const std::string& id) const {
  for (size_t i = 0; i < cameras.size(); ++i)
    if (cameras[i].id == id) return static_cast<int>(i);
  return -1;
}

absl::StatusOr<Rig> ReadRig(const fs::path& path) {
  YAML::Node root;
  try {
    if (!fs::exists(path)) return absl::NotFoundError(absl::StrCat("rig file not found: ", path.string()));
    root = YAML::LoadFile(path.string());
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(path.string(), ":", e.mark.line + 1, ": ", e.msg));
  }
  if (!root.IsMap()) return absl::InvalidArgumentError(absl::StrCat(path.string(), ": a rig file is a YAML map"));
  if (auto s = Unknown(path, root, {"machine", "dome", "blend", "cameras", "rgbd"}, "rig"); !s.ok()) return s;

  Rig rig;
  rig.path = fs::absolute(path).lexically_normal();
  const fs::path dir = rig.path.parent_path();

  // Without `machine` the rig has none (machine.urdf stays empty); the defaults of the other
  // machine options are then unused.
  if (const YAML::Node machine = root["machine"]) {
    if (!machine.IsMap()) return absl::InvalidArgumentError(absl::StrCat(Where(path, machine), ": 'machine' must be a map"));
    if (auto s = Unknown(path, machine, {"urdf", "package_dirs", "swing_joint", "occluder_margin_m", "limit_tolerance_rad"}, "machine"); !s.ok()) return s;
    auto urdf = Get<std::string>(path, machine, "urdf", "machine");
    if (!urdf.ok()) return urdf.status();
    rig.machine.urdf = (dir / *urdf).lexically_normal();
    std::vector<std::string> package_dirs;
    if (auto s = GetOptional(path, machine, "package_dirs", "machine", &package_dirs); !s.ok()) return s;
    for (const auto& p : package_dirs) rig.machine.package_dirs.push_back((dir / p).lexically_normal());
    if (auto s = GetOptional(path, machine, "swing_joint", "machine", &rig.machine.swing_joint); !s.ok()) return s;
    if (auto s = GetOptional(path, machine, "occluder_margin_m", "machine", &rig.machine.occluder_margin_m); !s.ok()) return s;
    if (auto s = GetOptional(path, machine, "limit_tolerance_rad", "machine", &rig.machine.limit_tolerance_rad); !s.ok()) return s;
    if (!(rig.machine.occluder_margin_m >= 0.0f && rig.machine.occluder_margin_m < 2.0f))
      return absl::InvalidArgumentError(absl::StrCat(Where(path, machine), ": occluder_margin_m must be in [0, 2) m"));
  }

  if (const YAML::Node dome = root["dome"]) {
    if (auto s = Unknown(path, dome, {"ground_radius_m", "radius_m", "target_vertices", "ground_share", "outer_ratio", "occlusion_below_ground_m"}, "dome"); !s.ok()) return s;
    if (auto s = GetOptional(path, dome, "occlusion_below_ground_m", "dome", &rig.dome.occlusion_below_ground_m); !s.ok()) return s;
    if (auto s = GetOptional(path, dome, "ground_radius_m", "dome", &rig.dome.ground_radius_m); !s.ok()) return s;
    if (auto s = GetOptional(path, dome, "radius_m", "dome", &rig.dome.radius_m); !s.ok()) return s;
    if (auto s = GetOptional(path, dome, "target_vertices", "dome", &rig.dome.target_vertices); !s.ok()) return s;
    if (auto s = GetOptional(path, dome, "ground_share", "dome", &rig.dome.ground_share); !s.ok()) return s;
    if (auto s = GetOptional(path, dome, "outer_ratio", "dome", &rig.dome.outer_ratio); !s.ok()) return s;
  }
  if (const YAML::Node blend = root["blend"]) {
    if (auto s = Unknown(path, blend, {"theta_th_deg"}, "blend"); !s.ok()) return s;
    double deg = rig.blend.theta_th_rad * 180.0 / M_PI;
    if (auto s = GetOptional(path, blend, "theta_th_deg", "blend", &deg); !s.ok()) return s;
    if (!(deg > 0.0 && deg < 90.0)) return absl::InvalidArgumentError(absl::StrCat(Where(path, blend), ": theta_th_deg must be in (0, 90)"));
    rig.blend.theta_th_rad = deg * M_PI / 180.0;
  }

  const YAML::Node cameras = root["cameras"];
  if (!cameras || !cameras.IsSequence() || cameras.size() == 0)
    return absl::InvalidArgumentError(absl::StrCat(Where(path, root), ": 'cameras' must be a non-empty list"));
  if (cameras.size() > kMaxCameras)
    return absl::InvalidArgumentError(absl::StrCat(Where(path, cameras), ": at most ", kMaxCameras, " cameras, got ", cameras.size()));
  for (size_t i = 0; i < cameras.size(); ++i) {
    auto cam = ParseCamera(rig.path, cameras[i], i);
    if (!cam.ok()) return cam.status();
    if (rig.FindCamera(cam->id) >= 0)
      return absl::InvalidArgumentError(absl::StrCat(Where(path, cameras[i]), ": duplicate camera id '", cam->id, "'"));
    rig.cameras.push_back(std::move(*cam));
  }
  if (const YAML::Node rgbd = root["rgbd"]) {
    if (!rig.has_machine()) return absl::InvalidArgumentError(absl::StrCat(Where(path, rgbd), ": an rgbd sensor sits on a machine link, but the rig has no 'machine'"));
    auto sensor = ParseRgbd(rig.path, rgbd);
    if (!sensor.ok()) return sensor.status();
    rig.rgbd = std::move(*sensor);
  }
  return rig;
}

// Numbers as short as they round-trip to the precision that matters for a rig (12 digits), so
// the file stays readable (2.55, not 2.5499999999999998).
static std::string Num(double v) {
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%.12g", v == 0.0 ? 0.0 : v);
  return buffer;
}

absl::Status WriteRig(const Rig& rig, const fs::path& path) {
  const fs::path dir = fs::absolute(path).parent_path();
  auto rel = [&](const fs::path& p) { return fs::relative(p, dir).generic_string(); };
  YAML::Emitter out;
  out << YAML::BeginMap;
  if (rig.has_machine()) {
    out << YAML::Key << "machine" << YAML::Value << YAML::BeginMap;
    out << YAML::Key << "urdf" << YAML::Value << rel(rig.machine.urdf);
    out << YAML::Key << "package_dirs" << YAML::Value << YAML::Flow << YAML::BeginSeq;
    for (const auto& p : rig.machine.package_dirs) out << rel(p);
    out << YAML::EndSeq;
    out << YAML::Key << "swing_joint" << YAML::Value << rig.machine.swing_joint;
    out << YAML::Key << "occluder_margin_m" << YAML::Value << Num(std::round(rig.machine.occluder_margin_m * 1e6) / 1e6);
    // Keys at their defaults are left out (the files stay as short as written by hand), any
    // other value is kept: a rig read and written back loses nothing.
    const decltype(rig.machine) machine_defaults{};
    if (rig.machine.limit_tolerance_rad != machine_defaults.limit_tolerance_rad) {
      out << YAML::Key << "limit_tolerance_rad" << YAML::Value << Num(rig.machine.limit_tolerance_rad);
    }
    out << YAML::EndMap;
  }
  const DomeOptions dome_defaults;
  out << YAML::Key << "dome" << YAML::Value << YAML::Flow << YAML::BeginMap
      << YAML::Key << "ground_radius_m" << YAML::Value << Num(rig.dome.ground_radius_m)
      << YAML::Key << "radius_m" << YAML::Value << Num(rig.dome.radius_m)
      << YAML::Key << "target_vertices" << YAML::Value << rig.dome.target_vertices;
  if (rig.dome.ground_share != dome_defaults.ground_share) {
    out << YAML::Key << "ground_share" << YAML::Value << Num(rig.dome.ground_share);
  }
  if (rig.dome.outer_ratio != dome_defaults.outer_ratio) {
    out << YAML::Key << "outer_ratio" << YAML::Value << Num(rig.dome.outer_ratio);
  }
  if (rig.dome.occlusion_below_ground_m != dome_defaults.occlusion_below_ground_m) {
    out << YAML::Key << "occlusion_below_ground_m" << YAML::Value << Num(rig.dome.occlusion_below_ground_m);
  }
  out << YAML::EndMap;
  out << YAML::Key << "blend" << YAML::Value << YAML::Flow << YAML::BeginMap
      << YAML::Key << "theta_th_deg" << YAML::Value << Num(rig.blend.theta_th_rad * 180.0 / M_PI) << YAML::EndMap;
  out << YAML::Key << "cameras" << YAML::Value << YAML::BeginSeq;
  for (const RigCamera& cam : rig.cameras) {
    out << YAML::BeginMap;
    out << YAML::Key << "id" << YAML::Value << cam.id;
    out << YAML::Key << "model" << YAML::Value << cam.model_kind;
    if (!cam.model_file.empty()) out << YAML::Key << "file" << YAML::Value << rel(cam.model_file);
    if (cam.model_kind != "pinhole") {
      // The field of view is not part of the model files; keep it explicit.
      out << YAML::Key << "max_incidence_deg" << YAML::Value << Num(cam.model.MaxIncidenceRad() * 180.0 / M_PI);
    }
    if (const auto* p = std::get_if<calib::PinholeModel>(&cam.model.variant())) {
      out << YAML::Key << "pinhole" << YAML::Value << YAML::Flow << YAML::BeginMap
          << YAML::Key << "fx" << YAML::Value << Num(p->fx) << YAML::Key << "fy" << YAML::Value << Num(p->fy)
          << YAML::Key << "cx" << YAML::Value << Num(p->cx) << YAML::Key << "cy" << YAML::Value << Num(p->cy)
          << YAML::Key << "width" << YAML::Value << p->width << YAML::Key << "height" << YAML::Value << p->height
          << YAML::EndMap;
    }
    const Eigen::Vector3d xyz = cam.upper_from_cam.translation();
    const Eigen::Vector3d rpy = calib::RpyFromRotation(cam.upper_from_cam.linear()) * (180.0 / M_PI);
    out << YAML::Key << "upper_from_cam" << YAML::Value << YAML::Flow << YAML::BeginMap
        << YAML::Key << "xyz" << YAML::Value << YAML::BeginSeq << Num(xyz.x()) << Num(xyz.y()) << Num(xyz.z()) << YAML::EndSeq
        << YAML::Key << "rpy_deg" << YAML::Value << YAML::BeginSeq << Num(rpy.x()) << Num(rpy.y()) << Num(rpy.z()) << YAML::EndSeq
        << YAML::EndMap;
    out << YAML::EndMap;
  }
  out << YAML::EndSeq;
  if (rig.rgbd) {
    const RgbdSensor& r = *rig.rgbd;
    const calib::PinholeModel& p = r.intrinsics;
    const Eigen::Vector3d xyz = r.link_from_sensor.translation();
    const Eigen::Vector3d rpy = calib::RpyFromRotation(r.link_from_sensor.linear()) * (180.0 / M_PI);
    out << YAML::Key << "rgbd" << YAML::Value << YAML::BeginMap;
    out << YAML::Key << "id" << YAML::Value << r.id;
    out << YAML::Key << "link" << YAML::Value << r.link;
    out << YAML::Key << "arm_from_sensor" << YAML::Value << YAML::Flow << YAML::BeginMap
        << YAML::Key << "xyz" << YAML::Value << YAML::BeginSeq << Num(xyz.x()) << Num(xyz.y()) << Num(xyz.z()) << YAML::EndSeq
        << YAML::Key << "rpy_deg" << YAML::Value << YAML::BeginSeq << Num(rpy.x()) << Num(rpy.y()) << Num(rpy.z()) << YAML::EndSeq
        << YAML::EndMap;
    out << YAML::Key << "pinhole" << YAML::Value << YAML::Flow << YAML::BeginMap
        << YAML::Key << "fx" << YAML::Value << Num(p.fx) << YAML::Key << "fy" << YAML::Value << Num(p.fy)
        << YAML::Key << "cx" << YAML::Value << Num(p.cx) << YAML::Key << "cy" << YAML::Value << Num(p.cy)
        << YAML::Key << "width" << YAML::Value << p.width << YAML::Key << "height" << YAML::Value << p.height
        << YAML::EndMap;
    out << YAML::Key << "rate_hz" << YAML::Value << Num(r.rate_hz);
    out << YAML::Key << "depth_range_m" << YAML::Value << YAML::Flow << YAML::BeginSeq << Num(r.min_depth_m)
        << Num(r.max_depth_m) << YAML::EndSeq;
    out << YAML::Key << "mesh" << YAML::Value << YAML::Flow << YAML::BeginMap
        << YAML::Key << "step" << YAML::Value << r.mesh.step
        << YAML::Key << "jump_abs_m" << YAML::Value << Num(r.mesh.jump_abs_m)
        << YAML::Key << "jump_rel_per_px" << YAML::Value << Num(r.mesh.jump_rel_per_px)
        << YAML::Key << "max_joint_skew_ms" << YAML::Value << Num(r.mesh.max_joint_skew_s * 1e3)
        << YAML::Key << "keep_ms" << YAML::Value << Num(r.mesh.keep_s * 1e3) << YAML::EndMap;
    out << YAML::EndMap;
  }
  out << YAML::EndMap;
  std::ofstream f(path);
  if (!f) return absl::PermissionDeniedError(absl::StrCat("cannot write rig file ", path.string()));
  f << "# excaview rig file: see docs/RIG.md\n" << out.c_str() << "\n";
  return f.good() ? absl::OkStatus() : absl::DataLossError(absl::StrCat("write failed: ", path.string()));
}

}  // namespace excaview::scene
