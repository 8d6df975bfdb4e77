// The proposed view against the simulator's ground truth on flat ground: image similarity and
// the position of the calibration cloth's corners.
#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "calib/calib_io.h"
#include "sim/fidelity.h"
#include "sim/sim_rig.h"
#include "sim_world.h"

namespace excaview::sim {
namespace {

// 1024 px cameras: the 512 px test rig resolves too little of the ground's texture for an image
// comparison at 2 cm per pixel, and 2048 px would take the test suite several times longer.
using GroundTruthTest = SimWorldTest<1024>;

TEST_F(GroundTruthTest, FlatGroundMatchesTheTruth) {
  FidelityOptions options;
  options.time_s = 4.0;
  options.size_px = 400;  // 8 m x 8 m around the swing axis at 2 cm per pixel
  options.metres_per_pixel = 0.02;
  auto report = EvaluateFidelity(*sim_, *renderer_, options);
  ASSERT_TRUE(report.ok()) << report.status();
  std::printf("NCC %.4f over %ld px\n", report->ncc, report->ncc_px);
  EXPECT_GT(report->ncc_px, 30000);
  EXPECT_GE(report->ncc, 0.98);
}

struct ClothCorners {
  size_t found = 0, expected = 0;
  double mean_px = 0.0, worst_px = 0.0;
};

// The cloth's inner corners found in a 1 cm/px top view of it, against their true place.
void MeasureClothCorners(const Simulator& sim, const scene::Renderer& renderer, scene::DomeSampling dome,
                         ClothCorners* out) {
  const ClothSpec& cloth = sim.site().spec().cloth;
  const double t = 4.0;
  const scene::JointAngles angles = DiggingCycle::At(t);
  ASSERT_NEAR(angles.at("swing_joint"), 0.0, 1e-12);  // upper == base: the cloth is where it was laid
  auto images = sim.RenderCameras(angles);
  ASSERT_TRUE(images.ok());
  auto frame = renderer.PrepareFrame(angles, *images);
  ASSERT_TRUE(frame.ok());

  // An orthographic top view at 1 cm per pixel centred on the cloth.
  auto view = scene::ViewPreset("birdseye", 360, 300, 0.01);
  ASSERT_TRUE(view.ok());
  view->parent_from_view.translation() = Eigen::Vector3d(cloth.center.x(), cloth.center.y(), 12.0);
  cv::Mat rgb, gray;
  scene::RenderOptions options{scene::RenderMode::kProposed, scene::ArmStyle::kHidden};
  options.dome = dome;
  renderer.Render(**frame, *view, options, &rgb);
  cv::cvtColor(rgb, gray, cv::COLOR_RGB2GRAY);

  const cv::Size pattern(cloth.cols - 1, cloth.rows - 1);
  out->expected = static_cast<size_t>(pattern.area());
  std::vector<cv::Point2f> corners;
  ASSERT_TRUE(cv::findChessboardCorners(gray, pattern, corners, cv::CALIB_CB_ADAPTIVE_THRESH));
  cv::cornerSubPix(gray, corners, cv::Size(5, 5), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 50, 1e-3));

