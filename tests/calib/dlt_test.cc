// DLT: a synthetic camera with known K, R, t must come back exactly from exact pairs and to the
// noise level from noisy ones; input that does not determine a camera must be an error; the
// point-pair CSV reader names the file and line of every kind of bad row.
#include "calib/dlt.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "calib/rigid.h"
#include "test_data.h"

namespace excaview::calib {
namespace {

using ::testing::HasSubstr;
using testing::Measured;
using testing::ScratchDir;
using testing::WriteText;

constexpr int kWidth = 1280;
constexpr int kHeight = 720;

// A camera on a machine's cab: 3 m up, looking forward and 0.3 rad down, slightly turned. The
// world is REP-103 (x forward, y left, z up); the camera frame x right, y down, z forward.
struct SyntheticCamera {
  Eigen::Matrix3d K;
  Eigen::Isometry3d cam_from_world;

  static SyntheticCamera Default() {
    SyntheticCamera camera;
    // Unequal focal lengths and an off-centre principal point so that swapped entries show.
    camera.K << 910.0, 0.0, 652.5, 0.0, 905.0, 347.5, 0.0, 0.0, 1.0;
    Eigen::Matrix3d cam_from_body;
    cam_from_body << 0, -1, 0, 0, 0, -1, 1, 0, 0;
    const Eigen::Isometry3d world_from_body =
        IsometryFromXyzRpy(Eigen::Vector3d(0.4, -0.2, 3.0), Eigen::Vector3d(0.02, 0.3, 0.1));
    camera.cam_from_world = Eigen::Isometry3d(cam_from_body) * world_from_body.inverse();
    return camera;
  }

