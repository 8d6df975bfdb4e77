// excaview-render: renders one frame offline, from the simulator or from image files.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "scene/image_io.h"
#include "scene/mesh_export.h"
#include "scene/renderer.h"
#include "scene/rgbd_updater.h"
#include "sim/sim_rig.h"
#include "sim/simulator.h"
#include "tools/cli_args.h"

namespace excaview::tools {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

constexpr char kUsage[] = R"(excaview-render: render one arbitrary-viewpoint frame offline.

Input (one of):
  --sim                      the built-in simulated excavator and dig site
    --time T                 time in the digging cycle, seconds (default 4)
    --sim-no-machine         cameras see through the machine (reference for arm removal)
    --truth with-machine|without-machine
                             write the simulator's ground truth for the view instead
    --save-cameras DIR       also write the simulated fisheye images into DIR
  --rig FILE                 rig file (default with --sim: assets/sim_rig/rig.yaml)
  --images A,B,...           one image per rig camera, in the rig's order (without --sim)
  --joints N=V,...           joint angles in radians, e.g. swing_joint=0,boom_joint=-0.5,...
                             (without --sim; joints not given take the middle of their range)
  --depth FILE               the rig's RGB-D depth image: 16-bit PNG or TIFF, millimetres,
                             0 = no return (without --sim; the rig needs an rgbd section)
  --depth-colour FILE        its registered colour image (default: grey)

View:
  --view PRESET              birdseye (default), rear, left, right, front-high, operator
  --pose x,y,z,roll,pitch,yaw  explicit pinhole view in the base frame (m, rad), looking
                             along the pose's x axis (REP-103 body)
  --fov DEG                  horizontal field of view for --pose (default 90)
  --scale M                  metres per pixel of the orthographic birdseye (default 0.01)
  --size WxH                 output size (default 1280x720, at most 4096x4096)

Rendering:
  --mode proposed|conventional   arm removal on (default) or off
  --arm solid|ghost|hidden       how the machine model is drawn (default solid)
  --dome-sampling cameras|texture
                             dome colours straight from the cameras per pixel (default,
                             exact) or through the dome texture, as the daemon draws them
  --depth-layers LIST        how the RGB-D depth mesh is drawn: any of surface, wireframe,
                             points (comma-separated), or none (default surface,wireframe)
  --legend                   draw the height colour map's scale with the wireframe
  --height-range M           the colour map's ends, +-M metres (default 1)
  --export-mesh FILE         also write the frame's depth mesh in the base frame: .ply, .glb,
                             .gltf or .obj (opens in MeshLab, Blender)
  -o FILE                    output .png or .jpg (default excaview.png)
  --quality Q                JPEG quality (default 90)

Other:
  --describe-site            print the simulated site (cloth, pit, obstacles) as JSON
  --help                     this text
)";

absl::StatusOr<scene::JointAngles> ParseJoints(const std::string& text, const scene::MachineModel& machine) {
  scene::JointAngles angles = machine.NeutralPose();
  if (text.empty()) return angles;
  for (const std::string& item : std::vector<std::string>(absl::StrSplit(text, ','))) {
    const std::vector<std::string> kv = absl::StrSplit(item, '=');
    double v = 0.0;
    if (kv.size() != 2 || !absl::SimpleAtod(kv[1], &v)) {
      return absl::InvalidArgumentError(absl::StrCat("--joints: expected NAME=RADIANS, got '", item, "'"));
    }
    angles[kv[0]] = v;
  }
  return angles;
}