  // True inner corners projected into the view (OpenCV's corner coordinates put pixel centres
  // on integers, the project's on +0.5).
  const Eigen::Isometry3d view_from_upper = view->parent_from_view.inverse();
  double worst = 0.0, sum = 0.0;
  for (const cv::Point2f& c : corners) {
    double best = 1e9;
    for (int i = 1; i < cloth.rows; ++i) {
      for (int j = 1; j < cloth.cols; ++j) {
        const Eigen::Vector3d p(cloth.center.x() - 0.5 * cloth.rows * cloth.square_m + i * cloth.square_m,
                                cloth.center.y() - 0.5 * cloth.cols * cloth.square_m + j * cloth.square_m, 0.0);
        const Eigen::Vector3d q = view_from_upper * p;
        const double u = q.x() / view->metres_per_pixel + 0.5 * view->width - 0.5;
        const double v = q.y() / view->metres_per_pixel + 0.5 * view->height - 0.5;
        best = std::min(best, std::hypot(u - c.x, v - c.y));
      }
    }
    worst = std::max(worst, best);
    sum += best;
  }
  out->found = corners.size();
  out->mean_px = corners.empty() ? 0.0 : sum / corners.size();
  out->worst_px = worst;
  std::printf("cloth corners (%s): %zu found, mean error %.3f px, worst %.3f px at 1 cm/px\n",
              dome == scene::DomeSampling::kTexture ? "dome texture" : "cameras", corners.size(), out->mean_px, worst);
}

TEST_F(GroundTruthTest, ClothCornersLandWithinAPixelOfTheirTruePlace) {
  ClothCorners c;
  MeasureClothCorners(*sim_, *renderer_, scene::DomeSampling::kCameras, &c);
  EXPECT_EQ(c.found, c.expected);
  EXPECT_LT(c.worst_px, 1.0);
}

// The daemon's default: the dome texture, blended once per frame, resamples the cameras once
// more. The same targets hold through it.
TEST_F(GroundTruthTest, TheDomeTextureKeepsTheGroundAndTheClothInPlace) {
  auto textured = MakeTexturedRenderer();
  ASSERT_NE(textured, nullptr);
  FidelityOptions options;
  options.time_s = 4.0;
  options.size_px = 400;
  options.metres_per_pixel = 0.02;
  options.dome = scene::DomeSampling::kTexture;
  auto report = EvaluateFidelity(*sim_, *textured, options);
  ASSERT_TRUE(report.ok()) << report.status();
  std::printf("dome texture: NCC %.4f over %ld px\n", report->ncc, report->ncc_px);
  EXPECT_GT(report->ncc_px, 30000);
  EXPECT_GE(report->ncc, 0.98);

  ClothCorners c;
  MeasureClothCorners(*sim_, *textured, scene::DomeSampling::kTexture, &c);
  EXPECT_EQ(c.found, c.expected);
  EXPECT_LT(c.worst_px, 1.0);
  // Without a texture the renderer falls back to the cameras: the same numbers as above.
  ClothCorners fallback;
  MeasureClothCorners(*sim_, *renderer_, scene::DomeSampling::kTexture, &fallback);
  EXPECT_EQ(fallback.found, fallback.expected);
  EXPECT_LT(fallback.worst_px, 1.0);
}

TEST(SimulatedRig, ShippedRigFilesMatchTheGenerator) {
  for (int size : {2048, 512}) {
    const std::string file = std::string(EXCAVIEW_ASSETS_DIR) + "/sim_rig/" +
                             (size == 2048 ? "rig.yaml" : "rig_" + std::to_string(size) + ".yaml");
    auto shipped = scene::ReadRig(file);
    ASSERT_TRUE(shipped.ok()) << shipped.status();
    const scene::Rig made = MakeSimulatedRig(EXCAVIEW_ASSETS_DIR, size);
    ASSERT_EQ(shipped->cameras.size(), made.cameras.size());
    for (size_t c = 0; c < made.cameras.size(); ++c) {
      EXPECT_EQ(shipped->cameras[c].id, made.cameras[c].id);
      EXPECT_TRUE(shipped->cameras[c].upper_from_cam.isApprox(made.cameras[c].upper_from_cam, 1e-9)) << file;
      EXPECT_NEAR(shipped->cameras[c].model.MaxIncidenceRad(), made.cameras[c].model.MaxIncidenceRad(), 1e-9);
      for (double a = 0.0; a < 1.6; a += 0.2) {
        const Eigen::Vector3d ray(std::sin(a) * 0.6, std::sin(a) * 0.8, std::cos(a));
        Eigen::Vector2d p0, p1;
        ASSERT_TRUE(made.cameras[c].model.ImgFromCam(ray, &p0));
        ASSERT_TRUE(shipped->cameras[c].model.ImgFromCam(ray, &p1));
        EXPECT_LT((p0 - p1).norm(), 1e-6) << file << " camera " << c;
      }
    }
  }
}

}  // namespace
}  // namespace excaview::sim
