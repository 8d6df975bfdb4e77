// Benchmarks of the arm RGB-D path: depth frame -> mesh -> Embree scene, for both ways of
// updating the BVH (refit vs rebuild) and several decimation steps, plus the cost a renderer
// pays per ray in the resulting scene (a refitted BVH can be slower to trace).
//
// The fixture simulates four consecutive noisy frames of the simulated rig's sensor (640 x 480,
// 15 Hz, digging at t = 3 s) once; every iteration takes the next one, so the BVH sees the
// motion and the changing holes it would see live.
#include <cstdio>
#include <cstdlib>
#include <memory>

#include <benchmark/benchmark.h>

#include "scene/rgbd_updater.h"
#include "sim/sim_rig.h"
#include "sim/simulator.h"

namespace excaview {
namespace {

struct DepthWorld {
  std::shared_ptr<scene::EmbreeDevice> device;
  scene::Rig rig;
  std::unique_ptr<sim::Simulator> sim;
  std::vector<scene::RgbdFrame> frames;
  std::vector<scene::JointAngles> angles;
};

constexpr int kFrames = 4;

DepthWorld& GetWorld() {
  static DepthWorld* world = [] {
    auto* w = new DepthWorld();
    w->device = *scene::EmbreeDevice::Create();
    w->rig = sim::MakeSimulatedRig(EXCAVIEW_ASSETS_DIR, 512);
    auto sim = sim::Simulator::Create(w->rig, w->device);
    if (!sim.ok()) {
      std::fprintf(stderr, "%s\n", std::string(sim.status().message()).c_str());
      std::exit(1);
    }
    w->sim = std::move(*sim);
    for (int f = 0; f < kFrames; ++f) {
      const double t = 3.0 + f / 15.0;
      w->angles.push_back(sim::DiggingCycle::At(t));
      auto frame = w->sim->RenderRgbd(*w->rig.rgbd, w->angles.back(), sim::DepthNoiseModel(),
                                      static_cast<std::int64_t>(t * 1e6));
      if (!frame.ok()) {
        std::fprintf(stderr, "%s\n", std::string(frame.status().message()).c_str());
        std::exit(1);
      }
      w->frames.push_back(std::move(*frame));
    }
    return w;
  }();
  return *world;
}

scene::RgbdSensor SensorWithStep(int step) {
  scene::RgbdSensor sensor = *GetWorld().rig.rgbd;
  sensor.mesh.step = step;
  sensor.mesh.max_joint_skew_s = 1e9;  // the benchmark replays frames out of their time
  return sensor;
}

// Feeds `count` frames (cycling through the fixture's), stamping them from `*capture_us` on.
bool Feed(scene::DepthMeshUpdater& updater, int count, std::int64_t* capture_us, benchmark::State& state) {
  DepthWorld& w = GetWorld();
  for (int i = 0; i < count; ++i) {
    const int f = static_cast<int>(*capture_us % kFrames);
    scene::RgbdFrame frame = w.frames[f];  // a header copy: the pixels are shared
    frame.capture_us = ++*capture_us;
    if (auto s = updater.Update(frame, w.angles[f], frame.capture_us); !s.ok()) {
      state.SkipWithError(std::string(s.message()).c_str());
      return false;
    }
  }
  return true;
}

const char* ModeName(scene::DepthBvhUpdate mode) {
  switch (mode) {
    case scene::DepthBvhUpdate::kRefit: return "refit";
    case scene::DepthBvhUpdate::kRebuild: return "rebuild";
    case scene::DepthBvhUpdate::kNone: return "none";
  }
  return "?";
}

// The whole per-frame path as the pipeline runs it: validation, forward kinematics, mesh,
// Embree update and commit.
void BM_DepthFrameToScene(benchmark::State& state) {
  DepthWorld& w = GetWorld();
  const auto mode = static_cast<scene::DepthBvhUpdate>(state.range(0));
  auto updater =
      scene::DepthMeshUpdater::Create(w.device, w.sim->machine(), SensorWithStep(static_cast<int>(state.range(1))), mode);
  if (!updater.ok()) {
    state.SkipWithError(std::string(updater.status().message()).c_str());
    return;
  }
  std::int64_t capture_us = 0;
  size_t triangles = 0;
  // Warm up: the first update of each pooled mesh builds its BVH from scratch (a refit needs
  // one to start from); the steady state is what a running machine sees.
  if (!Feed(**updater, 8, &capture_us, state)) return;
  for (auto _ : state) {
    if (!Feed(**updater, 1, &capture_us, state)) return;
    triangles = (*updater)->Current(capture_us)->mesh.triangle_count();
  }
  state.SetLabel(ModeName(mode));
  state.counters["triangles"] = static_cast<double>(triangles);
}
BENCHMARK(BM_DepthFrameToScene)
    ->ArgNames({"mode", "step"})
    ->ArgsProduct({{static_cast<int>(scene::DepthBvhUpdate::kRefit), static_cast<int>(scene::DepthBvhUpdate::kRebuild)},
                   {1, 2, 4}})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

// Only the mesh (no Embree): what decimation and the discontinuity rule cost.
void BM_DepthMeshBuild(benchmark::State& state) {
  DepthWorld& w = GetWorld();
  auto builder = scene::DepthMeshBuilder::Create(SensorWithStep(static_cast<int>(state.range(0))));
  const Eigen::Isometry3d upper_from_sensor =
      *scene::UpperFromSensor(w.sim->machine(), *w.rig.rgbd, *w.sim->machine().Validate(w.angles[0]));
  scene::DepthMesh mesh;
  int f = 0;
  for (auto _ : state) {
    if (auto s = builder->Build(w.frames[f], upper_from_sensor, Eigen::Isometry3d::Identity(), &mesh); !s.ok()) {
      state.SkipWithError(std::string(s.message()).c_str());
      return;
    }
    f = (f + 1) % kFrames;
  }
  state.counters["triangles"] = static_cast<double>(mesh.triangle_count());
}
BENCHMARK(BM_DepthMeshBuild)->ArgName("step")->Arg(1)->Arg(2)->Arg(4)->Unit(benchmark::kMillisecond)->UseRealTime();

// Tracing the mesh after many updates: primary rays from a viewpoint above the pit, per ray.
void BM_DepthMeshTrace(benchmark::State& state) {
  DepthWorld& w = GetWorld();
  const auto mode = static_cast<scene::DepthBvhUpdate>(state.range(0));
  auto updater = scene::DepthMeshUpdater::Create(w.device, w.sim->machine(), SensorWithStep(2), mode);
  std::int64_t capture_us = 0;
  // Thirty frames first, so a refitted BVH has drifted from the one it was built as.
  if (!updater.ok() || !Feed(**updater, 30, &capture_us, state)) return;
  auto current = (*updater)->Current(capture_us);
  const Eigen::Vector3f eye(5.5f, 3.0f, 5.0f);
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  long rays = 0, hits = 0;
  for (auto _ : state) {
    for (int y = 0; y < 128; ++y) {
      for (int x = 0; x < 128; ++x) {
        const Eigen::Vector3f target(5.4f + 2.8f * x / 128, -1.6f + 3.2f * y / 128, -0.5f);
        RTCRayHit rh = scene::MakeRayHit(eye, (target - eye).normalized());
        rtcIntersect1(current->scene(), &context, &rh);
        hits += rh.hit.geomID != RTC_INVALID_GEOMETRY_ID;
        ++rays;
      }
    }
  }
  state.SetLabel(ModeName(mode));
  state.counters["ns_per_ray"] = benchmark::Counter(static_cast<double>(rays), benchmark::Counter::kIsRate |
                                                                                   benchmark::Counter::kInvert);
  state.counters["hit_share"] = static_cast<double>(hits) / std::max(rays, 1l);
}
BENCHMARK(BM_DepthMeshTrace)
    ->ArgName("mode")
    ->Arg(static_cast<int>(scene::DepthBvhUpdate::kRefit))
    ->Arg(static_cast<int>(scene::DepthBvhUpdate::kRebuild))
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

}  // namespace
}  // namespace excaview

BENCHMARK_MAIN();
