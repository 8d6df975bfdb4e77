// Reading and writing calibration files: exact round trips, and errors that point at the file
// and line for every kind of bad input.
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "absl/strings/str_replace.h"
#include "calib/calib_io.h"
#include "test_data.h"

namespace excaview::calib {
namespace {

using ::testing::HasSubstr;
using testing::ReadText;
using testing::ScratchDir;
using testing::TestData;
using testing::WriteText;

const std::filesystem::path kSample = TestData("ocamcalib_sample/calib_results_fisheye.txt");

TEST(ReadOCamCalibTest, ReadsTheToolboxSample) {
  absl::StatusOr<OCamModel> model = ReadOCamCalib(kSample);
  ASSERT_TRUE(model.ok()) << model.status();
  EXPECT_EQ(model->pol, (std::vector<double>{-5.517655e+002, 0.0, 8.372454e-004, -6.474789e-007,
                                             1.235631e-009}));
  ASSERT_EQ(model->invpol.size(), 8u);
  EXPECT_EQ(model->invpol.front(), 730.949123);
  EXPECT_EQ(model->invpol.back(), -42.961956);
  EXPECT_EQ(model->xc, 381.777786);
  EXPECT_EQ(model->yc, 505.480427);
  EXPECT_EQ(model->c, 1.0);
  EXPECT_EQ(model->d, 0.0);
  EXPECT_EQ(model->e, 0.0);
  EXPECT_EQ(model->height, 768);
  EXPECT_EQ(model->width, 1024);
  // Derived: the incidence at the inscribed circle (the centre is 382.28 px from the top).
  EXPECT_NEAR(model->max_incidence_rad, model->IncidenceAtRadius(381.777786 + 0.5), 1e-12);
}

TEST(ReadOCamCalibTest, AcceptsCrlfTabsAndIndentedComments) {
  std::string text = absl::StrReplaceAll(ReadText(kSample), {{"\n", "\r\n"}, {" ", "\t "}});
  text = "   # a comment of our own\r\n\r\n" + text;
  const std::filesystem::path path = WriteText(ScratchDir() / "crlf.txt", text);
  absl::StatusOr<OCamModel> model = ReadOCamCalib(path);
  ASSERT_TRUE(model.ok()) << model.status();
  EXPECT_EQ(model->width, 1024);
  EXPECT_EQ(model->invpol.size(), 8u);
}

TEST(ReadOCamCalibTest, MissingFileIsNotFound) {
  const std::filesystem::path path = ScratchDir() / "no_such_calib.txt";
  absl::StatusOr<OCamModel> model = ReadOCamCalib(path);
  EXPECT_EQ(model.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(std::string(model.status().message()), HasSubstr(path.string()));
}

struct BadFileCase {
  const char* name;
  std::string (*mutate)(const std::string& sample);
  const char* location;  // "file:line:"
  const char* message;
};

std::string Replace(const std::string& text, const char* from, const char* to) {
  const size_t at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  return std::string(text).replace(at, std::string(from).size(), to);
}
// The sample's data lines: 3 direct, 7 inverse, 11 centre, 15 affine, 19 size; 20 is blank.
std::string FirstLines(const std::string& text, int lines) {
  size_t end = 0;
  for (int i = 0; i < lines; ++i) end = text.find('\n', end) + 1;
  return text.substr(0, end);
}

const BadFileCase kBadFiles[] = {
    {"truncated_after_centre", [](const std::string& s) { return FirstLines(s, 12); },
     "truncated_after_centre.txt:12:", "file ends before the affine parameters"},
    {"truncated_mid_polynomial",
     [](const std::string& s) { return FirstLines(s, 6) + "8 730.949123 315.876984"; },
     "truncated_mid_polynomial.txt:7:", "expected 8 inverse-polynomial coefficients, found 2"},
    {"wrong_count",
     [](const std::string& s) { return Replace(s, "8 730.949123 315.876984 -177.960849 ", "8 "); },
     "wrong_count.txt:7:", "expected 8 inverse-polynomial coefficients, found 5"},
    {"count_too_small", [](const std::string& s) { return Replace(s, "\n5 -5.5", "\n4 -5.5"); },
     "count_too_small.txt:3:", "expected 4 direct-polynomial coefficients, found 5"},
    {"not_a_number", [](const std::string& s) { return Replace(s, "8.372454e-004", "8.37x4e-004"); },
     "not_a_number.txt:3:", "'8.37x4e-004' is not a number"},
    {"bad_count", [](const std::string& s) { return Replace(s, "\n8 730", "\neight 730"); },
     "bad_count.txt:7:", "expected the inverse-polynomial coefficient count, found 'eight'"},
    {"zero_count", [](const std::string& s) { return Replace(s, "\n5 -5.5", "\n0 -5.5"); },
     "zero_count.txt:3:", "expected the direct-polynomial coefficient count, found '0'"},
    {"camera_looks_backwards",
     [](const std::string& s) { return Replace(s, "-5.517655e+002", "5.517655e+002"); },
     "camera_looks_backwards.txt:3:", "constant term must be negative"},
    {"not_finite", [](const std::string& s) { return Replace(s, "381.777786", "nan"); },
     "not_finite.txt:11:", "not a finite number"},
    {"centre_needs_two", [](const std::string& s) { return Replace(s, "505.480427", "505 1"); },
     "centre_needs_two.txt:11:", "expected 2 numbers for the centre"},
    {"zero_width", [](const std::string& s) { return Replace(s, "768 1024", "768 0"); },
     "zero_width.txt:19:", "must be positive integers"},
    {"fractional_height", [](const std::string& s) { return Replace(s, "768 1024", "768.5 1024"); },
     "fractional_height.txt:19:", "must be positive integers"},
    {"singular_affine",
     [](const std::string& s) { return Replace(s, "1.000000 0.000000 0.000000", "2 2 1"); },
     "singular_affine.txt:15:", "singular"},
    {"centre_outside", [](const std::string& s) { return Replace(s, "381.777786", "800"); },
     "centre_outside.txt:11:", "outside the 768x1024 image"},
    {"trailing_data", [](const std::string& s) { return s + "\n1 2 3\n"; },
     "trailing_data.txt:22:", "unexpected data after the image size"},
    {"empty", [](const std::string&) { return std::string(); }, "empty.txt:1:",
     "file ends before the direct polynomial"},
};

void PrintTo(const BadFileCase& bad, std::ostream* os) { *os << bad.name; }

class ReadOCamCalibBadFileTest : public ::testing::TestWithParam<BadFileCase> {};

TEST_P(ReadOCamCalibBadFileTest, ErrorNamesFileAndLine) {
  const BadFileCase& bad = GetParam();
  const std::filesystem::path path =
      WriteText(ScratchDir() / (std::string(bad.name) + ".txt"), bad.mutate(ReadText(kSample)));
  absl::StatusOr<OCamModel> model = ReadOCamCalib(path);
  ASSERT_FALSE(model.ok());
  EXPECT_EQ(model.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(model.status().message()), HasSubstr(path.parent_path().string()));
  EXPECT_THAT(std::string(model.status().message()), HasSubstr(bad.location));
  EXPECT_THAT(std::string(model.status().message()), HasSubstr(bad.message));
}

INSTANTIATE_TEST_SUITE_P(Mutations, ReadOCamCalibBadFileTest, ::testing::ValuesIn(kBadFiles),
                         [](const auto& param_info) { return std::string(param_info.param.name); });

TEST(WriteOCamCalibTest, ToolboxFileReadsBackExactly) {
  for (const char* name : {"ocamcalib_sample/calib_results_fisheye.txt",
                           "nxp_ocam_rig/calib_results_1.txt", "nxp_ocam_rig/calib_results_3.txt"}) {
    absl::StatusOr<OCamModel> original = ReadOCamCalib(TestData(name));
    ASSERT_TRUE(original.ok()) << original.status();
    const std::filesystem::path path = ScratchDir() / "written.txt";
    ASSERT_TRUE(WriteOCamCalib(*original, path).ok());
    absl::StatusOr<OCamModel> back = ReadOCamCalib(path);
    ASSERT_TRUE(back.ok()) << back.status();
    EXPECT_EQ(back->pol, original->pol);
    EXPECT_EQ(back->invpol, original->invpol);
    EXPECT_EQ(back->xc, original->xc);
    EXPECT_EQ(back->yc, original->yc);
    EXPECT_EQ(back->c, original->c);
    EXPECT_EQ(back->d, original->d);
    EXPECT_EQ(back->e, original->e);
    EXPECT_EQ(back->width, original->width);
    EXPECT_EQ(back->height, original->height);
    EXPECT_EQ(back->max_incidence_rad, original->max_incidence_rad);
  }
}

TEST(WriteOCamCalibTest, FullPrecisionModelReadsBackBitForBit) {
  // Fitted coefficients use all 17 digits, unlike the toolbox's 6-decimal files.
  const OCamModel original = MakeEquidistantOCam(2048, 2048, 185.0, 1000.0);
  const std::filesystem::path path = ScratchDir() / "equidistant.txt";
  ASSERT_TRUE(WriteOCamCalib(original, path).ok());
  const std::string text = ReadText(path);
  EXPECT_EQ(text.rfind("#polynomial coefficients for the DIRECT mapping function", 0), 0u);
  EXPECT_THAT(text, HasSubstr("#polynomial coefficients for the inverse mapping function"));
  EXPECT_THAT(text, HasSubstr("#center: \"row\" and \"column\", starting from 0 (C convention)"));
  EXPECT_THAT(text, HasSubstr("#affine parameters \"c\", \"d\", \"e\""));
  EXPECT_THAT(text, HasSubstr("#image size: \"height\" and \"width\"\n\n2048 2048\n"));
  absl::StatusOr<OCamModel> back = ReadOCamCalib(path);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->pol, original.pol);
  EXPECT_EQ(back->invpol, original.invpol);
  EXPECT_EQ(back->xc, original.xc);
  EXPECT_EQ(back->yc, original.yc);
  EXPECT_EQ(back->width, original.width);
  EXPECT_EQ(back->height, original.height);
}

TEST(WriteOCamCalibTest, RefusesIncompleteModelAndUnwritablePath) {
  EXPECT_EQ(WriteOCamCalib(OCamModel{}, ScratchDir() / "empty.txt").code(),
            absl::StatusCode::kInvalidArgument);
  absl::StatusOr<OCamModel> model = ReadOCamCalib(kSample);
  ASSERT_TRUE(model.ok());
  const std::filesystem::path path = ScratchDir() / "no_such_dir" / "out.txt";
  const absl::Status status = WriteOCamCalib(*model, path);
  EXPECT_FALSE(status.ok());
  EXPECT_THAT(std::string(status.message()), HasSubstr(path.string()));
}

// --- OpenCV fisheye YAML ----------------------------------------------------------------------

const std::filesystem::path kFront = TestData("svs_real_4cam/yaml/front.yaml");

TEST(ReadOpenCvFisheyeYamlTest, ReadsFrontCamera) {
  absl::StatusOr<KannalaBrandtModel> model = ReadOpenCvFisheyeYaml(kFront);
  ASSERT_TRUE(model.ok()) << model.status();
  EXPECT_EQ(model->fx, 3.0245305983229298e+02);
  EXPECT_EQ(model->fy, 3.2074618594392325e+02);
  EXPECT_EQ(model->cx, 4.9664001463163459e+02 + 0.5);
  EXPECT_EQ(model->cy, 3.3119980984361649e+02 + 0.5);
  EXPECT_EQ(model->k[0], -4.3735601598704078e-02);
  EXPECT_EQ(model->k[3], 8.4123126605702321e-03);
  EXPECT_EQ(model->width, 960);
  EXPECT_EQ(model->height, 640);
}

TEST(ReadOpenCvFisheyeYamlTest, AcceptsPlainSequences) {
  const std::string text =
      "%YAML:1.0\n---\ncamera_matrix: [300., 0., 480., 0., 300., 320., 0., 0., 1.]\n"
      "dist_coeffs: [0.01, 0., 0., 0.]\nresolution: [960, 640]\n";
  absl::StatusOr<KannalaBrandtModel> model =
      ReadOpenCvFisheyeYaml(WriteText(ScratchDir() / "plain.yaml", text));
  ASSERT_TRUE(model.ok()) << model.status();
  EXPECT_EQ(model->cx, 480.5);
  EXPECT_EQ(model->k[0], 0.01);
}

struct BadYamlCase {
  const char* name;
  const char* from;  // replaced in front.yaml
  const char* to;
  const char* message;
};

const BadYamlCase kBadYamls[] = {
    {"missing_dist", "dist_coeffs:", "other_coeffs:", "missing node 'dist_coeffs'"},
    {"missing_resolution", "resolution:", "size:", "missing node 'resolution'"},
    {"three_dist", "rows: 4\n   cols: 1\n   dt: d\n   data: [ -4.3735601598704078e-02,",
     "rows: 3\n   cols: 1\n   dt: d\n   data: [", "'dist_coeffs' must have 4 values, found 3"},
    {"skew", "3.0245305983229298e+02, 0.,", "3.0245305983229298e+02, 1.,",
     "camera_matrix must be [fx 0 cx; 0 fy cy; 0 0 1]"},
    {"zero_width", "data: [ 960, 640 ]", "data: [ 0, 640 ]", "resolution must be two positive"},
    {"not_yaml", "%YAML:1.0\n---\ncamera_matrix", "%YAML:1.0\n---\n[[[camera_matrix",
     "not an OpenCV FileStorage file"},
};

void PrintTo(const BadYamlCase& bad, std::ostream* os) { *os << bad.name; }

class ReadOpenCvFisheyeYamlBadFileTest : public ::testing::TestWithParam<BadYamlCase> {};

TEST_P(ReadOpenCvFisheyeYamlBadFileTest, ErrorNamesFileAndField) {
  const BadYamlCase& bad = GetParam();
  const std::string text = ReadText(kFront);
  const size_t at = text.find(bad.from);
  ASSERT_NE(at, std::string::npos);
  const std::filesystem::path path =
      WriteText(ScratchDir() / (std::string(bad.name) + ".yaml"),
                std::string(text).replace(at, std::string(bad.from).size(), bad.to));
  absl::StatusOr<KannalaBrandtModel> model = ReadOpenCvFisheyeYaml(path);
  ASSERT_FALSE(model.ok());
  EXPECT_EQ(model.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(model.status().message()), HasSubstr(path.string()));
  EXPECT_THAT(std::string(model.status().message()), HasSubstr(bad.message));
}

INSTANTIATE_TEST_SUITE_P(Mutations, ReadOpenCvFisheyeYamlBadFileTest,
                         ::testing::ValuesIn(kBadYamls),
                         [](const auto& param_info) { return std::string(param_info.param.name); });

TEST(ReadOpenCvFisheyeYamlTest, MissingFileIsNotFound) {
  const std::filesystem::path path = ScratchDir() / "no_such.yaml";
  absl::StatusOr<KannalaBrandtModel> model = ReadOpenCvFisheyeYaml(path);
  EXPECT_EQ(model.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(std::string(model.status().message()), HasSubstr(path.string()));
}

}  // namespace
}  // namespace excaview::calib
