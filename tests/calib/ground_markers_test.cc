// Marker layouts, ArUco detection in the project's pixel convention, and the errors of the
// extrinsics procedure (its ground-truth test is tests/sim/marker_extrinsics_test.cc).
#include "calib/ground_markers.h"

#include <opencv2/aruco.hpp>

#include <gtest/gtest.h>

#include "calib/kannala_brandt_model.h"
#include "test_data.h"

namespace excaview::calib {
namespace {

using testing::ScratchDir;
using testing::WriteText;

TEST(MarkerLayout, ReadsMarkersWithTheirDefaultSize) {
  const auto path = WriteText(ScratchDir() / "layout.yaml",
                              "dictionary: DICT_4X4_50\nsize_m: 0.8\nmarkers:\n"
                              "  - {id: 3, center: [4, 1.5], yaw_deg: 90}\n"
                              "  - {id: 7, center: [-2, 0], yaw_deg: 0, size_m: 1.2}\n");
  auto layout = ReadMarkerLayout(path);
  ASSERT_TRUE(layout.ok()) << layout.status();
  EXPECT_EQ(layout->dictionary.name, "DICT_4X4_50");
  EXPECT_EQ(layout->dictionary.size, 50);
  EXPECT_EQ(layout->dictionary.bits, 4);
  ASSERT_EQ(layout->markers.size(), 2u);
  EXPECT_DOUBLE_EQ(layout->markers[0].size_m, 0.8);
  EXPECT_DOUBLE_EQ(layout->markers[1].size_m, 1.2);
  EXPECT_NEAR(layout->markers[0].yaw_rad, M_PI / 2, 1e-12);
  EXPECT_EQ(layout->Find(7), &layout->markers[1]);
  EXPECT_EQ(layout->Find(5), nullptr);
  // Yaw 90: the printed marker's right points along +y, its top along -x.
  const auto corners = MarkerCornersInBase(layout->markers[0]);
  EXPECT_NEAR((corners[0] - Eigen::Vector3d(3.6, 1.1, 0)).norm(), 0.0, 1e-12);  // top-left
  EXPECT_NEAR((corners[1] - Eigen::Vector3d(3.6, 1.9, 0)).norm(), 0.0, 1e-12);  // top-right
  EXPECT_NEAR((corners[2] - Eigen::Vector3d(4.4, 1.9, 0)).norm(), 0.0, 1e-12);
  EXPECT_NEAR((corners[3] - Eigen::Vector3d(4.4, 1.1, 0)).norm(), 0.0, 1e-12);
}

TEST(MarkerLayout, BadFilesAreErrorsWithFileAndLine) {
  const auto dir = ScratchDir();
  auto error = [&](const std::string& name, const std::string& text) {
    const auto path = WriteText(dir / name, text);
    auto layout = ReadMarkerLayout(path);
    EXPECT_FALSE(layout.ok()) << name;
    return std::string(layout.status().message());
  };
  EXPECT_EQ(ReadMarkerLayout(dir / "missing.yaml").status().code(), absl::StatusCode::kNotFound);
  EXPECT_NE(error("dict.yaml", "dictionary: DICT_4X4_51\nsize_m: 1\nmarkers: [{id: 0, center: [0, 0], yaw_deg: 0}]\n")
                .find("dict.yaml:1: unknown ArUco dictionary 'DICT_4X4_51'"),
            std::string::npos);
  EXPECT_NE(error("id.yaml", "dictionary: DICT_4X4_50\nsize_m: 1\nmarkers:\n  - {id: 0, center: [0, 0], yaw_deg: 0}\n"
                             "  - {id: 50, center: [3, 0], yaw_deg: 0}\n")
                .find("id.yaml:5: marker id 50 is not in DICT_4X4_50 (ids 0 to 49)"),
            std::string::npos);
  EXPECT_NE(error("twice.yaml", "dictionary: DICT_4X4_50\nsize_m: 1\nmarkers:\n  - {id: 2, center: [0, 0], yaw_deg: 0}\n"
                                "  - {id: 2, center: [3, 0], yaw_deg: 0}\n")
                .find("twice.yaml:5: marker id 2 appears twice"),
            std::string::npos);
  EXPECT_NE(error("size.yaml", "dictionary: DICT_4X4_50\nmarkers:\n  - {id: 2, center: [0, 0], yaw_deg: 0}\n")
                .find("marker 2 has no 'size_m' and the layout gives none"),
            std::string::npos);
  EXPECT_NE(error("neg.yaml", "dictionary: DICT_4X4_50\nsize_m: -1\nmarkers:\n  - {id: 2, center: [0, 0], yaw_deg: 0}\n")
                .find("neg.yaml:2: 'size_m' in the layout must be a positive number"),
            std::string::npos);
  EXPECT_NE(error("key.yaml", "dictionary: DICT_4X4_50\nsize_m: 1\nmarkers:\n  - {id: 2, centre: [0, 0], yaw_deg: 0}\n")
                .find("key.yaml:4: unknown key 'centre' in a marker"),
            std::string::npos);
  EXPECT_NE(error("center.yaml", "dictionary: DICT_4X4_50\nsize_m: 1\nmarkers:\n  - {id: 2, center: [0, 0, 0], yaw_deg: 0}\n")
                .find("'center' needs 2 numbers"),
            std::string::npos);
  EXPECT_NE(error("empty.yaml", "dictionary: DICT_4X4_50\nsize_m: 1\nmarkers: []\n").find("non-empty list"),
            std::string::npos);
}

// A marker drawn axis-aligned with its outer black square covering pixels [x0, x0 + side):
// in the project's convention its top-left corner is at (x0, y0) exactly.
TEST(ArucoDetect, CornersAreInTheProjectPixelConvention) {
  auto dict = ArucoDictionaryFromName("DICT_4X4_50");
  ASSERT_TRUE(dict.ok());
  cv::Mat image(240, 320, CV_8UC1, cv::Scalar(230));
  cv::Mat marker;
  cv::aruco::drawMarker(cv::aruco::getPredefinedDictionary(cv::aruco::DICT_4X4_50), 11, 72, marker, 1);
  marker.copyTo(image(cv::Rect(100, 60, 72, 72)));
  auto found = DetectArucoMarkers(image, *dict);
  ASSERT_TRUE(found.ok()) << found.status();
  ASSERT_EQ(found->size(), 1u);
  EXPECT_EQ((*found)[0].id, 11);
  const Eigen::Vector2d want[4] = {{100, 60}, {172, 60}, {172, 132}, {100, 132}};
  for (int k = 0; k < 4; ++k) EXPECT_LT(((*found)[0].corners[k] - want[k]).norm(), 0.2) << "corner " << k;
  EXPECT_FALSE(DetectArucoMarkers(cv::Mat(10, 10, CV_32F), *dict).ok());
  EXPECT_FALSE(ArucoDictionaryFromName("4X4").ok());
}

TEST(MarkerPose, NoMarkerOrTooFewCornersAreErrors) {
  KannalaBrandtModel kb;
  kb.fx = kb.fy = 300;
  kb.cx = kb.cy = 500;
  kb.width = kb.height = 1000;
  kb.DeriveMaxIncidence();
  const CameraModel model(kb);
  MarkerLayout layout;
  layout.dictionary = *ArucoDictionaryFromName("DICT_4X4_50");
  layout.markers = {{1, {2, 0}, 0, 1.0, 4}, {2, {-2, 0}, 0, 1.0, 5}};
  auto none = SolveMarkerPose(model, {}, layout);
  ASSERT_FALSE(none.ok());
  EXPECT_EQ(none.status().message(), "no DICT_4X4_50 marker found in the image");
  DetectedMarker one{1, {Eigen::Vector2d(400, 400), {500, 400}, {500, 500}, {400, 500}}};
  DetectedMarker stranger{9, {Eigen::Vector2d(600, 600), {700, 600}, {700, 700}, {600, 700}}};
  auto few = SolveMarkerPose(model, {one, stranger}, layout);
  ASSERT_FALSE(few.ok());
  EXPECT_EQ(few.status().message(), "sees 4 corners of layout markers (1; not in the layout: 9), at least 8 are needed");
}

}  // namespace
}  // namespace excaview::calib
