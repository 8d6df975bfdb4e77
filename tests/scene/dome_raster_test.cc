// The rasterised dome against a ray traced through every pixel centre with Embree: the same
// triangle, no pixel left out, for pinhole and orthographic views inside and outside the dome,
// views that look along the ground and views whose near triangles must be clipped.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <set>

#include "scene/dome.h"
#include "scene/dome_raster.h"
#include "scene/embree_device.h"
#include "scene/virtual_camera.h"

namespace excaview::scene {
namespace {

class DomeRasterTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto device = EmbreeDevice::Create();
    ASSERT_TRUE(device.ok());
    device_ = *device;
    DomeOptions o;
    o.target_vertices = 20000;
    auto dome = DomeMesh::Build(o);
    ASSERT_TRUE(dome.ok());
    dome_ = *dome;
    scene_ = device_->MakeTriangleScene(dome_.positions, dome_.indices);
  }

  // Pixels where the raster and the traced ray disagree, and where one of them finds nothing.
  struct Comparison {
    int pixels = 0, hits = 0, drawn = 0, different = 0, not_neighbours = 0, raster_only = 0, ray_only = 0;
  };
  Comparison Compare(const VirtualCamera& view) {
    DomeRaster raster;
    raster.Draw(dome_, view, view.parent_from_view.inverse().cast<float>());
    EXPECT_EQ(raster.width(), view.width);
    EXPECT_EQ(raster.height(), view.height);
    Comparison c;
    RTCIntersectContext context;
    for (int y = 0; y < view.height; ++y) {
      for (int x = 0; x < view.width; ++x) {
        Eigen::Vector3d o, d;
        view.RayInView(x + 0.5, y + 0.5, &o, &d);
        RTCRayHit rh = MakeRayHit((view.parent_from_view * o).cast<float>(), (view.parent_from_view.linear() * d).cast<float>());
        rtcInitIntersectContext(&context);
        rtcIntersect1(scene_.get(), &context, &rh);
        const bool ray_hit = rh.hit.geomID != RTC_INVALID_GEOMETRY_ID;
        const std::uint32_t drawn = raster.TriangleAt(x, y);
        const bool raster_hit = drawn != DomeRaster::kNoTriangle;
        ++c.pixels;
        c.hits += ray_hit;
        c.drawn += raster_hit;
        if (ray_hit && !raster_hit) ++c.ray_only;
        if (!ray_hit && raster_hit) ++c.raster_only;
        if (ray_hit && raster_hit && drawn != rh.hit.primID) {
          ++c.different;
          // On an edge either neighbour may win, but never a triangle elsewhere.
          std::set<std::uint32_t> a(&dome_.indices[3 * drawn], &dome_.indices[3 * drawn] + 3);
          bool shares = false;
          for (int k = 0; k < 3; ++k) shares |= a.count(dome_.indices[3 * rh.hit.primID + k]) > 0;
          c.not_neighbours += !shares;
        }
      }
    }
    return c;
  }

  std::shared_ptr<EmbreeDevice> device_;
  DomeMesh dome_;
  ScenePtr scene_;
};

TEST_F(DomeRasterTest, PinholeViewsInsideTheDomeSeeWhatRaysSee) {
  VirtualCamera view;
  view.width = 320;
  view.height = 200;
  view.horizontal_fov_deg = 100;
  const std::pair<Eigen::Vector3d, Eigen::Vector3d> eyes_and_targets[] = {
      {{-8, 3, 4}, {2, 0, 0}},        // an orbit view looking down at the machine
      {{0, 0, 1.5}, {5, 5, 1.4}},     // from the cab, along the ground to the wall
      {{3, -2, 0.05}, {-3, 2, 0.0}},  // 5 cm above the ground: the ground's triangles reach behind the eye
      {{0, 0, 20}, {0.1, 0, 0}},      // near the apex, straight down
  };
  for (const auto& [eye, target] : eyes_and_targets) {
    view.parent_from_view = LookAt(eye, target);
    const Comparison c = Compare(view);
    SCOPED_TRACE(testing::Message() << "eye " << eye.transpose());
    EXPECT_EQ(c.drawn, c.pixels);  // inside the dome every pixel sees it
    EXPECT_EQ(c.ray_only, 0);
    // Embree's ray-triangle test is not watertight: now and then a ray slips between two
    // triangles where the raster, in fixed point, leaves no gap.
    EXPECT_LE(c.raster_only, 1 + c.pixels / 10000);
    EXPECT_EQ(c.not_neighbours, 0);
    EXPECT_LE(c.different, c.pixels / 500);  // exact ties on shared edges only
  }
}

