// A simulator and a renderer on the simulated rig at one camera resolution, built once per
// test suite (building the dome-camera map is the slow part).
#pragma once

#include <memory>

#include <gtest/gtest.h>

#include "scene/renderer.h"
#include "sim/sim_rig.h"
#include "sim/simulator.h"

namespace excaview::sim {

template <int kResolution>
class SimWorldTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    auto device = scene::EmbreeDevice::Create();
    ASSERT_TRUE(device.ok());
    device_ = std::move(*device);
    rig_ = std::make_unique<scene::Rig>(MakeSimulatedRig(EXCAVIEW_ASSETS_DIR, kResolution));
    auto sim = Simulator::Create(*rig_, device_);
    ASSERT_TRUE(sim.ok()) << sim.status();
    sim_ = std::move(*sim);
    auto renderer = scene::Renderer::Create(*rig_, device_);
    ASSERT_TRUE(renderer.ok()) << renderer.status();
    renderer_ = std::move(*renderer);
  }
  // A second renderer on the same rig with the dome texture (a second to build its records).
  static std::unique_ptr<scene::Renderer> MakeTexturedRenderer() {
    scene::RendererOptions with_texture;
    with_texture.dome_texture = true;
    auto renderer = scene::Renderer::Create(*rig_, device_, with_texture);
    EXPECT_TRUE(renderer.ok()) << renderer.status();
    return renderer.ok() ? std::move(*renderer) : nullptr;
  }
  static void TearDownTestSuite() {
    renderer_.reset();
    sim_.reset();
    rig_.reset();
    device_.reset();
  }

  static inline std::shared_ptr<scene::EmbreeDevice> device_;
  static inline std::unique_ptr<scene::Rig> rig_;
  static inline std::unique_ptr<Simulator> sim_;
  static inline std::unique_ptr<scene::Renderer> renderer_;
};

}  // namespace excaview::sim