absl::StatusOr<scene::VirtualCamera> MakeView(const CliArgs& args) {
  auto size = args.GetSize("size", 1280, 720);
  if (!size.ok()) return size.status();
  auto scale = args.GetDouble("scale", 0.01);
  if (!scale.ok()) return scale.status();
  if (args.Has("pose")) {
    if (args.Has("view")) return absl::InvalidArgumentError("--view and --pose exclude each other");
    auto pose = args.GetDoubles("pose", 6);
    if (!pose.ok()) return pose.status();
    auto fov = args.GetDouble("fov", 90.0);
    if (!fov.ok()) return fov.status();
    scene::VirtualCamera view;
    view.projection = scene::Projection::kPinhole;
    view.frame = scene::ViewFrame::kBase;
    view.width = size->first;
    view.height = size->second;
    view.horizontal_fov_deg = *fov;
    const auto& p = *pose;
    view.parent_from_view = scene::OpticalFromBodyPose({p[0], p[1], p[2]}, {p[3], p[4], p[5]});
    if (auto s = view.Validate(); !s.ok()) return s;
    return view;
  }
  return scene::ViewPreset(args.Get("view", "birdseye"), size->first, size->second, *scale);
}

double Ms(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double, std::milli>(b - a).count(); }

absl::Status Run(int argc, char** argv) {
  auto parsed = CliArgs::Parse(argc, argv,
                               {"time", "truth", "save-cameras", "rig", "images", "joints", "view", "pose", "fov",
                                "scale", "size", "mode", "arm", "o", "quality", "depth", "depth-colour",
                                "depth-layers", "height-range", "export-mesh", "dome-sampling"},
                               {"sim", "sim-no-machine", "describe-site", "help", "h", "legend"});
  if (!parsed.ok()) return parsed.status();
  const CliArgs& args = *parsed;
  if (args.Has("help") || args.Has("h")) {
    std::cout << kUsage;
    return absl::OkStatus();
  }
  if (args.Has("describe-site")) {
    std::cout << sim::SiteSpec::Default().ToJson();
    return absl::OkStatus();
  }
  if (!args.positional().empty()) return absl::InvalidArgumentError(absl::StrCat("unexpected argument '", args.positional()[0], "'"));

  const bool use_sim = args.Has("sim");
  for (const char* sim_only : {"time", "sim-no-machine", "truth", "save-cameras"}) {
    if (!use_sim && args.Has(sim_only)) return absl::InvalidArgumentError(absl::StrCat("--", sim_only, " needs --sim"));
  }
  if (use_sim && (args.Has("images") || args.Has("joints") || args.Has("depth") || args.Has("depth-colour"))) {
    return absl::InvalidArgumentError("--images, --joints and --depth are for real data; --sim makes its own");
  }
  if (args.Has("depth-colour") && !args.Has("depth")) return absl::InvalidArgumentError("--depth-colour needs --depth");
  scene::RenderOptions options;
  const std::string mode = args.Get("mode", "proposed");
  if (mode == "proposed") options.mode = scene::RenderMode::kProposed;
  else if (mode == "conventional") options.mode = scene::RenderMode::kConventional;
  else return absl::InvalidArgumentError(absl::StrCat("--mode: proposed or conventional, got '", mode, "'"));
  const std::string arm = args.Get("arm", "solid");
  if (arm == "solid") options.arm = scene::ArmStyle::kSolid;
  else if (arm == "ghost") options.arm = scene::ArmStyle::kGhost;
  else if (arm == "hidden") options.arm = scene::ArmStyle::kHidden;
  else return absl::InvalidArgumentError(absl::StrCat("--arm: solid, ghost or hidden, got '", arm, "'"));
  const std::string sampling = args.Get("dome-sampling", "cameras");
  if (sampling == "cameras") options.dome = scene::DomeSampling::kCameras;
  else if (sampling == "texture") options.dome = scene::DomeSampling::kTexture;
  else return absl::InvalidArgumentError(absl::StrCat("--dome-sampling: cameras or texture, got '", sampling, "'"));
  options.depth.layers = 0;
  for (const std::string& layer : std::vector<std::string>(absl::StrSplit(args.Get("depth-layers", "surface,wireframe"), ','))) {
    if (layer == "surface") options.depth.layers |= scene::kDepthSurface;
    else if (layer == "wireframe") options.depth.layers |= scene::kDepthWireframe;
    else if (layer == "points") options.depth.layers |= scene::kDepthPoints;
    else if (layer != "none") {
      return absl::InvalidArgumentError(
          absl::StrCat("--depth-layers: any of surface, wireframe, points, or none; got '", layer, "'"));
    }
  }
  options.depth_legend = args.Has("legend");
  auto range = args.GetDouble("height-range", 1.0);
  if (!range.ok()) return range.status();
  if (!(*range > 0.0 && *range <= 100.0)) {
    return absl::InvalidArgumentError(absl::StrCat("--height-range: metres in (0, 100], got ", *range));
  }
  options.depth.height_range_m = static_cast<float>(*range);
  if (args.Has("export-mesh")) {
    if (auto s = scene::CheckMeshExportPath(args.Get("export-mesh")); !s.ok()) return s;
  }
  auto quality = args.GetDouble("quality", 90);
  if (!quality.ok()) return quality.status();
  const fs::path output = args.Get("o", "excaview.png");
  auto view = MakeView(args);
  if (!view.ok()) return view.status();

  const Clock::time_point t0 = Clock::now();
  std::string rig_path = args.Get("rig");
  if (rig_path.empty()) {
    if (!use_sim) return absl::InvalidArgumentError("--rig FILE is required without --sim");
    rig_path = (sim::DefaultAssetsDir() / "sim_rig/rig.yaml").string();
  }
  auto rig = scene::ReadRig(rig_path);
  if (!rig.ok()) return rig.status();
  auto device = scene::EmbreeDevice::Create();
  if (!device.ok()) return device.status();

  std::unique_ptr<sim::Simulator> simulator;
  scene::JointAngles angles;
  std::vector<cv::Mat> images;
  if (use_sim) {
    auto time = args.GetDouble("time", 4.0);
    if (!time.ok()) return time.status();
    auto s = sim::Simulator::Create(*rig, *device);
    if (!s.ok()) return s.status();
    simulator = std::move(*s);
    angles = sim::DiggingCycle::At(*time);
    if (args.Has("truth")) {
      const std::string truth = args.Get("truth");
      if (truth != "with-machine" && truth != "without-machine")
        return absl::InvalidArgumentError(absl::StrCat("--truth: with-machine or without-machine, got '", truth, "'"));
      auto image = simulator->RenderTruth(*view, angles, truth == "with-machine");
      if (!image.ok()) return image.status();
      if (auto w = scene::WriteImage(output, *image, static_cast<int>(*quality)); !w.ok()) return w;
      std::fprintf(stderr, "truth (%s) at t=%.2f s written to %s (%.0f ms)\n", truth.c_str(), *time, output.c_str(),
                   Ms(t0, Clock::now()));
      return absl::OkStatus();
    }
    std::fprintf(stderr, "simulating %zu cameras at t=%.2f s ...\n", rig->cameras.size(), *time);
    auto rendered = simulator->RenderCameras(
        angles, args.Has("sim-no-machine") ? sim::MachineVisibility::kInvisible : sim::MachineVisibility::kVisible);
    if (!rendered.ok()) return rendered.status();
    images = std::move(*rendered);
    if (args.Has("save-cameras")) {
      const fs::path dir = args.Get("save-cameras");
      std::error_code ec;
      fs::create_directories(dir, ec);
      for (size_t c = 0; c < images.size(); ++c) {
        if (auto w = scene::WriteImage(dir / (rig->cameras[c].id + ".jpg"), images[c], 92); !w.ok()) return w;
      }
      std::fprintf(stderr, "camera images written to %s/\n", dir.c_str());
    }
  } else {
    const std::vector<std::string> files = absl::StrSplit(args.Get("images"), ',', absl::SkipEmpty());
    if (files.size() != rig->cameras.size()) {
      return absl::InvalidArgumentError(absl::StrCat("--images: the rig has ", rig->cameras.size(), " cameras (",
                                                     [&] { std::vector<std::string> ids; for (auto& c : rig->cameras) ids.push_back(c.id); return absl::StrJoin(ids, ", "); }(),
                                                     "), got ", files.size(), " images"));
    }
    for (const std::string& f : files) {
      auto image = scene::ReadImage(f);
      if (!image.ok()) return image.status();
      images.push_back(std::move(*image));
    }
  }
  const Clock::time_point t1 = Clock::now();
  std::fprintf(stderr, "building dome (%d vertices) and camera map ...\n", rig->dome.target_vertices);
  scene::RendererOptions renderer_options;
  renderer_options.dome_texture = options.dome == scene::DomeSampling::kTexture;
  auto renderer = scene::Renderer::Create(*rig, *device, renderer_options);
  if (!renderer.ok()) return renderer.status();
  if (!use_sim) {
    auto parsed_angles = ParseJoints(args.Get("joints"), (*renderer)->machine());
    if (!parsed_angles.ok()) return parsed_angles.status();
    angles = *parsed_angles;
  }
  // The RGB-D frame: simulated, or read from files; then its mesh, posed like the cameras.
  std::shared_ptr<const scene::DepthMeshFrame> depth_mesh;
  const bool want_depth = args.Has("depth") || args.Has("export-mesh") || (use_sim && options.depth.layers != 0);
  if (want_depth && rig->rgbd) {
    scene::RgbdFrame rgbd;
    if (use_sim) {
      std::fprintf(stderr, "simulating RGB-D sensor '%s' ...\n", rig->rgbd->id.c_str());
      auto f = simulator->RenderRgbd(*rig->rgbd, angles, sim::DepthNoiseModel{});
      if (!f.ok()) return f.status();
      rgbd = std::move(*f);
    } else if (args.Has("depth")) {
      auto f = scene::ReadRgbdFiles(*rig->rgbd, args.Get("depth"), args.Get("depth-colour"));
      if (!f.ok()) return f.status();
      rgbd = std::move(*f);
    }
    if (!rgbd.depth_mm.empty()) {
      auto updater = scene::DepthMeshUpdater::Create(*device, (*renderer)->machine(), *rig->rgbd);
      if (!updater.ok()) return updater.status();
      if (auto s = (*updater)->Update(rgbd, angles, rgbd.capture_us); !s.ok()) {
        return absl::InvalidArgumentError(absl::StrCat("RGB-D frame: ", s.message()));
      }
      depth_mesh = (*updater)->Current(rgbd.capture_us);
    }
  } else if (args.Has("depth") || args.Has("export-mesh")) {
    return absl::InvalidArgumentError(absl::StrCat("--depth and --export-mesh need a rig with an rgbd section; ",
                                                   rig_path, " has none"));
  }
  if (depth_mesh && args.Has("export-mesh")) {
    const fs::path mesh_path = args.Get("export-mesh");
    if (auto s = scene::ExportDepthMesh(depth_mesh->mesh, mesh_path); !s.ok()) return s;
    std::fprintf(stderr, "depth mesh (%zu vertices with a return, %zu triangles, base frame) written to %s\n",
                 depth_mesh->mesh.valid_vertex_count(), depth_mesh->mesh.triangle_count(), mesh_path.c_str());
  }

  const Clock::time_point t2 = Clock::now();
  auto frame = (*renderer)->PrepareFrame(angles, std::move(images), 0xFF, depth_mesh);
  if (!frame.ok()) return frame.status();
  const Clock::time_point t3 = Clock::now();
  cv::Mat out;
  (*renderer)->Render(**frame, *view, options, &out);
  const Clock::time_point t4 = Clock::now();
  if (auto w = scene::WriteImage(output, out, static_cast<int>(*quality)); !w.ok()) return w;
  std::fprintf(stderr,
               "%s written (%dx%d, %s, arm %s). inputs %.0f ms, setup %.0f ms, frame %.1f ms "
               "(%llu occlusion rays of %llu pairs), render %.1f ms\n",
               output.c_str(), view->width, view->height, mode.c_str(), arm.c_str(), Ms(t0, t1), Ms(t1, t2), Ms(t2, t3),
               static_cast<unsigned long long>((*frame)->occlusion.rays_cast),
               static_cast<unsigned long long>((*frame)->occlusion.candidate_vertices), Ms(t3, t4));
  return absl::OkStatus();
}

}  // namespace
}  // namespace excaview::tools

int main(int argc, char** argv) {
  return excaview::tools::ReportAndExit("excaview-render", excaview::tools::Run(argc, argv));
}