TEST_F(DomeRasterTest, ViewsFromOutsideFindTheSilhouetteAndBothFaces) {
  VirtualCamera view;
  view.width = 240;
  view.height = 180;
  view.horizontal_fov_deg = 70;
  view.parent_from_view = LookAt({-45, 10, 25}, {0, 0, 2});
  Comparison c = Compare(view);
  EXPECT_GT(c.hits, c.pixels / 10);        // the dome is in the picture
  EXPECT_LT(c.hits, c.pixels);             // and so is the sky around it
  EXPECT_LE(c.ray_only + c.raster_only, c.pixels / 1000);  // silhouette pixels only
  EXPECT_EQ(c.not_neighbours, 0);
  EXPECT_LE(c.different, c.pixels / 500);

  // Orthographic, from above the apex: the outside of the wall first, as for a ray.
  auto top = ViewPreset("birdseye", 200, 200, 0.25);
  ASSERT_TRUE(top.ok());
  top->parent_from_view.translation().z() = 30.0;
  c = Compare(*top);
  EXPECT_GT(c.hits, c.pixels / 2);
  EXPECT_LE(c.ray_only + c.raster_only, c.pixels / 1000);
  EXPECT_EQ(c.not_neighbours, 0);
  EXPECT_LE(c.different, c.pixels / 500);
}

TEST_F(DomeRasterTest, OrthographicBirdseyeInsideSeesTheGround) {
  auto view = ViewPreset("birdseye", 300, 300, 0.05);
  ASSERT_TRUE(view.ok());
  const Comparison c = Compare(*view);
  EXPECT_EQ(c.drawn, c.pixels);
  EXPECT_EQ(c.ray_only, 0);
  EXPECT_LE(c.raster_only, 1 + c.pixels / 10000);
  EXPECT_EQ(c.not_neighbours, 0);
  EXPECT_LE(c.different, c.pixels / 500);
}

TEST_F(DomeRasterTest, LookingAwayFromTheDomeDrawsNothing) {
  VirtualCamera view;
  view.width = 64;
  view.height = 48;
  view.horizontal_fov_deg = 60;
  view.parent_from_view = LookAt({0, 0, 60}, {0, 0, 100}, Eigen::Vector3d::UnitX());  // above it, looking up
  const Comparison c = Compare(view);
  EXPECT_EQ(c.hits, 0);
  EXPECT_EQ(c.raster_only, 0);
}

TEST_F(DomeRasterTest, ARedrawClearsWhatTheLastDrawLeft) {
  // A raster is reused for views of different size and content (the depth mesh's are shared by
  // all views) and clears only what its last draw can have written: a second draw must equal
  // a fresh raster's, and nothing drawn may lie outside bounds().
  VirtualCamera outside;
  outside.width = 240;
  outside.height = 180;
  outside.horizontal_fov_deg = 70;
  const Eigen::Isometry3d wide = LookAt({-45, 10, 25}, {0, 0, 2});     // the whole dome, sky around it
  const Eigen::Isometry3d corner = LookAt({-45, 10, 25}, {-30, -25, 0});  // the dome in one corner
  VirtualCamera inside = outside;
  inside.parent_from_view = LookAt({-8, 3, 4}, {2, 0, 0});  // every pixel
  VirtualCamera other_size = outside;
  other_size.width = 180;
  other_size.height = 240;
  other_size.parent_from_view = wide;
  VirtualCamera first = outside, second = outside;
  first.parent_from_view = wide;
  second.parent_from_view = corner;
  DomeRaster reused;
  for (const VirtualCamera& view : {inside, first, second, other_size, first, inside, second}) {
    reused.Draw(dome_, view, view.parent_from_view.inverse().cast<float>());
    DomeRaster fresh;
    fresh.Draw(dome_, view, view.parent_from_view.inverse().cast<float>());
    ASSERT_EQ(reused.triangles(), fresh.triangles());
    const DomeRaster::PixelBounds& b = reused.bounds();
    int drawn = 0, outside_bounds = 0;
    for (int y = 0; y < view.height; ++y) {
      for (int x = 0; x < view.width; ++x) {
        if (reused.TriangleAt(x, y) == DomeRaster::kNoTriangle) continue;
        ++drawn;
        outside_bounds += x < b.x0 || x > b.x1 || y < b.y0 || y > b.y1;
      }
    }
    EXPECT_GT(drawn, 0);
    EXPECT_EQ(outside_bounds, 0);
  }
  // The corner view leaves most of the frame empty: the bounds say so.
  reused.Draw(dome_, second, second.parent_from_view.inverse().cast<float>());
  const DomeRaster::PixelBounds& b = reused.bounds();
  EXPECT_LT((b.x1 - b.x0 + 1) * (b.y1 - b.y0 + 1), second.width * second.height * 3 / 4);
}

}  // namespace
}  // namespace excaview::scene

