// excaview-calib: the calibration procedures, one subcommand each.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "calib/calib_io.h"
#include "calib/dlt.h"
#include "calib/ground_pose.h"
#include "calib/rigid.h"
#include "tools/cli_args.h"

namespace excaview::tools {
namespace {

constexpr char kUsage[] = R"(excaview-calib: calibration procedures.

Usage: excaview-calib SUBCOMMAND [options]   (excaview-calib SUBCOMMAND --help for its options)

Subcommands:
  dlt --pairs FILE.csv       projection matrix of a perspective camera from >= 6 3D-2D point
                             pairs (direct linear transform); prints JSON
  ground-pose --pairs FILE.csv --camera FILE
                             pose of a calibrated (fisheye) camera from >= 4 3D-2D point
                             pairs, e.g. marks on the ground; prints JSON

Not yet available:
  extrinsics                 fisheye extrinsics from a ground pattern
  hand-eye                   RGB-D hand-eye and robot-world calibration from ArUco markers

See docs/CALIBRATION.md.
)";

constexpr char kDltUsage[] = R"(excaview-calib dlt: the 3x4 projection matrix P of a perspective
camera from 3D-2D point pairs, by the direct linear transform.

Options:
  --pairs FILE.csv           header X,Y,Z,u,v, then one pair a line: world point (any unit,
                             any right-handed frame) and its pixel (u = column, v = row);
                             at least 6 pairs, not all on one plane
  --help                     this text

Output (stdout, one line of JSON):
  {"P": [[...],[...],[...]], "rms_px": x, "points": n}
P maps (X, Y, Z, 1) to homogeneous pixels, scaled so that the first three entries of its last
row have unit norm and the points have positive depth; rms_px is the root mean square
reprojection distance in pixels.
)";

constexpr char kGroundPoseUsage[] = R"(excaview-calib ground-pose: the pose of a calibrated camera
from known 3D points (typically marks on the ground, z = 0) and their pixels.

Options:
  --pairs FILE.csv           header X,Y,Z,u,v, then one pair a line: world point (metres, any
                             right-handed frame, e.g. the upper frame) and its pixel in the raw
                             camera image (u = column, v = row, pixel centres at +0.5); at least
                             4 pairs, not on one line (6 if they do not lie on one plane)
  --camera FILE              the camera's calibration: OpenCV fisheye YAML (.yaml, .yml) or
                             OCamCalib calib_results.txt (.txt)
  --model opencv_fisheye|ocam
                             the calibration's kind when the extension does not tell
  --help                     this text

Output (stdout, one line of JSON):
  {"world_from_cam": {"xyz": [x, y, z], "rpy_deg": [r, p, y]}, "rms_px": x, "max_px": x,
   "rms_deg": x, "max_deg": x, "worst_pair": i, "points": n}
world_from_cam places the optical camera frame (x right, y down, z forward) in the points'
frame, in the rig file's convention (R = Rz(yaw) Ry(pitch) Rx(roll)): with points in the upper
frame it is the camera's upper_from_cam. rms/max are reprojection errors in pixels and the same
as ray angles in degrees; worst_pair counts data rows from 1.
)";

// Subcommands the design plans; naming them apart from typos tells the user they are coming.
constexpr const char* kPlanned[] = {"extrinsics", "hand-eye"};

// A subcommand's options; nullopt after printing its usage for --help / -h.
absl::StatusOr<std::optional<CliArgs>> ParseSubcommand(const char* name, int argc, char** argv,
                                                       const std::set<std::string>& with_value, const char* usage) {
  auto parsed = CliArgs::Parse(argc, argv, with_value, {"help", "h"});
  if (!parsed.ok()) return parsed.status();
  if (parsed->Has("help") || parsed->Has("h")) {
    std::cout << usage;
    return std::nullopt;
  }
  if (!parsed->positional().empty()) {
    return absl::InvalidArgumentError(absl::StrCat(name, ": unexpected argument '", parsed->positional()[0], "'"));
  }
  return *std::move(parsed);
}

absl::Status RunDlt(int argc, char** argv) {
  auto parsed = ParseSubcommand("dlt", argc, argv, {"pairs"}, kDltUsage);
  if (!parsed.ok()) return parsed.status();
  if (!parsed->has_value()) return absl::OkStatus();
  const CliArgs& args = **parsed;
  const std::string path = args.Get("pairs");
  if (path.empty()) return absl::InvalidArgumentError("dlt: --pairs FILE.csv is required");

  auto pairs = calib::ReadPointPairsCsv(path);
  if (!pairs.ok()) return pairs.status();
  std::vector<Eigen::Vector3d> world;
  std::vector<Eigen::Vector2d> pixels;
  for (const calib::PointPair& pair : *pairs) {
    world.push_back(pair.world);
    pixels.push_back(pair.pixel);
  }
  auto dlt = calib::SolveDlt(world, pixels);
  if (!dlt.ok()) {
    // SolveDlt counts pairs in input order; the file is what the user has in front of them.
    return absl::Status(dlt.status().code(), absl::StrCat(path, ": ", dlt.status().message()));
  }

  // %.17g so that P reads back to the same doubles.
  std::string json = "{\"P\": [";
  for (int r = 0; r < 3; ++r) {
    absl::StrAppendFormat(&json, "%s[%.17g, %.17g, %.17g, %.17g]", r == 0 ? "" : ", ", dlt->P(r, 0),
                          dlt->P(r, 1), dlt->P(r, 2), dlt->P(r, 3));
  }
  absl::StrAppendFormat(&json, "], \"rms_px\": %.6g, \"points\": %d}\n", dlt->rms_px, dlt->points);
  std::cout << json;
  return absl::OkStatus();
}

