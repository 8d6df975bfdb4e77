// Benchmarks of the per-frame core, stage by stage: JPEG decode, the occlusion pass (against
// the seed's brute-force test as a baseline), the frame's scene update (PrepareFrame), one
// proposed frame (against TurboJPEG-encoding the same frame), the depth mesh in a view, and
// how a frame's cost grows with output pixels and dome vertices. The depth mesh itself is in
// depth_mesh_bench.cc.
//
// The fixture simulates the 2048 x 2048 rig once (a few seconds) and keeps it for every
// benchmark. Ratios are printed from measurements taken side by side in this one run.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <memory>
#include <string>

#include <benchmark/benchmark.h>
#include <opencv2/imgproc.hpp>
#include <tbb/global_control.h>

#include "bench/harness_orbit.h"
#include "scene/image_io.h"
#include "scene/renderer.h"
#include "scene/rgbd_updater.h"
#include "sim/sim_rig.h"
#include "sim/simulator.h"

namespace excaview {
namespace {

struct World {
  std::shared_ptr<scene::EmbreeDevice> device;
  scene::Rig rig;
  std::unique_ptr<sim::Simulator> sim;
  std::unique_ptr<scene::Renderer> renderer;
  scene::JointAngles angles;
  std::shared_ptr<const scene::FrameState> frame;
  std::vector<Eigen::Vector3f> hull_triangles;  // posed moving hulls, for the brute force
  std::vector<scene::BoundingSphere> spheres;
  // The same instant with the arm sensor's depth mesh.
  std::unique_ptr<scene::DepthMeshUpdater> depth_updater;
  std::shared_ptr<const scene::DepthMeshFrame> depth;
  std::shared_ptr<const scene::FrameState> frame_with_depth;
  // The same rig with the dome texture (scene/dome_texture.h), and the frame prepared on it.
  std::unique_ptr<scene::Renderer> textured;
  double texture_build_s = 0.0;
  std::vector<cv::Mat> images;
};

World& GetWorld() {
  static World* world = [] {
    auto* w = new World();
    w->device = *scene::EmbreeDevice::Create();
    auto rig = scene::ReadRig(std::string(EXCAVIEW_ASSETS_DIR) + "/sim_rig/rig.yaml");
    if (!rig.ok()) {
      std::fprintf(stderr, "%s\n", std::string(rig.status().message()).c_str());
      std::exit(1);
    }
    w->rig = *rig;
    std::fprintf(stderr, "simulating the 2048 x 2048 rig once ...\n");
    w->sim = std::move(*sim::Simulator::Create(w->rig, w->device));
    w->renderer = std::move(*scene::Renderer::Create(w->rig, w->device));
    w->angles = sim::DiggingCycle::At(7.5);
    w->images = *w->sim->RenderCameras(w->angles);
    w->frame = *w->renderer->PrepareFrame(w->angles, w->images);
    const auto t0 = std::chrono::steady_clock::now();
    scene::RendererOptions with_texture;
    with_texture.dome_texture = true;
    w->textured = std::move(*scene::Renderer::Create(w->rig, w->device, with_texture));
    w->texture_build_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::fprintf(stderr, "renderer with the dome texture: %.2f s to create, records %.0f MB\n", w->texture_build_s,
                 w->textured->dome_texture()->Bytes() / 1e6);
    const scene::MachineModel& m = w->renderer->machine();
    for (size_t l = 0; l < m.links().size(); ++l) {
      if (m.links()[l].fixed_in_upper) continue;
      const scene::TriangleMesh& hull = m.links()[l].occluder;
      const Eigen::Isometry3f upper_from_link = w->frame->upper_from_links[l].cast<float>();
      for (std::uint32_t i : hull.indices) w->hull_triangles.push_back(upper_from_link * hull.positions[i]);
    }
    w->spheres = scene::PosedOccluderSpheres(w->renderer->machine_scenes(), w->frame->upper_from_links);
    if (w->rig.rgbd) {
      auto rgbd = w->sim->RenderRgbd(*w->rig.rgbd, w->angles, sim::DepthNoiseModel{}, 1'000'000);
      w->depth_updater = std::move(*scene::DepthMeshUpdater::Create(w->device, w->renderer->machine(), *w->rig.rgbd));
      if (rgbd.ok() && w->depth_updater->Update(*rgbd, w->angles, rgbd->capture_us).ok()) {
        w->depth = w->depth_updater->Current(rgbd->capture_us);
        w->frame_with_depth = *w->renderer->PrepareFrame(w->angles, w->frame->images, 0xFF, w->depth);
      }
    }
    return w;
  }();
  return *world;
}

// The per-frame occlusion pass on one core (the pipeline thread's budget).
void BM_OcclusionPass(benchmark::State& state) {
  World& w = GetWorld();
  tbb::global_control one_core(tbb::global_control::max_allowed_parallelism, 1);
  std::vector<scene::CameraMask> mask;
  scene::OcclusionStats stats;
  for (auto _ : state) {
    stats = scene::RunOcclusionPass(w.renderer->dome_camera_map(), w.frame->occluder_scene.get(), w.spheres, &mask);
    benchmark::DoNotOptimize(mask.data());
  }
  state.counters["dome_vertices"] = static_cast<double>(w.renderer->dome().num_vertices());
  state.counters["pairs"] = static_cast<double>(stats.candidate_vertices);
  state.counters["rays"] = static_cast<double>(stats.rays_cast);
  state.counters["blocked"] = static_cast<double>(stats.rays_blocked);
}
BENCHMARK(BM_OcclusionPass)->Unit(benchmark::kMillisecond)->MinTime(2.0);

void BM_PrepareFrame(benchmark::State& state) {
  World& w = GetWorld();
  for (auto _ : state) {
    auto frame = w.renderer->PrepareFrame(w.angles, w.frame->images);
    benchmark::DoNotOptimize(frame);
  }
}
BENCHMARK(BM_PrepareFrame)->Unit(benchmark::kMillisecond)->MinTime(2.0);

// The half of PrepareFrame that waits for the decoded images (Renderer::FinishFrame): on the
// pipeline's critical path between the last decode and the first view of a sensor state.
// half_images:1 as the daemon decodes with decode_scale 2.
void BM_FinishFrame(benchmark::State& state) {
  World& w = GetWorld();
  std::vector<cv::Mat> images = w.images;
  if (state.range(0) != 0) {
    for (cv::Mat& img : images) cv::resize(img, img, cv::Size((img.cols + 1) / 2, (img.rows + 1) / 2), 0, 0, cv::INTER_AREA);
  }
  for (auto _ : state) {
    state.PauseTiming();
    auto posed = w.renderer->PoseFrame(w.angles);
    state.ResumeTiming();
    auto frame = w.renderer->FinishFrame(*std::move(posed), images);
    benchmark::DoNotOptimize(frame);
  }
}
BENCHMARK(BM_FinishFrame)->Arg(0)->Arg(1)->ArgName("half_images")->Unit(benchmark::kMillisecond)->MinTime(2.0);

void BM_RenderProposed1280x720(benchmark::State& state) {
  World& w = GetWorld();
  auto view = scene::ViewPreset(state.range(0) ? "birdseye" : "rear", 1280, 720);
  cv::Mat rgb;
  for (auto _ : state) {
    w.renderer->Render(*w.frame, *view, {scene::RenderMode::kProposed, scene::ArmStyle::kSolid}, &rgb);
    benchmark::DoNotOptimize(rgb.data);
  }
}
BENCHMARK(BM_RenderProposed1280x720)->Arg(0)->Arg(1)->ArgName("birdseye")->Unit(benchmark::kMillisecond)->MinTime(2.0);

// A viewer holding still: dome hits and projections come from its view cache, only the tiles
// the machine can cover are traced. Per frame the masks and images change, as in the server.
void BM_RenderProposed1280x720Cached(benchmark::State& state) {
  World& w = GetWorld();
  auto view = scene::ViewPreset(state.range(0) ? "birdseye" : "rear", 1280, 720);
  cv::Mat rgb;
  scene::ViewCache cache;
  // The second frame of a held view builds its cache.
  for (int i = 0; i < 2; ++i) w.renderer->Render(*w.frame, *view, {}, &rgb, &cache);
  for (auto _ : state) {
    w.renderer->Render(*w.frame, *view,
                       {scene::RenderMode::kProposed, state.range(1) ? scene::ArmStyle::kHidden : scene::ArmStyle::kSolid},
                       &rgb, &cache);
    benchmark::DoNotOptimize(rgb.data);
  }
  state.counters["cache_MB"] = cache.Bytes() / 1e6;
}
// arm_hidden:1 leaves out the machine's tiles: what the cached dome shading alone costs.
BENCHMARK(BM_RenderProposed1280x720Cached)
    ->ArgsProduct({{0, 1}, {0, 1}})
    ->ArgNames({"birdseye", "arm_hidden"})
    ->Unit(benchmark::kMillisecond)
    ->MinTime(2.0);

// A viewer whose viewpoint moves every frame (an operator dragging the view): `start` turned
// about the swing axis by 1 degree per frame, back and forth between -10 and +10 degrees, so
// that every frame is a new view but the frames keep showing what `start` shows, however many
// iterations a run takes (a full circle would average views the benchmark does not name, in a
// share that changes with the iteration count).
scene::VirtualCamera SwayView(const scene::VirtualCamera& start, int step) {
  const int phase = step % 40;
  const int degrees = phase < 20 ? phase - 10 : 30 - phase;
  scene::VirtualCamera v = start;
  v.parent_from_view = Eigen::AngleAxisd(degrees * M_PI / 180.0, Eigen::Vector3d::UnitZ()) * start.parent_from_view;
  return v;
}

// Frames of a viewer swaying about `start` (SwayView).
void RunMovingView(benchmark::State& state, const scene::Renderer& renderer, const scene::FrameState& frame,
                   const scene::VirtualCamera& start) {
  cv::Mat rgb;
  scene::ViewCache cache;
  int step = 0;
  for (auto _ : state) {
    renderer.Render(frame, SwayView(start, ++step), {}, &rgb, &cache);
    benchmark::DoNotOptimize(rgb.data);
  }
}

// A moving viewer swaying about `start`, shading the dome from the frame's texture. `cold`
// gives every frame a new sensor frame whose texture nothing has blended yet (the worst case:
// one view per sensor frame); otherwise it renders from one frame whose texture the first
// iteration blended (the cost of each further view of the frame).
void RunMovingTexture(benchmark::State& state, const scene::VirtualCamera& start, bool cold,
                      const std::vector<cv::Mat>& images,
                      const std::shared_ptr<const scene::DepthMeshFrame>& depth = nullptr) {
  World& w = GetWorld();
  std::shared_ptr<const scene::FrameState> frame = *w.textured->PrepareFrame(w.angles, images, 0xFF, depth);
  scene::RenderOptions options;
  options.dome = scene::DomeSampling::kTexture;
  cv::Mat rgb;
  scene::ViewCache cache;
  int step = 0;
  double tiles = 0;
  for (auto _ : state) {
    if (cold) {
      state.PauseTiming();
      frame = *w.textured->PrepareFrame(w.angles, images, 0xFF, depth);
      state.ResumeTiming();
    }
    w.textured->Render(*frame, SwayView(start, ++step), options, &rgb, &cache);
    benchmark::DoNotOptimize(rgb.data);
    tiles = frame->texture[0]->tiles_filled();
  }
  state.counters["tiles_blended"] = tiles;
  state.counters["texture_MB"] = tiles * scene::DomeTextureLayout::kTileSize * 4 / 1e6;
}

void BM_RenderMovingTexture1280x720(benchmark::State& state) {
  World& w = GetWorld();
  // half_images:1 gives the cameras at half size, as the daemon decodes them with
  // decode_scale 2: the blending then reads a quarter of the image memory.
  std::vector<cv::Mat> images = w.images;
  if (state.range(2) != 0) {
    for (cv::Mat& img : images) cv::resize(img, img, cv::Size((img.cols + 1) / 2, (img.rows + 1) / 2), 0, 0, cv::INTER_AREA);
  }
  RunMovingTexture(state, *scene::ViewPreset(state.range(1) != 0 ? "birdseye" : "rear", 1280, 720), state.range(0) != 0,
                   images);
}
BENCHMARK(BM_RenderMovingTexture1280x720)->Args({0, 0, 0})->Args({1, 0, 0})->Args({0, 1, 0})->Args({1, 1, 0})
    ->Args({1, 0, 1})->ArgNames({"cold", "birdseye", "half_images"})->Unit(benchmark::kMillisecond)->MinTime(2.0);

// The daemon's default view: through the texture with the depth mesh drawn (its surface and
// wireframe), from the rear (the mesh a small part of the view) and from front-high (looking
// down at the dig site); `cold` as in RunMovingTexture.
void BM_RenderMovingTextureWithDepth1280x720(benchmark::State& state) {
  World& w = GetWorld();
  if (!w.depth) {
    state.SkipWithError("the rig has no RGB-D sensor");
    return;
  }
  RunMovingTexture(state, *scene::ViewPreset(state.range(0) != 0 ? "front-high" : "rear", 1280, 720), state.range(1) != 0,
                   w.images, w.depth);
}
BENCHMARK(BM_RenderMovingTextureWithDepth1280x720)->ArgsProduct({{0, 1}, {0, 1}})->ArgNames({"front_high", "cold"})
    ->Unit(benchmark::kMillisecond)->MinTime(2.0);

// What excaview-bench's viewers see (bench/harness_orbit.h), at `angle` degrees around the
// swing axis from behind the machine (the harness circles at 20 degrees a second), through
// the texture with the depth mesh.
scene::VirtualCamera HarnessView(double angle_deg) {
  const bench::HarnessViewpoint p = bench::HarnessViewpointAt(M_PI + angle_deg * M_PI / 180.0);
  scene::VirtualCamera view;
  view.width = 1280;
  view.height = 720;
  view.frame = scene::ViewFrame::kBase;
  view.projection = scene::Projection::kPinhole;
  view.horizontal_fov_deg = bench::HarnessViewpoint::kHorizontalFovDeg;
  view.parent_from_view = scene::OpticalFromBodyPose({p.x_m, p.y_m, p.z_m}, {p.roll_rad, p.pitch_rad, p.yaw_rad});
  return view;
}
void BM_RenderHarnessView1280x720(benchmark::State& state) {
  World& w = GetWorld();
  RunMovingTexture(state, HarnessView(static_cast<double>(state.range(0))), state.range(1) != 0, w.images, w.depth);
}
BENCHMARK(BM_RenderHarnessView1280x720)->ArgsProduct({{0, 90, 180}, {0, 1}})->ArgNames({"angle", "cold"})
    ->Unit(benchmark::kMillisecond)->MinTime(2.0);

// The depth mesh drawn into one 1280 x 720 view (rasterised, then shaded per covered pixel):
// what every viewer pays per frame on top of the dome while the rig has an RGB-D sensor.
// view 0 is the rear preset, 1 front-high (looking down at the dig site, where the mesh covers
// much of the view), 2 - 4 the harness's viewpoints at 0, 90 and 180 degrees (180: in front
// of the machine, near the dig site).
void BM_DepthLayers1280x720(benchmark::State& state) {
  World& w = GetWorld();
  if (!w.depth) {
    state.SkipWithError("the rig has no RGB-D sensor");
    return;
  }
  const int which = static_cast<int>(state.range(0));
  scene::VirtualCamera view;
  if (which < 2) {
    view = *scene::ViewPreset(which == 1 ? "front-high" : "rear", 1280, 720);
  } else {
    view = HarnessView(90.0 * (which - 2));
  }
  const Eigen::Isometry3d upper_from_view = scene::Renderer::UpperFromView(*w.frame_with_depth, view);
  scene::DepthLayerImage image;
  scene::DepthLayerStyle style;
  style.layers = state.range(1) ? scene::kDepthSurface : scene::kDefaultDepthLayers;
  size_t covered = 0;
  // Every iteration a new placement (1 mm apart), as for a new depth frame: the image would
  // otherwise keep what it drew for the same mesh and view.
  int i = 0;
  for (auto _ : state) {
    const Eigen::Isometry3f upper_from_mesh =
        Eigen::Translation3f(0.001f * (++i & 1), 0.0f, 0.0f) * w.frame_with_depth->upper_from_depth_mesh;
    image.Draw(*w.depth, upper_from_mesh, view, upper_from_view, style, scene::DepthLayerImage::Method::kRaster);
    benchmark::DoNotOptimize(image.rgba(0));
  }
  for (size_t p = 0; p < static_cast<size_t>(view.width) * view.height; ++p) covered += (image.rgba(p) >> 24) != 0;
  state.counters["covered_percent"] = 100.0 * covered / (static_cast<double>(view.width) * view.height);
  state.counters["grid_level"] = image.level();  // the coarsest of its blocks'
  state.counters["grid_finest"] = image.finest_level();
}
BENCHMARK(BM_DepthLayers1280x720)
    ->ArgsProduct({{0, 1, 2, 3, 4}, {0, 1}})
    ->ArgNames({"view", "surface_only"})
    ->Unit(benchmark::kMillisecond)
    ->MinTime(2.0);

// How the daemon's default path grows with output pixels: the moving rear view through the
// texture at four sizes (16:9), on a frame already blended and on a new one.
void BM_RenderMovingTextureBySize(benchmark::State& state) {
  World& w = GetWorld();
  const int width = static_cast<int>(state.range(0)), height = width * 9 / 16;
  RunMovingTexture(state, *scene::ViewPreset("rear", width, height), state.range(1) != 0, w.images);
  state.counters["megapixels"] = width * height / 1e6;
}
BENCHMARK(BM_RenderMovingTextureBySize)->ArgsProduct({{640, 1280, 1920, 2560}, {0, 1}})->ArgNames({"width", "cold"})
    ->Unit(benchmark::kMillisecond)->MinTime(2.0);

void BM_RenderMovingView1280x720(benchmark::State& state) {
  World& w = GetWorld();
  RunMovingView(state, *w.renderer, *w.frame, *scene::ViewPreset("rear", 1280, 720));
}
BENCHMARK(BM_RenderMovingView1280x720)->Unit(benchmark::kMillisecond)->MinTime(2.0);


// A held view with the depth mesh, between two depth frames: the cached dome with the mesh
// image it drew for the last one.
void BM_RenderCachedWithDepth1280x720(benchmark::State& state) {
  World& w = GetWorld();
  if (!w.frame_with_depth) {
    state.SkipWithError("the rig has no RGB-D sensor");
    return;
  }
  auto view = scene::ViewPreset(state.range(0) ? "front-high" : "rear", 1280, 720);
  cv::Mat rgb;
  scene::ViewCache cache;
  for (int i = 0; i < 2; ++i) w.renderer->Render(*w.frame_with_depth, *view, {}, &rgb, &cache);
  for (auto _ : state) {
    w.renderer->Render(*w.frame_with_depth, *view, {}, &rgb, &cache);
    benchmark::DoNotOptimize(rgb.data);
  }
  state.counters["cache_MB"] = cache.Bytes() / 1e6;
}
BENCHMARK(BM_RenderCachedWithDepth1280x720)->Arg(0)->Arg(1)->ArgName("front_high")->Unit(benchmark::kMillisecond)->MinTime(2.0);

// How the cost grows with output pixels: the moving viewer at four sizes (16:9).
void BM_RenderMovingViewBySize(benchmark::State& state) {
  World& w = GetWorld();
  const int width = static_cast<int>(state.range(0)), height = width * 9 / 16;
  RunMovingView(state, *w.renderer, *w.frame, *scene::ViewPreset("rear", width, height));
  state.counters["megapixels"] = width * height / 1e6;
}
BENCHMARK(BM_RenderMovingViewBySize)->Arg(640)->Arg(1280)->Arg(1920)->Arg(2560)->ArgName("width")
    ->Unit(benchmark::kMillisecond)->MinTime(2.0);

// How the cost grows with dome vertices: a renderer per dome size (the camera map is built once
// per size, a few seconds each), then the occlusion pass on one core and a moving 1280 x 720
// frame.
struct DomeWorld {
  std::unique_ptr<scene::Renderer> renderer;
  std::shared_ptr<const scene::FrameState> frame;
};
DomeWorld& GetDomeWorld(int vertices) {
  static std::map<int, DomeWorld> worlds;
  auto it = worlds.find(vertices);
  if (it != worlds.end()) return it->second;
  World& w = GetWorld();
  scene::Rig rig = w.rig;
  rig.dome.target_vertices = vertices;
  std::fprintf(stderr, "building a dome of %d vertices and its camera map ...\n", vertices);
  DomeWorld d;
  d.renderer = std::move(*scene::Renderer::Create(rig, w.device));
  d.frame = *d.renderer->PrepareFrame(w.angles, w.frame->images);
  return worlds.emplace(vertices, std::move(d)).first->second;
}

void BM_OcclusionPassByDomeVertices(benchmark::State& state) {
  DomeWorld& d = GetDomeWorld(static_cast<int>(state.range(0)));
  tbb::global_control one_core(tbb::global_control::max_allowed_parallelism, 1);
  const auto spheres = scene::PosedOccluderSpheres(d.renderer->machine_scenes(), d.frame->upper_from_links);
  std::vector<scene::CameraMask> mask;
  scene::OcclusionStats stats;
  for (auto _ : state) {
    stats = scene::RunOcclusionPass(d.renderer->dome_camera_map(), d.frame->occluder_scene.get(), spheres, &mask);
    benchmark::DoNotOptimize(mask.data());
  }
  state.counters["dome_vertices"] = static_cast<double>(d.renderer->dome().num_vertices());
  state.counters["rays"] = static_cast<double>(stats.rays_cast);
}
BENCHMARK(BM_OcclusionPassByDomeVertices)->Arg(25000)->Arg(50000)->Arg(100000)->Arg(200000)->ArgName("target")
    ->Unit(benchmark::kMillisecond)->MinTime(1.0);

void BM_RenderMovingViewByDomeVertices(benchmark::State& state) {
  DomeWorld& d = GetDomeWorld(static_cast<int>(state.range(0)));
  RunMovingView(state, *d.renderer, *d.frame, *scene::ViewPreset("rear", 1280, 720));
  state.counters["dome_vertices"] = static_cast<double>(d.renderer->dome().num_vertices());
}
BENCHMARK(BM_RenderMovingViewByDomeVertices)->Arg(25000)->Arg(50000)->Arg(100000)->Arg(200000)->ArgName("target")
    ->Unit(benchmark::kMillisecond)->MinTime(1.0);

void BM_JpegEncode1280x720(benchmark::State& state) {
  World& w = GetWorld();
  auto view = scene::ViewPreset("rear", 1280, 720);
  cv::Mat rgb;
  w.renderer->Render(*w.frame, *view, {}, &rgb);
  scene::JpegCodec codec;
  std::vector<std::uint8_t> bytes;
  const int slices = static_cast<int>(state.range(0));
  for (auto _ : state) {
    (void)codec.Encode(rgb, 85, &bytes, slices);
    benchmark::DoNotOptimize(bytes.data());
  }
  state.counters["bytes"] = static_cast<double>(bytes.size());
}
// In one piece (the targets' reference), and in two slices at once as the daemon encodes on
// two cores (JpegCodec::Encode).
BENCHMARK(BM_JpegEncode1280x720)->Arg(1)->Arg(2)->ArgName("slices")->Unit(benchmark::kMillisecond)->MinTime(2.0);

// Decoding one camera's JPEG (2048 x 2048, quality 92 as the simulated machine sends it) at
// full size and at 1/2 and 1/4 (the daemon's decode_scale): the pipeline decodes four per
// sensor state, one per core.
void BM_JpegDecode2048(benchmark::State& state) {
  World& w = GetWorld();
  scene::JpegCodec codec;
  std::vector<std::uint8_t> jpeg;
  if (!codec.Encode(w.frame->images[0], 92, &jpeg).ok()) {
    state.SkipWithError("encode failed");
    return;
  }
  const int scale = static_cast<int>(state.range(0));
  for (auto _ : state) {
    auto rgb = codec.Decode(jpeg.data(), jpeg.size(), scale);
    benchmark::DoNotOptimize(rgb);
  }
  state.counters["jpeg_bytes"] = static_cast<double>(jpeg.size());
}
BENCHMARK(BM_JpegDecode2048)->Arg(1)->Arg(2)->Arg(4)->ArgName("scale")->Unit(benchmark::kMillisecond)->MinTime(2.0);

// The ratios the targets are stated in, from back-to-back timings in this process.
void PrintRatios() {
  World& w = GetWorld();
  using Clock = std::chrono::steady_clock;
  auto time_ms = [](auto&& fn, int reps) {
    fn();
    const auto t0 = Clock::now();
    for (int i = 0; i < reps; ++i) fn();
    return std::chrono::duration<double, std::milli>(Clock::now() - t0).count() / reps;
  };
  std::vector<scene::CameraMask> mask;
  double culled;
  {
    tbb::global_control one_core(tbb::global_control::max_allowed_parallelism, 1);
    culled = time_ms([&] { scene::RunOcclusionPass(w.renderer->dome_camera_map(), w.frame->occluder_scene.get(), w.spheres, &mask); }, 50);
  }
  // EXCAVIEW_BENCH_QUICK=1 skips the brute force (half a minute).
  double brute = 0.0;
  if (std::getenv("EXCAVIEW_BENCH_QUICK") == nullptr) {
    tbb::global_control one_core(tbb::global_control::max_allowed_parallelism, 1);
    brute = time_ms([&] { scene::RunBruteForceOcclusion(w.renderer->dome_camera_map(), w.hull_triangles, &mask); }, 1);
  }
  auto view = scene::ViewPreset("rear", 1280, 720);
  cv::Mat rgb;
  const double render = time_ms([&] { w.renderer->Render(*w.frame, *view, {}, &rgb); }, 20);
  scene::ViewCache cache;
  w.renderer->Render(*w.frame, *view, {}, &rgb, &cache);  // the second frame of a held view builds its cache
  const double cached = time_ms([&] { w.renderer->Render(*w.frame, *view, {}, &rgb, &cache); }, 50);
  int step = 0;
  scene::ViewCache moving_cache;
  const double moving = time_ms([&] { w.renderer->Render(*w.frame, SwayView(*view, ++step), {}, &rgb, &moving_cache); }, 20);
  // The daemon's default: the dome texture. Warm: the frame's tiles are blended already (the
  // second and later views of a sensor frame); cold: a new frame per view, its tiles blended
  // by the view (PrepareFrame outside the timing).
  scene::RenderOptions textured;
  textured.dome = scene::DomeSampling::kTexture;
  std::shared_ptr<const scene::FrameState> tex_frame = *w.textured->PrepareFrame(w.angles, w.images);
  scene::ViewCache tex_cache;
  const double texture_warm = time_ms([&] { w.textured->Render(*tex_frame, SwayView(*view, ++step), textured, &rgb, &tex_cache); }, 30);
  double texture_cold = 0.0;
  for (int i = 0; i < 10; ++i) {
    tex_frame = *w.textured->PrepareFrame(w.angles, w.images);
    const auto t0 = Clock::now();
    w.textured->Render(*tex_frame, SwayView(*view, ++step), textured, &rgb, &tex_cache);
    texture_cold += std::chrono::duration<double, std::milli>(Clock::now() - t0).count() / 10.0;
  }
  scene::JpegCodec codec;
  std::vector<std::uint8_t> bytes;
  const double encode = time_ms([&] { (void)codec.Encode(rgb, 85, &bytes); }, 50);
  std::printf("\nside by side, one process:\n");
  if (brute > 0.0) {
    std::printf("  occlusion pass (1 core): %.2f ms, seed 000's brute force against all %zu hull triangles "
                "(1 core): %.0f ms, speed-up %.0fx\n", culled, w.hull_triangles.size() / 3, brute, brute / culled);
  } else {
    std::printf("  occlusion pass (1 core): %.2f ms (brute force skipped)\n", culled);
  }
  std::printf("  proposed 1280x720 rear frame (2 cores): %.2f ms without view cache, %.2f ms with (still viewer), "
              "%.2f ms for a moving viewer; TurboJPEG encode q85 (1 core): %.2f ms; cached shading / encode = %.2f, "
              "moving / encode = %.2f\n",
              render, cached, moving, encode, cached / encode, moving / encode);
  std::printf("  through the dome texture, moving viewer (2 cores): %.2f ms on a frame already blended, %.2f ms on a "
              "new frame; texture / encode = %.2f (warm), %.2f (new frame); moving camera path / texture = %.2f\n",
              texture_warm, texture_cold, texture_warm / encode, texture_cold / encode, moving / texture_warm);
}

}  // namespace
}  // namespace excaview

int main(int argc, char** argv) {
  // EXCAVIEW_BENCH_THREADS=1 runs everything on the main thread, whose CPU time (the "CPU"
  // column) then counts all the work: comparable figures on a machine busy with other jobs.
  std::unique_ptr<tbb::global_control> threads;
  if (const char* n = std::getenv("EXCAVIEW_BENCH_THREADS")) {
    threads = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism,
                                                    std::max(1, std::atoi(n)));
  }
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  // EXCAVIEW_BENCH_RATIOS=0 skips the side-by-side ratios (for profiling one benchmark).
  const char* ratios = std::getenv("EXCAVIEW_BENCH_RATIOS");
  if (ratios == nullptr || std::string(ratios) != "0") excaview::PrintRatios();
  benchmark::Shutdown();
  return 0;
}