namespace excaview::scene {
namespace {

// The view the fast paths and the reference scan are compared in: 320 x 200 px, 80 degrees
// across, looking along +z of the meshes' frame.
VirtualCamera ComparisonView() {
  VirtualCamera view;
  view.width = 320;
  view.height = 200;
  view.horizontal_fov_deg = 80;
  return view;
}

// A cube of side 2 around `centre`, its 12 triangles wound outwards.
void OutwardCube(const Eigen::Vector3f& centre, std::vector<Eigen::Vector3f>* positions, std::vector<std::uint32_t>* indices) {
  const std::uint32_t base = static_cast<std::uint32_t>(positions->size());
  for (int i = 0; i < 8; ++i) {
    positions->push_back(centre + Eigen::Vector3f(i & 1 ? 1.0f : -1.0f, i & 2 ? 1.0f : -1.0f, i & 4 ? 1.0f : -1.0f));
  }
  // Per axis and side, the face's corners in order around it; each quad is two triangles,
  // turned where their normal would point inwards.
  const std::uint32_t quads[6][4] = {{0, 2, 6, 4}, {1, 3, 7, 5}, {0, 1, 5, 4}, {2, 3, 7, 6}, {0, 1, 3, 2}, {4, 5, 7, 6}};
  for (const auto& q : quads) {
    const std::uint32_t halves[2][3] = {{q[0], q[1], q[2]}, {q[0], q[2], q[3]}};
    for (const auto& t : halves) {
      std::uint32_t a = base + t[0], b = base + t[1], c = base + t[2];
      const Eigen::Vector3f& pa = (*positions)[a];
      const Eigen::Vector3f n = ((*positions)[b] - pa).cross((*positions)[c] - pa);
      if (n.dot(pa - centre) < 0.0f) std::swap(b, c);
      indices->insert(indices->end(), {a, b, c});
    }
  }
}

TEST(DomeRasterFaces, FrontFacesAloneCoverAClosedMeshSeenFromOutside) {
  VirtualCamera view = ComparisonView();
  const Eigen::Isometry3f view_from_mesh = Eigen::Isometry3f::Identity();
  std::vector<Eigen::Vector3f> positions;
  std::vector<std::uint32_t> indices;
  OutwardCube({0.5f, -0.3f, 6.0f}, &positions, &indices);  // in front of the eye
  OutwardCube({0.0f, 0.0f, 0.0f}, &positions, &indices);   // around the eye
  auto drawn = [](const DomeRaster& r, std::uint32_t first, std::uint32_t last) {
    int n = 0;
    for (std::uint32_t t : r.triangles()) n += t != DomeRaster::kNoTriangle && t >= first && t < last;
    return n;
  };
  for (auto projection : {Projection::kPinhole, Projection::kOrthographic}) {
    view.projection = projection;
    view.metres_per_pixel = 0.02;
    DomeRaster both, front, mixed;
    // Only the cube in front: seen from outside, front faces alone give every pixel the
    // triangle both faces give it.
    const std::vector<std::uint32_t> first_cube(indices.begin(), indices.begin() + 36);
    DomeRaster::FaceRanges one{{0, 12}, {1}};
    both.Draw(positions, first_cube, view, view_from_mesh);
    front.Draw(positions, first_cube, view, view_from_mesh, &one);
    EXPECT_GT(drawn(both, 0, 12), 1000);
    EXPECT_EQ(front.triangles(), both.triangles());
    // With the eye inside the second cube every face of it is a back face: front faces alone
    // drop it, a range marked for both faces keeps it.
    DomeRaster::FaceRanges all_front{{0, 12, 24}, {1, 1}}, inside_both{{0, 12, 24}, {1, 0}};
    front.Draw(positions, indices, view, view_from_mesh, &all_front);
    mixed.Draw(positions, indices, view, view_from_mesh, &inside_both);
    both.Draw(positions, indices, view, view_from_mesh);
    if (projection == Projection::kPinhole) {
      EXPECT_EQ(drawn(front, 12, 24), 0);
      EXPECT_GT(drawn(both, 12, 24), 1000);
    }
    EXPECT_EQ(mixed.triangles(), both.triangles());
  }
}

TEST(DomeRasterSpans, WideTrianglesCoverExactlyWhatTheBoxScanCovers) {
  // Wide triangles are scanned in row spans cut by their edge functions; the spans must give
  // the pixels, ties and depth winners of the per-pixel edge tests bit for bit. Random
  // overlapping triangles of every size and slope (slivers included), some reaching past the
  // view's edges, some seen edge-on.
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> xy(-6.0f, 6.0f), z(3.0f, 12.0f), size(0.01f, 5.0f);
  std::vector<Eigen::Vector3f> positions;
  std::vector<std::uint32_t> indices;
  for (int t = 0; t < 600; ++t) {
    const Eigen::Vector3f c(xy(rng), xy(rng), z(rng));
    const float s = size(rng);
    for (int k = 0; k < 3; ++k) {
      positions.push_back(c + s * Eigen::Vector3f(xy(rng), xy(rng), 0.2f * xy(rng)) / 6.0f);
      indices.push_back(static_cast<std::uint32_t>(positions.size() - 1));
    }
  }
  // Shared edges: a fan of thin triangles around one vertex, and a strip.
  const std::uint32_t hub = static_cast<std::uint32_t>(positions.size());
  positions.push_back({0.3f, -0.2f, 5.0f});
  for (int k = 0; k <= 40; ++k) {
    const float a = 2.0f * static_cast<float>(M_PI) * k / 40.0f;
    positions.push_back({0.3f + 3.0f * std::cos(a), -0.2f + 2.0f * std::sin(a), 5.0f + 0.5f * std::sin(3 * a)});
  }
  for (std::uint32_t k = 0; k < 40; ++k) {
    indices.insert(indices.end(), {hub, hub + 1 + k, hub + 2 + k});
  }
  VirtualCamera view = ComparisonView();
  const Eigen::Isometry3f view_from_mesh = Eigen::Isometry3f::Identity();
  DomeRaster spans, box;
  box.set_reference_scan(true);
  spans.Draw(positions, indices, view, view_from_mesh);
  box.Draw(positions, indices, view, view_from_mesh);
  int drawn = 0;
  for (std::uint32_t t : box.triangles()) drawn += t != DomeRaster::kNoTriangle;
  EXPECT_GT(drawn, view.width * view.height / 2);  // the test covers most of the view
  EXPECT_EQ(spans.triangles(), box.triangles());
  // The same for an orthographic view, and for a redraw into the same rasters.
  view.projection = Projection::kOrthographic;
  view.metres_per_pixel = 0.04;
  spans.Draw(positions, indices, view, view_from_mesh);
  box.Draw(positions, indices, view, view_from_mesh);
  EXPECT_EQ(spans.triangles(), box.triangles());
}

TEST(DomeRasterSplats, TinyTrianglesCoverAndWinWhatTheirScanWould) {
  // Triangles with a few pixel centres in their box are tested at those centres and keep
  // their nearness there, without a depth plane or a scan: the same pixels, the same depth
  // winners as scanning them. A dense cloud of tiny overlapping triangles (a pixel or two
  // across, some slivers, some with no centre inside), over a few large ones.
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> xy(-4.0f, 4.0f), z(3.0f, 12.0f), unit(-1.0f, 1.0f), size(0.002f, 0.06f);
  std::vector<Eigen::Vector3f> positions;
  std::vector<std::uint32_t> indices;
  auto add = [&](const Eigen::Vector3f& a, const Eigen::Vector3f& b, const Eigen::Vector3f& c) {
    for (const Eigen::Vector3f& p : {a, b, c}) {
      positions.push_back(p);
      indices.push_back(static_cast<std::uint32_t>(positions.size() - 1));
    }
  };
  constexpr std::uint32_t kTiny = 60000;
  for (std::uint32_t t = 0; t < kTiny; ++t) {
    const Eigen::Vector3f c(xy(rng), xy(rng), z(rng));
    const float s = size(rng) * c.z() / 6.0f;  // up to about 3 px across
    add(c + s * Eigen::Vector3f(unit(rng), unit(rng), unit(rng)), c + s * Eigen::Vector3f(unit(rng), unit(rng), unit(rng)),
        c + s * Eigen::Vector3f(unit(rng), unit(rng), unit(rng)));
  }
  for (int t = 0; t < 10; ++t) {
    const Eigen::Vector3f c(xy(rng), xy(rng), 13.0f + z(rng));  // mostly behind the tiny ones
    add(c + Eigen::Vector3f(unit(rng), unit(rng), 0.3f * unit(rng)) * 3.0f,
        c + Eigen::Vector3f(unit(rng), unit(rng), 0.3f * unit(rng)) * 3.0f,
        c + Eigen::Vector3f(unit(rng), unit(rng), 0.3f * unit(rng)) * 3.0f);
  }
  VirtualCamera view = ComparisonView();
  const Eigen::Isometry3f view_from_mesh = Eigen::Isometry3f::Identity();
  DomeRaster fast, reference;
  reference.set_reference_scan(true);
  for (Projection projection : {Projection::kPinhole, Projection::kOrthographic}) {
    view.projection = projection;
    view.metres_per_pixel = 0.03;
    fast.Draw(positions, indices, view, view_from_mesh);
    reference.Draw(positions, indices, view, view_from_mesh);
    int drawn = 0, tiny = 0;
    for (std::uint32_t t : reference.triangles()) {
      drawn += t != DomeRaster::kNoTriangle;
      tiny += t != DomeRaster::kNoTriangle && t < kTiny;
    }
    EXPECT_GT(tiny, view.width * view.height / 5);  // the tiny ones decide much of the view
    EXPECT_GT(drawn, tiny);
    EXPECT_EQ(fast.triangles(), reference.triangles());
  }
}

TEST(DomeRasterNarrow, EightAndFourWideScansCoverWhatTheBoxScanCovers) {
  // Triangles under 8 pixels wide with more than a splat's centres in their box are scanned a
  // vector per row: eight pixels at a time where the CPU has AVX2, four otherwise. Both must
  // name the same triangle at every pixel as the reference. Slivers and small fat triangles
  // at every orientation, overlapping several deep, some against the view's right edge
  // (where an eight-wide vector would run past the row and the narrower loop takes over).
  std::mt19937 rng(23);
  std::uniform_real_distribution<float> xy(-4.0f, 4.0f), z(3.0f, 12.0f), unit(-1.0f, 1.0f), size(0.03f, 0.1f);
  std::vector<Eigen::Vector3f> positions;
  std::vector<std::uint32_t> indices;
  for (int t = 0; t < 60000; ++t) {
    // One in ten on the view's right edge, 6 m away: x = 6 tan(40 deg) = 5.03 m in the
    // pinhole, and the orthographic view below is as wide there.
    const bool edge = t % 10 == 0;
    const Eigen::Vector3f c(edge ? 4.98f + 0.05f * unit(rng) : xy(rng), xy(rng), edge ? 6.0f : z(rng));
    const float s = size(rng) * c.z() / 6.0f;  // about 2 to 7 px across
    const Eigen::Vector3f along(unit(rng), unit(rng), 0.3f * unit(rng));
    const float thin = (t & 1) ? 0.15f : 1.0f;  // half of them slivers
    for (const Eigen::Vector3f& p : {Eigen::Vector3f(c + s * along), Eigen::Vector3f(c - s * along),
                                      Eigen::Vector3f(c + thin * s * Eigen::Vector3f(unit(rng), unit(rng), unit(rng)))}) {
      positions.push_back(p);
      indices.push_back(static_cast<std::uint32_t>(positions.size() - 1));
    }
  }
  VirtualCamera view = ComparisonView();
  const Eigen::Isometry3f view_from_mesh = Eigen::Isometry3f::Identity();
  DomeRaster eight, four, reference;
  eight.set_avx2(true);  // where the CPU has it; otherwise this is the four-wide path again
  four.set_avx2(false);
  reference.set_reference_scan(true);
  for (Projection projection : {Projection::kPinhole, Projection::kOrthographic}) {
    view.projection = projection;
    view.metres_per_pixel = 5.03 / 160.0;
    eight.Draw(positions, indices, view, view_from_mesh);
    four.Draw(positions, indices, view, view_from_mesh);
    reference.Draw(positions, indices, view, view_from_mesh);
    int drawn = 0, right_edge = 0;
    for (int y = 0; y < view.height; ++y) {
      for (int x = 0; x < view.width; ++x) {
        const bool d = reference.TriangleAt(x, y) != DomeRaster::kNoTriangle;
        drawn += d;
        right_edge += d && x >= view.width - 8;
      }
    }
    EXPECT_GT(drawn, view.width * view.height / 3);
    EXPECT_GT(right_edge, 8 * view.height / 4);
    // The two widths run the same integer tests and float operations: the same picture.
    EXPECT_EQ(eight.triangles(), four.triangles());
    // Against the reference, only depth ties may differ: a splat's nearness comes from its
    // edge functions, the scan's from the depth plane, and where two triangles meet within
    // a float's rounding either may win (one pixel of the orthographic view here). A wrong
    // edge or lane would differ along whole rows.
    int differ = 0;
    for (size_t p = 0; p < reference.triangles().size(); ++p) differ += four.triangles()[p] != reference.triangles()[p];
    EXPECT_LE(differ, 3);
  }
}

}  // namespace
}  // namespace excaview::scene