absl::StatusOr<calib::CameraModel> ReadCameraModel(const std::string& path, std::string kind) {
  if (kind.empty()) {
    const std::string ext = std::filesystem::path(path).extension().string();
    if (ext == ".yaml" || ext == ".yml") kind = "opencv_fisheye";
    else if (ext == ".txt") kind = "ocam";
    else {
      return absl::InvalidArgumentError(absl::StrCat(
          "ground-pose: cannot tell the calibration kind of '", path,
          "' from its extension; give --model opencv_fisheye or --model ocam"));
    }
  }
  if (kind == "opencv_fisheye") {
    auto model = calib::ReadOpenCvFisheyeYaml(path);
    if (!model.ok()) return model.status();
    return calib::CameraModel(*model);
  }
  if (kind == "ocam") {
    auto model = calib::ReadOCamCalib(path);
    if (!model.ok()) return model.status();
    return calib::CameraModel(*model);
  }
  return absl::InvalidArgumentError(
      absl::StrCat("ground-pose: --model: opencv_fisheye or ocam, got '", kind, "'"));
}

absl::Status RunGroundPose(int argc, char** argv) {
  auto parsed = ParseSubcommand("ground-pose", argc, argv, {"pairs", "camera", "model"}, kGroundPoseUsage);
  if (!parsed.ok()) return parsed.status();
  if (!parsed->has_value()) return absl::OkStatus();
  const CliArgs& args = **parsed;
  const std::string path = args.Get("pairs");
  if (path.empty()) return absl::InvalidArgumentError("ground-pose: --pairs FILE.csv is required");
  const std::string camera = args.Get("camera");
  if (camera.empty()) return absl::InvalidArgumentError("ground-pose: --camera FILE is required");
  auto model = ReadCameraModel(camera, args.Get("model"));
  if (!model.ok()) return model.status();
  auto pairs = calib::ReadPointPairsCsv(path);
  if (!pairs.ok()) return pairs.status();
  std::vector<Eigen::Vector3d> world;
  std::vector<Eigen::Vector2d> pixels;
  for (const calib::PointPair& pair : *pairs) {
    world.push_back(pair.world);
    pixels.push_back(pair.pixel);
  }
  auto pose = calib::SolveCameraPose(*model, world, pixels);
  if (!pose.ok()) {
    // A pair number is more use with its line in the file.
    std::string message(pose.status().message());
    constexpr std::string_view kPair = "pair ";
    if (message.starts_with(kPair)) {
      int index = 0;
      if (std::sscanf(message.c_str() + kPair.size(), "%d", &index) == 1 && index >= 1 &&
          index <= static_cast<int>(pairs->size())) {
        message = absl::StrCat(path, ":", (*pairs)[index - 1].line, ": ", message);
        return absl::Status(pose.status().code(), message);
      }
    }
    return absl::Status(pose.status().code(), absl::StrCat(path, ": ", message));
  }
  const Eigen::Vector3d xyz = pose->world_from_cam.translation();
  const Eigen::Vector3d rpy = calib::RpyFromRotation(pose->world_from_cam.linear()) * (180.0 / M_PI);
  // JSON has no infinity: a point the solved camera cannot image makes the pixel errors null.
  auto number = [](double v) { return std::isfinite(v) ? absl::StrFormat("%.6g", v) : std::string("null"); };
  const auto worst = std::max_element(pose->residuals_px.begin(), pose->residuals_px.end());
  std::cout << absl::StrFormat(
      "{\"world_from_cam\": {\"xyz\": [%.9g, %.9g, %.9g], \"rpy_deg\": [%.9g, %.9g, %.9g]}, "
      "\"rms_px\": %s, \"max_px\": %s, \"rms_deg\": %.6g, \"max_deg\": %.6g, "
      "\"worst_pair\": %d, \"points\": %d}\n",
      xyz.x(), xyz.y(), xyz.z(), rpy.x(), rpy.y(), rpy.z(), number(pose->rms_px), number(pose->max_px),
      pose->rms_deg, pose->max_deg, static_cast<int>(worst - pose->residuals_px.begin()) + 1,
      pose->points);
  return absl::OkStatus();
}

absl::Status Run(int argc, char** argv) {
  if (argc < 2) return absl::InvalidArgumentError("missing subcommand (see --help)");
  const std::string command = argv[1];
  if (command == "--help" || command == "-h" || command == "help") {
    std::cout << kUsage;
    return absl::OkStatus();
  }
  // The subcommand's own parser sees it as argv[0], the program name.
  if (command == "dlt") return RunDlt(argc - 1, argv + 1);
  if (command == "ground-pose") return RunGroundPose(argc - 1, argv + 1);
  for (const char* planned : kPlanned) {
    if (command == planned) {
      return absl::InvalidArgumentError(absl::StrCat(
          "subcommand '", command, "' is not available yet; only 'dlt' and 'ground-pose' are (see --help)"));
    }
  }
  return absl::InvalidArgumentError(
      absl::StrCat("unknown subcommand '", command, "' (see --help)"));
}

}  // namespace
}  // namespace excaview::tools

int main(int argc, char** argv) {
  return excaview::tools::ReportAndExit("excaview-calib", excaview::tools::Run(argc, argv));
}
