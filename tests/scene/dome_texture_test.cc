#include "scene/dome_texture.h"

#include <atomic>
#include <cmath>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

namespace excaview::scene {
namespace {

DomeTextureLayout DefaultLayout() {
  auto layout = DomeTextureLayout::Create(DomeOptions{}, DomeTextureOptions{});
  EXPECT_TRUE(layout.ok()) << layout.status();
  return std::move(*layout);
}

TEST(DomeTextureLayout, GroundCoordinatesRoundTripAndTexelsGrowOutside) {
  const DomeTextureLayout l = DefaultLayout();
  const DomeOptions dome;
  for (double r : {0.0, 0.3, 2.0, 3.99, 4.01, 8.0, 14.9}) {
    for (double a : {0.0, 0.7, 2.0, 3.14, 4.5}) {
      const float x = static_cast<float>(r * std::cos(a)), y = static_cast<float>(r * std::sin(a));
      float u, v;
      l.GroundCoord(x, y, &u, &v);
      Eigen::Vector3d p;
      ASSERT_TRUE(l.GroundPoint(u, v, &p)) << r;
      EXPECT_NEAR(p.x(), x, 2e-3 * (1.0 + r)) << "r " << r << " a " << a;
      EXPECT_NEAR(p.y(), y, 2e-3 * (1.0 + r));
      EXPECT_EQ(p.z(), 0.0);
    }
  }
  // One texel is 1 cm inside the fine radius and (r / 4 m)^2 cm beyond it.
  auto radial_texel_m = [&](double r) {
    float u0, v0, u1, v1;
    l.GroundCoord(static_cast<float>(r), 0.0f, &u0, &v0);
    l.GroundCoord(static_cast<float>(r + 0.01), 0.0f, &u1, &v1);
    return 0.01 / (u1 - u0);
  };
  EXPECT_NEAR(radial_texel_m(2.0), 0.01, 1e-4);
  EXPECT_NEAR(radial_texel_m(8.0), 0.01 * 4.0, 2e-3);
  EXPECT_NEAR(radial_texel_m(14.0), 0.01 * (14.0 / 4.0) * (14.0 / 4.0), 6e-3);
  // The whole disk fits the grid, with a clamped margin past the rim and nothing beyond.
  const int n = l.grid(DomePart::kGround, 0).size;
  float u, v;
  l.GroundCoord(static_cast<float>(dome.ground_radius_m), 0.0f, &u, &v);
  EXPECT_LT(u, n - 1.0f);
  Eigen::Vector3d p;
  ASSERT_TRUE(l.GroundPoint(u + 2.0, v, &p));
  EXPECT_LT(p.head<2>().norm(), dome.ground_radius_m);
  EXPECT_NEAR(p.head<2>().norm(), dome.ground_radius_m, 1e-3);
  EXPECT_FALSE(l.GroundPoint(0.0, 0.0, &p));  // the grid's corner is far outside the disk
}

TEST(DomeTextureLayout, WallCoordinatesRoundTripFromFootToApex) {
  const DomeTextureLayout l = DefaultLayout();
  const Eigen::Vector3d centre(0, 0, l.wall_centre_z());
  const double foot = std::asin(-l.wall_centre_z() / l.wall_radius());
  for (double elevation : {foot + 0.001, foot + 0.3, -0.2, 0.0, 0.4, 1.2, M_PI / 2 - 0.01}) {
    for (double azimuth : {0.1, 1.0, 2.5, -2.0, -0.6}) {
      const Eigen::Vector3d d(std::cos(elevation) * std::cos(azimuth), std::cos(elevation) * std::sin(azimuth),
                              std::sin(elevation));
      const Eigen::Vector3d q = centre + l.wall_radius() * d;
      float u, v;
      l.WallCoord(q.cast<float>(), &u, &v);
      Eigen::Vector3d p;
      ASSERT_TRUE(l.WallPoint(u, v, &p)) << elevation;
      EXPECT_LT((p - q).norm(), 5e-3) << "elevation " << elevation << " azimuth " << azimuth;
      EXPECT_GE(p.z(), 0.0);
    }
  }
  // Texels about 6 cm on average: the grid holds the sphere's area.
  const int n = l.grid(DomePart::kWall, 0).size;
  const double area = 4.0 * M_PI * l.wall_radius() * l.wall_radius();
  EXPECT_NEAR(std::sqrt(area / (static_cast<double>(n) * n)), 0.06, 0.002);
  // Directions far below the foot are not on the wall.
  Eigen::Vector3d p;
  float u, v;
  l.WallCoord(Eigen::Vector3f(0.0f, 0.0f, l.wall_centre_z() - l.wall_radius()), &u, &v);
  EXPECT_FALSE(l.WallPoint(u, v, &p));
}

TEST(DomeTextureLayout, LevelsHalveAndBadOptionsAreErrors) {
  const DomeTextureLayout l = DefaultLayout();
  for (DomePart part : {DomePart::kGround, DomePart::kWall}) {
    for (int level = 1; level < DomeTextureLayout::kLevels; ++level) {
      EXPECT_EQ(l.grid(part, level).size, (l.grid(part, level - 1).size + 1) / 2);
      EXPECT_EQ(l.grid(part, level).tiles,
                (l.grid(part, level).size + DomeTextureLayout::kTileTexels - 1) / DomeTextureLayout::kTileTexels);
    }
  }
  DomeTextureOptions bad;
  bad.ground_texel_m = 0.0;
  EXPECT_FALSE(DomeTextureLayout::Create(DomeOptions{}, bad).ok());
  bad = DomeTextureOptions{};
  bad.wall_texel_m = -1.0;
  EXPECT_FALSE(DomeTextureLayout::Create(DomeOptions{}, bad).ok());
  bad = DomeTextureOptions{};
  bad.ground_texel_m = 0.0005;  // a 60 000 texel wide grid
  auto huge = DomeTextureLayout::Create(DomeOptions{}, bad);
  ASSERT_FALSE(huge.ok());
  EXPECT_NE(huge.status().message().find("at most"), std::string::npos) << huge.status();
}

// Many renders ask for the same tiles at once: each is blended exactly once, and everyone
// reads the blended texels.
TEST(DomeTextureFrame, EachTileIsBlendedOnceWhateverTheContention) {
  const DomeTextureLayout l = DefaultLayout();
  const DomeTextureFrame frame(l);
  const int tiles = l.grid(DomePart::kWall, 2).tiles * l.grid(DomePart::kWall, 2).tiles;
  ASSERT_GT(tiles, 8);
  EXPECT_EQ(frame.ReadyTile(DomePart::kWall, 2, 3), nullptr);
  std::atomic<int> fills{0}, wrong{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t) {
    threads.emplace_back([&, t] {
      for (int k = 0; k < tiles; ++k) {
        const int tile = (k + t * 7) % tiles;
        const std::uint32_t* texels = frame.Tile(DomePart::kWall, 2, tile, [&](std::uint32_t* out) {
          fills.fetch_add(1);
          std::this_thread::yield();  // let the others arrive while this one fills
          for (int i = 0; i < DomeTextureLayout::kTileSize; ++i) out[i] = 0xFF000000u | static_cast<std::uint32_t>(tile);
        });
        if (texels[0] != (0xFF000000u | static_cast<std::uint32_t>(tile)) ||
            texels[DomeTextureLayout::kTileSize - 1] != texels[0])
          wrong.fetch_add(1);
      }
    });
  }
  for (auto& t : threads) t.join();
  EXPECT_EQ(fills.load(), tiles);
  EXPECT_EQ(wrong.load(), 0);
  EXPECT_EQ(frame.tiles_filled(), tiles);
  EXPECT_NE(frame.ReadyTile(DomePart::kWall, 2, 3), nullptr);
  EXPECT_EQ(frame.ReadyTile(DomePart::kGround, 0, 3), nullptr);  // other grids untouched
  EXPECT_EQ(frame.Bytes(), static_cast<size_t>(tiles) * DomeTextureLayout::kTileSize * 4);
}

// A frame's storage goes back to the pool and serves the next frame, whose tiles start
// unblended all the same: a tile the earlier frame blended is blended again, not read stale.
TEST(DomeTexelPool, ReusedStorageStartsUnblendedAndSpareRegionsAreCapped) {
  const DomeTextureLayout l = DefaultLayout();
  const size_t bytes = DomeTextureFrame::StorageBytes(l);
  EXPECT_GT(bytes, 4u << 20);  // the whole texture: megabytes, mapped, touched only where blended
  auto pool = std::make_shared<DomeTexelPool>(bytes, 2);
  const std::uint32_t* first_texels = nullptr;
  {
    DomeTextureFrame first(l, pool);
    first_texels = first.Tile(DomePart::kGround, 0, 5, [](std::uint32_t* out) { out[0] = 0xFF000001u; });
    EXPECT_EQ(first_texels[0], 0xFF000001u);
  }
  EXPECT_EQ(pool->spare(), 1);
  {
    DomeTextureFrame second(l, pool);
    EXPECT_EQ(pool->spare(), 0);
    EXPECT_EQ(second.ReadyTile(DomePart::kGround, 0, 5), nullptr);
    int fills = 0;
    const std::uint32_t* texels = second.Tile(DomePart::kGround, 0, 5, [&](std::uint32_t* out) {
      ++fills;
      out[0] = 0xFF000002u;
    });
    EXPECT_EQ(fills, 1);
    EXPECT_EQ(texels, first_texels);  // the same storage, blended afresh
    EXPECT_EQ(texels[0], 0xFF000002u);
    EXPECT_EQ(second.tiles_filled(), 1);
  }
  // Three frames at once need three regions; two come back as spares, the third is unmapped.
  {
    DomeTextureFrame a(l, pool), b(l, pool), c(l, pool);
    EXPECT_EQ(pool->spare(), 0);
  }
  EXPECT_EQ(pool->spare(), 2);
  // A pool made for another layout is not used (the frame maps its own storage).
  auto other = std::make_shared<DomeTexelPool>(bytes / 2, 2);
  { DomeTextureFrame d(l, other); }
  EXPECT_EQ(other->spare(), 0);
}

}  // namespace
}  // namespace excaview::scene