  ProjectionMatrix P() const {
    ProjectionMatrix p;
    p << K * cam_from_world.linear(), K * cam_from_world.translation();
    return p;
  }
  Eigen::Vector2d Project(const Eigen::Vector3d& world) const {
    return (K * (cam_from_world * world)).hnormalized();
  }
  bool InImage(const Eigen::Vector3d& world) const {
    if ((cam_from_world * world).z() <= 0.1) return false;
    const Eigen::Vector2d pixel = Project(world);
    return pixel.x() >= 0 && pixel.y() >= 0 && pixel.x() <= kWidth && pixel.y() <= kHeight;
  }
};

// Points the camera sees in a box 6 - 30 m ahead, 16 m wide, from the ground to `height` m
// (poles and walls, so the set spans depth unless height is 0).
std::vector<Eigen::Vector3d> VisiblePoints(const SyntheticCamera& camera, int count, double height,
                                           std::mt19937* rng) {
  std::uniform_real_distribution<double> x(6.0, 30.0), y(-8.0, 8.0), z(0.0, 1.0);
  std::vector<Eigen::Vector3d> points;
  while (static_cast<int>(points.size()) < count) {
    const Eigen::Vector3d p(x(*rng), y(*rng), height * z(*rng));
    if (camera.InImage(p)) points.push_back(p);
  }
  return points;
}

std::vector<Eigen::Vector2d> Pixels(const SyntheticCamera& camera,
                                    const std::vector<Eigen::Vector3d>& world, double noise_px,
                                    std::mt19937* rng) {
  std::normal_distribution<double> noise(0.0, noise_px);
  std::vector<Eigen::Vector2d> pixels;
  for (const Eigen::Vector3d& p : world) {
    const Eigen::Vector2d exact = camera.Project(p);
    pixels.push_back(
        noise_px > 0.0 ? Eigen::Vector2d(exact.x() + noise(*rng), exact.y() + noise(*rng)) : exact);
  }
  return pixels;
}

// The relative distance of two projection matrices as projective objects: each scaled as
// SolveDlt scales (unit-norm left part of the last row) with its sign left as it is.
double RelativeDifference(const ProjectionMatrix& a, const ProjectionMatrix& b) {
  const ProjectionMatrix na = a / a.row(2).head<3>().norm();
  const ProjectionMatrix nb = b / b.row(2).head<3>().norm();
  return (na - nb).norm() / nb.norm();
}

std::string Message(const absl::Status& status) { return std::string(status.message()); }

// --- SolveDlt ---------------------------------------------------------------------------------

TEST(SolveDltTest, ExactPairsGiveTheTrueCamera) {
  const SyntheticCamera camera = SyntheticCamera::Default();
  std::mt19937 rng(11);
  const std::vector<Eigen::Vector3d> world = VisiblePoints(camera, 25, 4.0, &rng);
  const absl::StatusOr<DltResult> dlt = SolveDlt(world, Pixels(camera, world, 0.0, &rng));
  ASSERT_TRUE(dlt.ok()) << dlt.status();
  ::testing::Test::RecordProperty("exact_rms_px", Measured(dlt->rms_px));
  EXPECT_EQ(dlt->points, 25);
  EXPECT_LT(dlt->rms_px, 0.5);   // the requirement
  EXPECT_LT(dlt->rms_px, 1e-8);  // what exact arithmetic allows
  EXPECT_LT(dlt->max_px, 1e-8);
  // The true P has K(2, 2) = 1 and a rotation, so its scale is already SolveDlt's.
  EXPECT_LT(RelativeDifference(dlt->P, camera.P()), 1e-10);
  EXPECT_LT((dlt->P - camera.P()).norm() / camera.P().norm(), 1e-10);
  // With that scale the last row gives each point's depth in metres.
  for (const Eigen::Vector3d& p : world) {
    ASSERT_NEAR(dlt->P.row(2).dot(p.homogeneous()), (camera.cam_from_world * p).z(), 1e-9);
  }
}

TEST(SolveDltTest, SixPairsAreEnough) {
  const SyntheticCamera camera = SyntheticCamera::Default();
  std::mt19937 rng(12);
  const std::vector<Eigen::Vector3d> world = VisiblePoints(camera, 6, 4.0, &rng);
  const absl::StatusOr<DltResult> dlt = SolveDlt(world, Pixels(camera, world, 0.0, &rng));
  ASSERT_TRUE(dlt.ok()) << dlt.status();
  EXPECT_LT(dlt->rms_px, 1e-8);
  EXPECT_LT(RelativeDifference(dlt->P, camera.P()), 1e-9);
}

TEST(SolveDltTest, NoisyPairsGiveRmsAtTheNoiseLevel) {
  const SyntheticCamera camera = SyntheticCamera::Default();
  std::mt19937 rng(13);
  constexpr int kPoints = 200;
  constexpr double kSigma = 0.5;  // per coordinate
  const std::vector<Eigen::Vector3d> world = VisiblePoints(camera, kPoints, 4.0, &rng);
  const absl::StatusOr<DltResult> dlt = SolveDlt(world, Pixels(camera, world, kSigma, &rng));
  ASSERT_TRUE(dlt.ok()) << dlt.status();
  // 2N residuals less 11 fitted parameters: rms of the distance = sigma sqrt((2N - 11) / N).
  // Per-coordinate rms, or a mean instead of a root mean square, would miss by 30 % or more.
  const double expected = kSigma * std::sqrt((2.0 * kPoints - 11.0) / kPoints);
  ::testing::Test::RecordProperty("noisy_rms_px", Measured(dlt->rms_px));
  EXPECT_NEAR(dlt->rms_px, expected, 0.08 * expected);
  // The camera predicts fresh points (exact pixels) far better than the noise: 11 parameters
  // from 400 measurements average most of it away.
  std::mt19937 probe_rng(14);
  double sum_squared = 0.0;
  const std::vector<Eigen::Vector3d> probes = VisiblePoints(camera, 500, 4.0, &probe_rng);
  for (const Eigen::Vector3d& p : probes) {
    sum_squared += std::pow(ReprojectionErrorPx(dlt->P, p, camera.Project(p)), 2);
  }
  const double prediction_rms = std::sqrt(sum_squared / probes.size());
  ::testing::Test::RecordProperty("noisy_prediction_rms_px", Measured(prediction_rms));
  EXPECT_LT(prediction_rms, 0.25);
}

TEST(SolveDltTest, FivePairsAreTooFew) {
  const SyntheticCamera camera = SyntheticCamera::Default();
  std::mt19937 rng(15);
  const std::vector<Eigen::Vector3d> world = VisiblePoints(camera, 5, 4.0, &rng);
  const absl::StatusOr<DltResult> dlt = SolveDlt(world, Pixels(camera, world, 0.0, &rng));
  EXPECT_EQ(dlt.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(Message(dlt.status()), HasSubstr("at least 6 point pairs, got 5"));
  EXPECT_THAT(Message(SolveDlt({}, {}).status()), HasSubstr("got 0"));
}

TEST(SolveDltTest, MismatchedAndNonFiniteInputAreErrors) {
  const SyntheticCamera camera = SyntheticCamera::Default();
  std::mt19937 rng(16);
  const std::vector<Eigen::Vector3d> world = VisiblePoints(camera, 10, 4.0, &rng);
  std::vector<Eigen::Vector2d> pixels = Pixels(camera, world, 0.0, &rng);
  pixels.pop_back();
  EXPECT_THAT(Message(SolveDlt(world, pixels).status()), HasSubstr("10 world points and 9 pixels"));
  pixels.push_back({std::nan(""), 3.0});
  EXPECT_THAT(Message(SolveDlt(world, pixels).status()), HasSubstr("pair 10 holds a non-finite"));
}

TEST(SolveDltTest, CoplanarPointsAreDegenerate) {
  // On a tilted plane, not an axis-aligned one, so a zero coordinate column cannot give it away.
  const SyntheticCamera camera = SyntheticCamera::Default();
  std::mt19937 rng(17);
  const Eigen::Isometry3d tilt =
      IsometryFromXyzRpy(Eigen::Vector3d(2.0, 0.0, 0.5), Eigen::Vector3d(0.2, -0.1, 0.3));
  std::uniform_real_distribution<double> x(6.0, 30.0), y(-8.0, 8.0);
  std::vector<Eigen::Vector3d> world;
  while (world.size() < 30) {
    const Eigen::Vector3d p = tilt * Eigen::Vector3d(x(rng), y(rng), 0.0);
    if (camera.InImage(p)) world.push_back(p);
  }
  const absl::StatusOr<DltResult> dlt = SolveDlt(world, Pixels(camera, world, 0.0, &rng));
  EXPECT_EQ(dlt.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(Message(dlt.status()), HasSubstr("degenerate configuration"));
  EXPECT_THAT(Message(dlt.status()), HasSubstr("coplanar"));
}

TEST(SolveDltTest, CollinearAndCoincidentPointsAreDegenerate) {
  const SyntheticCamera camera = SyntheticCamera::Default();
  std::vector<Eigen::Vector3d> line;
  for (int i = 0; i < 12; ++i) line.push_back(Eigen::Vector3d(8.0 + i, -2.0 + 0.3 * i, 0.1 * i));
  std::mt19937 rng(18);
  EXPECT_THAT(Message(SolveDlt(line, Pixels(camera, line, 0.0, &rng)).status()),
              HasSubstr("collinear"));
  const std::vector<Eigen::Vector3d> one_place(8, Eigen::Vector3d(12.0, 1.0, 0.5));
  EXPECT_THAT(Message(SolveDlt(one_place, Pixels(camera, one_place, 0.0, &rng)).status()),
              HasSubstr("all 8 world points are at the same place"));
}

TEST(SolveDltTest, NearlyCoplanarNoisyPointsAreAnErrorNotAGuess) {
  // 2 cm of relief over 24 m with 0.5 px noise: the pixels cannot fix P off the plane (a least
  // squares answer would be off by thousands of pixels 2 m up). The same shape with exact
  // pixels does determine P, and must not be refused.
  const SyntheticCamera camera = SyntheticCamera::Default();
  std::mt19937 rng(19);
  const std::vector<Eigen::Vector3d> world = VisiblePoints(camera, 50, 0.02, &rng);
  const absl::StatusOr<DltResult> noisy = SolveDlt(world, Pixels(camera, world, 0.5, &rng));
  EXPECT_EQ(noisy.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(Message(noisy.status()), HasSubstr("do not determine P"));
  const absl::StatusOr<DltResult> exact = SolveDlt(world, Pixels(camera, world, 0.0, &rng));
  ASSERT_TRUE(exact.ok()) << exact.status();
  EXPECT_LT(RelativeDifference(exact->P, camera.P()), 1e-8);
}

TEST(SolveDltTest, PointsOnBothSidesOfTheCameraAreAnError) {
  // A pinhole's equations hold for a point behind it too (with both pixel signs flipped), so
  // the fit is exact; only the depth check can tell that no real camera saw these.
  const SyntheticCamera camera = SyntheticCamera::Default();
  std::mt19937 rng(20);
  std::vector<Eigen::Vector3d> world = VisiblePoints(camera, 20, 4.0, &rng);
  const Eigen::Vector3d centre = camera.cam_from_world.inverse().translation();
  world.push_back(centre - 0.5 * (world[0] - centre));
  world.push_back(centre - 0.8 * (world[1] - centre));
  const absl::StatusOr<DltResult> dlt = SolveDlt(world, Pixels(camera, world, 0.0, &rng));
  EXPECT_EQ(dlt.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(Message(dlt.status()), HasSubstr("2 of the 22 points lie behind the fitted camera"));
  EXPECT_THAT(Message(dlt.status()), HasSubstr("the first is pair 21"));
}

TEST(SolveDltTest, OrthographicPixelsAreNotAPinhole) {
  // u, v affine in X, Y, Z: the exact DLT solution is P with last row (0, 0, 0, 1).
  std::mt19937 rng(23);
  const std::vector<Eigen::Vector3d> world =
      VisiblePoints(SyntheticCamera::Default(), 20, 4.0, &rng);
  std::vector<Eigen::Vector2d> pixels;
  for (const Eigen::Vector3d& p : world) {
    pixels.push_back({640.0 - 40.0 * p.y() + 3.0 * p.x(), 500.0 - 40.0 * p.z() + 5.0 * p.x()});
  }
  const absl::StatusOr<DltResult> dlt = SolveDlt(world, pixels);
  EXPECT_EQ(dlt.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(Message(dlt.status()), HasSubstr("camera at infinity"));
}

TEST(SolveDltTest, SurveyCoordinatesFarFromTheOriginLoseNothing) {
  // UTM-like eastings and northings: without normalisation B^T B's entries span ~1e26 and the
  // smallest eigenvector drowns in rounding; normalised, the far frame matches the local one.
  const SyntheticCamera local = SyntheticCamera::Default();
  const Eigen::Vector3d offset(451234.0, 5612345.0, 312.0);
  SyntheticCamera far = local;
  far.cam_from_world = local.cam_from_world * Eigen::Translation3d(-offset);
  std::mt19937 rng(21);
  const std::vector<Eigen::Vector3d> local_world = VisiblePoints(local, 40, 4.0, &rng);
  std::vector<Eigen::Vector3d> far_world;
  for (const Eigen::Vector3d& p : local_world) far_world.push_back(p + offset);
  const std::vector<Eigen::Vector2d> exact = Pixels(local, local_world, 0.0, &rng);
  const std::vector<Eigen::Vector2d> noisy = Pixels(local, local_world, 0.5, &rng);

  const absl::StatusOr<DltResult> far_exact = SolveDlt(far_world, exact);
  ASSERT_TRUE(far_exact.ok()) << far_exact.status();
  ::testing::Test::RecordProperty("far_exact_rms_px", Measured(far_exact->rms_px));
  EXPECT_LT(far_exact->rms_px, 1e-6);
  EXPECT_LT(RelativeDifference(far_exact->P, far.P()), 1e-8);

  const absl::StatusOr<DltResult> local_noisy = SolveDlt(local_world, noisy);
  const absl::StatusOr<DltResult> far_noisy = SolveDlt(far_world, noisy);
  ASSERT_TRUE(local_noisy.ok()) << local_noisy.status();
  ASSERT_TRUE(far_noisy.ok()) << far_noisy.status();
  EXPECT_NEAR(far_noisy->rms_px, local_noisy->rms_px, 1e-6);
}

// --- DecomposeProjection ----------------------------------------------------------------------

TEST(DltDecompositionTest, RecoversKRotationAndTranslationAtAnyPositiveScale) {
  SyntheticCamera camera = SyntheticCamera::Default();
  camera.K(0, 1) = 1.5;  // a skew, so that it is not silently dropped
  for (double scale : {1.0, 1e-3, 42.0}) {
    const absl::StatusOr<PinholeDecomposition> d = DecomposeProjection(scale * camera.P());
    ASSERT_TRUE(d.ok()) << d.status();
    EXPECT_LT((d->K - camera.K).norm(), 1e-9 * camera.K.norm()) << "scale " << scale << "\n"
                                                                << d->K;
    EXPECT_LT((d->cam_from_world.linear() - camera.cam_from_world.linear()).norm(), 1e-12);
    EXPECT_LT((d->cam_from_world.translation() - camera.cam_from_world.translation()).norm(), 1e-9);
    EXPECT_NEAR(d->cam_from_world.linear().determinant(), 1.0, 1e-12);
  }
}

TEST(DltDecompositionTest, NoisyDltGivesCloseIntrinsicsAndPose) {
  const SyntheticCamera camera = SyntheticCamera::Default();
  std::mt19937 rng(22);
  const std::vector<Eigen::Vector3d> world = VisiblePoints(camera, 200, 4.0, &rng);
  const absl::StatusOr<DltResult> dlt = SolveDlt(world, Pixels(camera, world, 0.5, &rng));
  ASSERT_TRUE(dlt.ok()) << dlt.status();
  const absl::StatusOr<PinholeDecomposition> d = DecomposeProjection(dlt->P);
  ASSERT_TRUE(d.ok()) << d.status();
  // Loose, because DLT is not a bundle adjustment; they catch a transposed K or a lost sign.
  EXPECT_NEAR(d->K(0, 0), camera.K(0, 0), 15.0);
  EXPECT_NEAR(d->K(1, 1), camera.K(1, 1), 15.0);
  EXPECT_NEAR(d->K(0, 2), camera.K(0, 2), 10.0);
  EXPECT_NEAR(d->K(1, 2), camera.K(1, 2), 10.0);
  EXPECT_NEAR(d->K(0, 1), 0.0, 3.0);
  const Eigen::AngleAxisd rotation_error(d->cam_from_world.linear() *
                                         camera.cam_from_world.linear().transpose());
  EXPECT_LT(rotation_error.angle(), 0.005);
  const Eigen::Vector3d centre = d->cam_from_world.inverse().translation();
  EXPECT_LT((centre - camera.cam_from_world.inverse().translation()).norm(), 0.05);
}

TEST(DltDecompositionTest, MirroredAndSingularMatricesAreErrors) {
  const SyntheticCamera camera = SyntheticCamera::Default();
  // Swapping u and v in every pair gives a P that fits but maps a mirrored world.
  ProjectionMatrix swapped = camera.P();
  swapped.row(0).swap(swapped.row(1));
  const absl::StatusOr<PinholeDecomposition> mirrored = DecomposeProjection(swapped);
  EXPECT_EQ(mirrored.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(Message(mirrored.status()), HasSubstr("mirrored"));

  ProjectionMatrix affine = camera.P();
  affine.row(2).head<3>().setZero();
  EXPECT_THAT(Message(DecomposeProjection(affine).status()), HasSubstr("singular"));
  affine(0, 0) = std::numeric_limits<double>::infinity();
  EXPECT_THAT(Message(DecomposeProjection(affine).status()), HasSubstr("non-finite"));
}

// --- ReadPointPairsCsv ------------------------------------------------------------------------

TEST(DltPairsCsvTest, ReadsRowsWithTheirLineNumbers) {
  const std::filesystem::path path =
      WriteText(ScratchDir() / "pairs.csv",
                "\xEF\xBB\xBF# surveyed 2024-05-02, total station\r\n"
                "X,Y,Z,u,v\r\n"
                "1.5,-2,0.25,100.5,200\r\n"
                "\r\n"
                " 3e1 , 4 ,5, 6.25 ,7 \r\n"
                "# a comment between rows\n"
                "-1,-2,-3,-4,-5");  // no final newline
  const absl::StatusOr<std::vector<PointPair>> pairs = ReadPointPairsCsv(path);
  ASSERT_TRUE(pairs.ok()) << pairs.status();
  ASSERT_EQ(pairs->size(), 3u);
  EXPECT_EQ((*pairs)[0].world, Eigen::Vector3d(1.5, -2.0, 0.25));
  EXPECT_EQ((*pairs)[0].pixel, Eigen::Vector2d(100.5, 200.0));
  EXPECT_EQ((*pairs)[0].line, 3);
  EXPECT_EQ((*pairs)[1].world, Eigen::Vector3d(30.0, 4.0, 5.0));
  EXPECT_EQ((*pairs)[1].pixel, Eigen::Vector2d(6.25, 7.0));
  EXPECT_EQ((*pairs)[1].line, 5);
  EXPECT_EQ((*pairs)[2].line, 7);
  EXPECT_EQ((*pairs)[2].pixel, Eigen::Vector2d(-4.0, -5.0));
}

TEST(DltPairsCsvTest, MissingFileAndDirectoryAreNotFound) {
  const std::filesystem::path missing = ScratchDir() / "no_such_pairs.csv";
  const absl::StatusOr<std::vector<PointPair>> pairs = ReadPointPairsCsv(missing);
  EXPECT_EQ(pairs.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(Message(pairs.status()), HasSubstr(missing.string()));
  EXPECT_EQ(ReadPointPairsCsv(ScratchDir()).status().code(), absl::StatusCode::kNotFound);
}

struct BadCsvCase {
  const char* name;
  const char* text;
  const char* location;  // ":line:" after the file name, or ": " for the whole file
  const char* message;
};

const BadCsvCase kBadCsv[] = {
    {"empty", "", ": ", "no header 'X,Y,Z,u,v'"},
    {"only_comments", "# nothing\n\n", ": ", "no header"},
    {"no_header", "1,2,3,4,5\n", ":1: ", "expected the header 'X,Y,Z,u,v', found '1,2,3,4,5'"},
    {"swapped_columns", "X,Y,Z,v,u\n1,2,3,4,5\n", ":1: ", "found 'X,Y,Z,v,u'"},
    {"semicolons", "X;Y;Z;u;v\n", ":1: ", "expected the header"},
    {"extra_column", "X,Y,Z,u,v,w\n", ":1: ", "expected the header"},
    {"four_fields", "X,Y,Z,u,v\n1,2,3,4,5\n\n1,2,3,4\n",
     ":4: ", "expected 5 comma-separated numbers (X,Y,Z,u,v), found 4 fields"},
    {"six_fields", "X,Y,Z,u,v\n1,2,3,4,5,6\n", ":2: ", "found 6 fields"},
    {"not_a_number", "X,Y,Z,u,v\n1,2,3,4,5\n1,2,3x,4,5\n",
     ":3: ", "column Z: '3x' is not a number"},
    {"empty_field", "X,Y,Z,u,v\n1,2,3,,5\n", ":2: ", "column u is empty"},
    {"nan", "X,Y,Z,u,v\n1,2,3,4,nan\n", ":2: ", "column v: 'nan' is not a finite number"},
    {"inf", "X,Y,Z,u,v\n-inf,2,3,4,5\n", ":2: ", "column X: '-inf' is not a finite number"},
};

void PrintTo(const BadCsvCase& bad, std::ostream* os) { *os << bad.name; }

class DltPairsCsvBadFileTest : public ::testing::TestWithParam<BadCsvCase> {};

TEST_P(DltPairsCsvBadFileTest, ErrorNamesFileAndLine) {
  const BadCsvCase& bad = GetParam();
  const std::filesystem::path path =
      WriteText(ScratchDir() / (std::string(bad.name) + ".csv"), bad.text);
  const absl::StatusOr<std::vector<PointPair>> pairs = ReadPointPairsCsv(path);
  ASSERT_FALSE(pairs.ok());
  EXPECT_EQ(pairs.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(Message(pairs.status()), HasSubstr(path.string() + bad.location));
  EXPECT_THAT(Message(pairs.status()), HasSubstr(bad.message));
}

INSTANTIATE_TEST_SUITE_P(Mutations, DltPairsCsvBadFileTest, ::testing::ValuesIn(kBadCsv),
                         [](const auto& param_info) { return std::string(param_info.param.name); });

}  // namespace
}  // namespace excaview::calib
