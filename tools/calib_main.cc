// excaview-calib: the calibration procedures, one subcommand each.
#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include <unistd.h>

#include "absl/status/status.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "calib/aruco_detect.h"
#include "calib/calib_io.h"
#include "calib/dlt.h"
#include "calib/ground_markers.h"
#include "calib/ground_pose.h"
#include "calib/hand_eye.h"
#include "calib/intrinsics.h"
#include "calib/rigid.h"
#include "scene/image_io.h"
#include "scene/machine_model.h"
#include "scene/rgbd_sensor.h"
#include "scene/rig.h"
#include "tools/cli_args.h"

namespace excaview::tools {
namespace {

// The solvers take the two sides of the pairs as parallel lists.
void SplitPairs(const std::vector<calib::PointPair>& pairs, std::vector<Eigen::Vector3d>* world,
                std::vector<Eigen::Vector2d>* pixels) {
  for (const calib::PointPair& pair : pairs) {
    world->push_back(pair.world);
    pixels->push_back(pair.pixel);
  }
}

constexpr char kUsage[] = R"(excaview-calib: calibration procedures.

Usage: excaview-calib SUBCOMMAND [options]   (excaview-calib SUBCOMMAND --help for its options)

Subcommands:
  dlt --pairs FILE.csv       projection matrix of a perspective camera from >= 6 3D-2D point
                             pairs (direct linear transform); prints JSON
  ground-pose --pairs FILE.csv --camera FILE
                             pose of a calibrated (fisheye) camera from >= 4 3D-2D point
                             pairs, e.g. marks on the ground; prints JSON
  extrinsics --rig RIG.yaml --layout LAYOUT.yaml --images A.jpg,B.jpg,... -o OUT.yaml
                             every fisheye's pose on the machine from ArUco markers lying on
                             the ground at known places; writes the rig, prints a JSON report
  hand-eye --rig RIG.yaml --poses POSES.csv --board BOARD.yaml -o OUT.yaml
                             the arm RGB-D sensor's pose on its link (arm_from_sensor) and the
                             board's pose in the base frame, from >= 5 arm poses and the
                             sensor's colour images of a fixed ArUco board; writes the rig,
                             prints a JSON report
  intrinsics --images A.png,B.png,...|FOLDER --board COLSxROWS --square M -o OUT.yaml
                             fisheye intrinsics (OpenCV fisheye model) from >= 5 checkerboard
                             images; writes the OpenCV YAML, prints a JSON report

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

constexpr char kExtrinsicsUsage[] = R"(excaview-calib extrinsics: the pose of every fisheye camera of a
rig on the machine, from ArUco markers lying on the ground at known places around it.

Options:
  --rig RIG.yaml             the rig: its cameras' ids, order and calibrations (docs/RIG.md)
  --layout LAYOUT.yaml       the markers: dictionary, and each marker's id, side, centre and yaw
                             on the ground in the base frame (docs/CALIBRATION.md)
  --images A,B,...           one raw image per camera, in the rig's camera order
  -o, --output OUT.yaml      the rig with the cameras' upper_from_cam replaced by the poses found
  --swing-deg A              the swing angle while the images were taken (default 0): the layout
                             is in the base frame, the cameras sit in the upper frame
  --min-corners N            fewer marker corners in a camera is an error (default 8, at least 4)
  --help                     this text

Output: the rig file, progress per camera on stderr, and on stdout one line of JSON:
  {"cameras": [{"id": s, "upper_from_cam": {"xyz": [...], "rpy_deg": [...]}, "rms_px": x,
    "max_px": x, "markers": [ids], "corners": n, "dropped": [ids], "not_in_layout": [ids]}, ...],
   "seams": [{"cameras": [a, b], "corners": n, "mean_m": x, "max_m": x}, ...]}
seams: for each pair of cameras that detected the same marker corner, the distance on the
ground between the two cameras' back-projections of that corner.
)";

constexpr char kHandEyeUsage[] = R"(excaview-calib hand-eye: robot-world / hand-eye calibration of the arm
RGB-D sensor: its pose on its link (the rig's arm_from_sensor) and the pose of a marker board
fixed in the world, from arm poses (joint angles) and the sensor's colour image at each.

Options:
  --rig RIG.yaml             the rig: machine (forward kinematics), rgbd section (link,
                             intrinsics; its arm_from_sensor is a fallback start)
  --poses POSES.csv          header image,JOINT,... (JOINT_deg for degrees), then per pose the
                             colour image (relative to the file's folder) and the joint angles
  --board BOARD.yaml         the board: dictionary and grid {markers_x, markers_y,
                             marker_size_m, separation_m[, first_id]}, or a marker layout on the
                             board's plane (docs/CALIBRATION.md)
  -o, --output OUT.yaml      the rig with the rgbd section's arm_from_sensor replaced
  --min-corners N            an image with fewer board corners is skipped (default 8, >= 4)
  --help                     this text

Use at least 5 poses (10 or more), the whole board in view in each, and vary the swing as well
as boom and arm: boom, arm and bucket turn about parallel axes, and rotations about one axis
leave the sensor's position along it undetermined (a warning).

Output: the rig file, progress per image and warnings on stderr, and on stdout one line of JSON:
  {"arm_from_sensor": {"xyz": [...], "rpy_deg": [...]}, "base_from_board": {...},
   "rms_px": x, "max_px": x, "start": {"method": s, "rms_px": x}, "motion_axis_spread_deg": x,
   "images": [{"image": s, "line": n, "used": b, "corners": n, "rms_px": x, "max_px": x,
     "dropped": [ids], "skipped": s}, ...], "warnings": [s, ...]}
)";

constexpr char kIntrinsicsUsage[] = R"(excaview-calib intrinsics: a fisheye camera's intrinsics in OpenCV's fisheye
(Kannala-Brandt) model, from images of a flat checkerboard.

Options:
  --images A,B,... | FOLDER  the images (comma-separated), or a folder: its .png, .jpg, .jpeg,
                             .bmp, .ppm, .pgm, .tif and .tiff files in name order
  --board COLSxROWS          the board's inner corners per row and per column, e.g. 9x6 for a
                             board of 10 x 7 squares; the two counts must differ
  --square M                 the side of one square in metres (only scales the board poses)
  --size WxH                 the camera's resolution: every image must have it
  -o, --output OUT.yaml      the calibration, as OpenCV FileStorage YAML (camera_matrix,
                             dist_coeffs, resolution), read by rigs with model: opencv_fisheye
  --help                     this text

At least 5 images with the whole board found, better 10 to 20, with the board out to the image's
border in some (corners up to about 85 degrees off the axis; OpenCV's fisheye calibration cannot
use a board reaching 90 degrees). An image without the board is skipped with a warning; a view
whose rms exceeds max(1 px, 3 x the median view rms) is rejected and the rest calibrated again.

Output: the YAML file, progress per image on stderr, and on stdout one line of JSON:
  {"camera_matrix": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], "dist_coeffs": [k1, k2, k3, k4],
   "resolution": [w, h], "rms_px": x, "max_px": x, "views_used": n, "corners": n, "rounds": n,
   "images": [{"image": s, "used": b, "rms_px": x, "max_px": x, "skipped": s}, ...],
   "warnings": [s, ...]}
camera_matrix is in OpenCV's pixel convention (the first pixel's centre at 0), as in the file.
)";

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
  SplitPairs(*pairs, &world, &pixels);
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
  SplitPairs(*pairs, &world, &pixels);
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

std::string PoseJson(const Eigen::Isometry3d& pose) {
  const Eigen::Vector3d xyz = pose.translation();
  const Eigen::Vector3d rpy = calib::RpyFromRotation(pose.linear()) * (180.0 / M_PI);
  return absl::StrFormat("{\"xyz\": [%.9g, %.9g, %.9g], \"rpy_deg\": [%.9g, %.9g, %.9g]}", xyz.x(), xyz.y(), xyz.z(),
                         rpy.x(), rpy.y(), rpy.z());
}

std::string IdsJson(const std::vector<int>& ids) { return absl::StrCat("[", absl::StrJoin(ids, ", "), "]"); }

// An integer option: absent gives `fallback`.
absl::StatusOr<int> GetInt(const CliArgs& args, const std::string& name, int fallback, const char* subcommand) {
  auto value = args.GetDouble(name, fallback);
  if (!value.ok()) return value.status();
  if (*value != std::floor(*value) || std::abs(*value) > 1e9) {
    return absl::InvalidArgumentError(absl::StrCat(subcommand, ": --", name, " needs a whole number"));
  }
  return static_cast<int>(*value);
}

absl::Status RunExtrinsics(int argc, char** argv) {
  auto parsed = ParseSubcommand("extrinsics", argc, argv,
                                {"rig", "layout", "images", "o", "output", "swing-deg", "min-corners"}, kExtrinsicsUsage);
  if (!parsed.ok()) return parsed.status();
  if (!parsed->has_value()) return absl::OkStatus();
  const CliArgs& args = **parsed;
  const std::string rig_path = args.Get("rig");
  const std::string layout_path = args.Get("layout");
  const std::string output = args.Get("output", args.Get("o"));
  if (rig_path.empty()) return absl::InvalidArgumentError("extrinsics: --rig RIG.yaml is required");
  if (layout_path.empty()) return absl::InvalidArgumentError("extrinsics: --layout LAYOUT.yaml is required");
  if (!args.Has("images")) return absl::InvalidArgumentError("extrinsics: --images A,B,... is required");
  if (output.empty()) return absl::InvalidArgumentError("extrinsics: -o OUT.yaml is required");
  auto swing_deg = args.GetDouble("swing-deg", 0.0);
  if (!swing_deg.ok()) return swing_deg.status();
  auto min_corners = GetInt(args, "min-corners", 8, "extrinsics");
  if (!min_corners.ok()) return min_corners.status();
  if (*min_corners < 4) return absl::InvalidArgumentError("extrinsics: --min-corners must be at least 4");

  auto rig = scene::ReadRig(rig_path);
  if (!rig.ok()) return rig.status();
  auto layout = calib::ReadMarkerLayout(layout_path);
  if (!layout.ok()) return layout.status();
  const std::vector<std::string> images = absl::StrSplit(args.Get("images"), ',');
  if (images.size() != rig->cameras.size()) {
    return absl::InvalidArgumentError(absl::StrCat("extrinsics: --images names ", images.size(), " images, the rig has ",
                                                   rig->cameras.size(), " cameras (",
                                                   absl::StrJoin(rig->cameras, ", ", [](std::string* out, const scene::RigCamera& c) {
                                                     out->append(c.id);
                                                   }),
                                                   "); give one per camera in that order"));
  }

  // The layout is in the base frame; the rig places cameras in the upper frame.
  const Eigen::Isometry3d upper_from_base = scene::MachineModel::BaseFromUpper(*swing_deg * M_PI / 180.0).inverse();
  // Every image is read before any is worked on: a wrong path fails at once.
  std::vector<cv::Mat> pictures;
  for (size_t c = 0; c < rig->cameras.size(); ++c) {
    const scene::RigCamera& cam = rig->cameras[c];
    const std::string where = absl::StrCat("extrinsics: camera '", cam.id, "' (", images[c], ")");
    auto image = scene::ReadImage(images[c]);
    if (!image.ok()) {
      if (absl::IsNotFound(image.status())) return absl::NotFoundError(absl::StrCat(where, ": cannot read the image"));
      return absl::InvalidArgumentError(absl::StrCat(where, ": not a readable image"));
    }
    if (image->cols != cam.model.width() || image->rows != cam.model.height()) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": the image is ", image->cols, "x", image->rows,
                                                     ", its calibration ", cam.model.width(), "x", cam.model.height()));
    }
    pictures.push_back(*std::move(image));
  }
  std::vector<calib::MarkerPoseResult> results;
  std::vector<calib::CameraOnGround> on_ground;
  for (size_t c = 0; c < rig->cameras.size(); ++c) {
    const scene::RigCamera& cam = rig->cameras[c];
    const std::string where = absl::StrCat("extrinsics: camera '", cam.id, "' (", images[c], ")");
    const cv::Mat* image = &pictures[c];
    auto detected = calib::DetectArucoMarkers(*image, layout->dictionary);
    if (!detected.ok()) return absl::InvalidArgumentError(absl::StrCat(where, ": ", detected.status().message()));
    auto pose = calib::SolveMarkerPose(cam.model, *detected, *layout, *min_corners);
    if (!pose.ok()) return absl::Status(pose.status().code(), absl::StrCat(where, ": ", pose.status().message()));
    std::fprintf(stderr, "excaview-calib extrinsics: %s: %zu markers, %d corners, rms %.3f px, max %.3f px%s\n",
                 cam.id.c_str(), pose->markers_used.size(), pose->corners, pose->pose.rms_px, pose->pose.max_px,
                 pose->markers_dropped.empty() ? ""
                                               : absl::StrCat(" (dropped as outliers: ",
                                                              absl::StrJoin(pose->markers_dropped, ", "), ")").c_str());
    std::vector<calib::DetectedMarker> used;
    for (const calib::DetectedMarker& m : *detected) {
      if (std::find(pose->markers_used.begin(), pose->markers_used.end(), m.id) != pose->markers_used.end()) used.push_back(m);
    }
    on_ground.push_back({&cam.model, pose->pose.world_from_cam, std::move(used)});
    results.push_back(*std::move(pose));
  }

  scene::Rig out = *rig;
  std::string json = "{\"cameras\": [";
  for (size_t c = 0; c < out.cameras.size(); ++c) {
    out.cameras[c].upper_from_cam = upper_from_base * results[c].pose.world_from_cam;
    const calib::MarkerPoseResult& r = results[c];
    absl::StrAppend(&json, c ? ", " : "", "{\"id\": \"", out.cameras[c].id, "\", \"upper_from_cam\": ",
                    PoseJson(out.cameras[c].upper_from_cam),
                    absl::StrFormat(", \"rms_px\": %.6g, \"max_px\": %.6g", r.pose.rms_px, r.pose.max_px),
                    ", \"markers\": ", IdsJson(r.markers_used), ", \"corners\": ", r.corners,
                    ", \"dropped\": ", IdsJson(r.markers_dropped), ", \"not_in_layout\": ", IdsJson(r.ids_not_in_layout),
                    "}");
  }
  json += "], \"seams\": [";
  const std::vector<calib::SeamError> seams = calib::SeamErrors(on_ground);
  for (size_t i = 0; i < seams.size(); ++i) {
    const calib::SeamError& s = seams[i];
    absl::StrAppend(&json, i ? ", " : "", "{\"cameras\": [\"", out.cameras[s.camera_a].id, "\", \"",
                    out.cameras[s.camera_b].id, "\"], \"corners\": ", s.corners,
                    absl::StrFormat(", \"mean_m\": %.6g, \"max_m\": %.6g}", s.mean_m, s.max_m));
    std::fprintf(stderr, "excaview-calib extrinsics: seam %s-%s: %d corners, mean %.2f cm, max %.2f cm\n",
                 out.cameras[s.camera_a].id.c_str(), out.cameras[s.camera_b].id.c_str(), s.corners, 100 * s.mean_m,
                 100 * s.max_m);
  }
  json += "]}\n";
  if (auto s = scene::WriteRig(out, output); !s.ok()) return s;
  std::cout << json;
  return absl::OkStatus();
}

std::string JsonString(const std::string& text) {
  std::string out = "\"";
  for (const char c : text) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      out += absl::StrFormat("\\u%04x", c);
    } else {
      out += c;
    }
  }
  return out + "\"";
}

absl::Status RunHandEye(int argc, char** argv) {
  auto parsed = ParseSubcommand("hand-eye", argc, argv, {"rig", "poses", "board", "o", "output", "min-corners"},
                                kHandEyeUsage);
  if (!parsed.ok()) return parsed.status();
  if (!parsed->has_value()) return absl::OkStatus();
  const CliArgs& args = **parsed;
  const std::string rig_path = args.Get("rig");
  const std::string poses_path = args.Get("poses");
  const std::string board_path = args.Get("board");
  const std::string output = args.Get("output", args.Get("o"));
  if (rig_path.empty()) return absl::InvalidArgumentError("hand-eye: --rig RIG.yaml is required");
  if (poses_path.empty()) return absl::InvalidArgumentError("hand-eye: --poses POSES.csv is required");
  if (board_path.empty()) return absl::InvalidArgumentError("hand-eye: --board BOARD.yaml is required");
  if (output.empty()) return absl::InvalidArgumentError("hand-eye: -o OUT.yaml is required");
  auto min_corners = GetInt(args, "min-corners", 8, "hand-eye");
  if (!min_corners.ok()) return min_corners.status();
  if (*min_corners < 4) return absl::InvalidArgumentError("hand-eye: --min-corners must be at least 4");

  auto rig = scene::ReadRig(rig_path);
  if (!rig.ok()) return rig.status();
  if (!rig->rgbd) {
    return absl::InvalidArgumentError(
        absl::StrCat("hand-eye: the rig '", rig_path, "' has no rgbd section (docs/RIG.md): nothing to calibrate"));
  }
  const scene::RgbdSensor& sensor = *rig->rgbd;
  auto board = calib::ReadMarkerBoard(board_path);
  if (!board.ok()) return board.status();
  auto poses = calib::ReadArmPosesCsv(poses_path);
  if (!poses.ok()) return poses.status();
  auto machine = scene::MachineModel::Load(rig->machine);
  if (!machine.ok()) return machine.status();
  const int link = machine->LinkIndex(sensor.link);
  if (link < 0) {
    return absl::InvalidArgumentError(absl::StrCat("hand-eye: the rgbd sensor's link '", sensor.link,
                                                   "' is not a link of the machine '", machine->robot_name(), "'"));
  }

  // Every pose and image is checked before any is worked on: a wrong joint name or path fails
  // at once.
  std::vector<calib::HandEyeView> views;
  std::vector<cv::Mat> images;
  for (const calib::ArmPose& pose : *poses) {
    const std::string where = absl::StrCat("hand-eye: ", poses_path, ":", pose.line);
    auto valid = machine->Validate(pose.joints);
    if (!valid.ok()) return absl::Status(valid.status().code(), absl::StrCat(where, ": ", valid.status().message()));
    auto image = scene::ReadImage(pose.image);
    if (!image.ok()) {
      if (absl::IsNotFound(image.status())) {
        return absl::NotFoundError(absl::StrCat(where, ": cannot read the image '", pose.image.string(), "'"));
      }
      return absl::InvalidArgumentError(absl::StrCat(where, ": '", pose.image.string(), "' is not a readable image"));
    }
    if (image->cols != sensor.intrinsics.width || image->rows != sensor.intrinsics.height) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": the image '", pose.image.string(), "' is ", image->cols,
                                                     "x", image->rows, ", the sensor's intrinsics ",
                                                     sensor.intrinsics.width, "x", sensor.intrinsics.height));
    }
    calib::HandEyeView view;
    view.name = pose.image.string();
    const double swing = valid->count(machine->swing_joint()) ? valid->at(machine->swing_joint()) : 0.0;
    view.base_from_link = scene::MachineModel::BaseFromUpper(swing) * machine->UpperFromLinks(*valid)[link];
    views.push_back(std::move(view));
    images.push_back(*std::move(image));
  }
  int with_markers = 0;
  for (size_t i = 0; i < views.size(); ++i) {
    auto detected = calib::DetectArucoMarkers(images[i], board->dictionary);
    if (!detected.ok()) return absl::InvalidArgumentError(absl::StrCat("hand-eye: ", views[i].name, ": ", detected.status().message()));
    const int corners = calib::AddBoardCorners(*board, *detected, &views[i]);
    if (corners == 0) {
      views[i].unusable = absl::StrCat("no ", board->dictionary.name, " marker of the board found");
    } else {
      ++with_markers;
    }
    std::fprintf(stderr, "excaview-calib hand-eye: %s: %d board markers, %d corners\n", views[i].name.c_str(),
                 corners / 4, corners);
  }
  if (with_markers == 0) {
    return absl::InvalidArgumentError(absl::StrCat("hand-eye: no ", board->dictionary.name,
                                                   " marker of the board found in any of the ", views.size(),
                                                   " images (the board's dictionary or the images are wrong)"));
  }
  calib::HandEyeOptions options;
  options.min_corners = *min_corners;
  options.link_from_sensor_guess = sensor.link_from_sensor;
  auto result = calib::SolveHandEye(sensor.intrinsics, views, options);
  if (!result.ok()) return absl::Status(result.status().code(), absl::StrCat("hand-eye: ", result.status().message()));
  for (const std::string& w : result->warnings) std::fprintf(stderr, "excaview-calib hand-eye: warning: %s\n", w.c_str());
  std::fprintf(stderr, "excaview-calib hand-eye: %d poses, %d corners, rms %.3f px, max %.3f px (start: %s, rms %.3f px)\n",
               result->views_used, result->corners, result->rms_px, result->max_px, result->start_method.c_str(),
               result->start_rms_px);

  std::string json = absl::StrCat("{\"arm_from_sensor\": ", PoseJson(result->link_from_sensor),
                                  ", \"base_from_board\": ", PoseJson(result->base_from_board),
                                  absl::StrFormat(", \"rms_px\": %.6g, \"max_px\": %.6g", result->rms_px, result->max_px),
                                  ", \"start\": {\"method\": ", JsonString(result->start_method),
                                  absl::StrFormat(", \"rms_px\": %.6g}, \"motion_axis_spread_deg\": %.6g",
                                                  result->start_rms_px, result->motion_axis_spread_deg),
                                  ", \"images\": [");
  for (size_t i = 0; i < result->views.size(); ++i) {
    const calib::HandEyeViewResult& v = result->views[i];
    absl::StrAppend(&json, i ? ", " : "", "{\"image\": ", JsonString(v.name), ", \"line\": ", (*poses)[i].line,
                    ", \"used\": ", v.used ? "true" : "false", ", \"corners\": ", v.corners);
    if (v.used) {
      absl::StrAppend(&json, absl::StrFormat(", \"rms_px\": %.6g, \"max_px\": %.6g", v.rms_px, v.max_px),
                      ", \"dropped\": ", IdsJson(v.dropped));
    } else {
      absl::StrAppend(&json, ", \"skipped\": ", JsonString(v.skipped));
    }
    json += "}";
  }
  json += "], \"warnings\": [";
  for (size_t i = 0; i < result->warnings.size(); ++i) absl::StrAppend(&json, i ? ", " : "", JsonString(result->warnings[i]));
  json += "]}\n";

  scene::Rig out = *rig;
  out.rgbd->link_from_sensor = result->link_from_sensor;
  if (auto s = scene::WriteRig(out, output); !s.ok()) return s;
  std::cout << json;
  return absl::OkStatus();
}

// The images of --images: a comma list, or a folder's image files in name order.
absl::StatusOr<std::vector<std::filesystem::path>> IntrinsicsImages(const std::string& option) {
  std::error_code error;
  if (std::filesystem::is_directory(option, error)) {
    static const std::set<std::string> kExtensions = {".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".pgm", ".tif", ".tiff"};
    std::vector<std::filesystem::path> files;
    for (const auto& entry : std::filesystem::directory_iterator(option, error)) {
      std::string ext = entry.path().extension().string();
      std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
      if (entry.is_regular_file(error) && kExtensions.count(ext)) files.push_back(entry.path());
    }
    if (error) return absl::NotFoundError(absl::StrCat("intrinsics: cannot list the folder '", option, "'"));
    if (files.empty()) {
      return absl::InvalidArgumentError(absl::StrCat(
          "intrinsics: the folder '", option, "' holds no images (.png, .jpg, .jpeg, .bmp, .ppm, .pgm, .tif, .tiff)"));
    }
    std::sort(files.begin(), files.end());
    return files;
  }
  std::vector<std::filesystem::path> files;
  for (const std::string& part : std::vector<std::string>(absl::StrSplit(option, ','))) {
    if (part.empty()) return absl::InvalidArgumentError(absl::StrCat("intrinsics: --images: an empty name in '", option, "'"));
    files.emplace_back(part);
  }
  return files;
}

absl::Status RunIntrinsics(int argc, char** argv) {
  auto parsed = ParseSubcommand("intrinsics", argc, argv, {"images", "board", "square", "size", "o", "output"},
                                kIntrinsicsUsage);
  if (!parsed.ok()) return parsed.status();
  if (!parsed->has_value()) return absl::OkStatus();
  const CliArgs& args = **parsed;
  const std::string images_option = args.Get("images");
  const std::string output = args.Get("output", args.Get("o"));
  if (images_option.empty()) return absl::InvalidArgumentError("intrinsics: --images A,B,...|FOLDER is required");
  if (!args.Has("board")) return absl::InvalidArgumentError("intrinsics: --board COLSxROWS is required");
  if (!args.Has("square")) return absl::InvalidArgumentError("intrinsics: --square M is required");
  if (output.empty()) return absl::InvalidArgumentError("intrinsics: -o OUT.yaml is required");
  auto board_size = args.GetSize("board", 0, 0);
  if (!board_size.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat("intrinsics: --board: expected the inner corners as COLSxROWS such as 9x6, got '", args.Get("board"), "'"));
  }
  auto square = args.GetDouble("square", 0.0);
  if (!square.ok()) return absl::InvalidArgumentError(absl::StrCat("intrinsics: ", square.status().message()));
  const calib::CheckerboardSpec board{board_size->first, board_size->second, *square};
  if (auto s = calib::ValidateCheckerboard(board); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("intrinsics: --board ", args.Get("board"), " --square ",
                                                   args.Get("square"), ": ", s.message()));
  }
  std::optional<std::pair<int, int>> want_size;
  if (args.Has("size")) {
    auto size = args.GetSize("size", 0, 0);
    if (!size.ok()) return absl::InvalidArgumentError(absl::StrCat("intrinsics: ", size.status().message()));
    if (size->first <= 0 || size->second <= 0) {
      return absl::InvalidArgumentError(absl::StrCat("intrinsics: --size must be positive, got '", args.Get("size"), "'"));
    }
    want_size = *size;
  }
  // The output's place is checked before the work, so a typo does not cost a calibration.
  {
    std::error_code error;
    const std::filesystem::path out_path(output);
    const std::filesystem::path folder = out_path.has_parent_path() ? out_path.parent_path() : ".";
    if (std::filesystem::is_directory(out_path, error)) {
      return absl::InvalidArgumentError(absl::StrCat("intrinsics: cannot write '", output, "': it is a folder"));
    }
    if (!std::filesystem::is_directory(folder, error)) {
      return absl::InvalidArgumentError(
          absl::StrCat("intrinsics: cannot write '", output, "': the folder '", folder.string(), "' does not exist"));
    }
    if (access(folder.c_str(), W_OK) != 0 ||
        (std::filesystem::exists(out_path, error) && access(out_path.c_str(), W_OK) != 0)) {
      return absl::InvalidArgumentError(absl::StrCat("intrinsics: cannot write '", output, "': permission denied"));
    }
  }
  auto files = IntrinsicsImages(images_option);
  if (!files.ok()) return files.status();

  // One image at a time (a few megabytes each); the size check and the detection as it is read.
  std::vector<calib::IntrinsicsView> views;
  std::vector<std::string> unreadable;
  std::string first_image;
  int width = 0, height = 0;
  for (const std::filesystem::path& file : *files) {
    const std::string name = file.string();
    auto image = scene::ReadImage(file);
    if (!image.ok()) {
      if (absl::IsNotFound(image.status())) {
        return absl::NotFoundError(absl::StrCat("intrinsics: cannot read the image '", name, "'"));
      }
      std::fprintf(stderr, "excaview-calib intrinsics: warning: %s: not a readable image, skipped\n", name.c_str());
      unreadable.push_back(name);
      continue;
    }
    if (want_size && (image->cols != want_size->first || image->rows != want_size->second)) {
      return absl::InvalidArgumentError(absl::StrCat("intrinsics: ", name, ": the image is ", image->cols, "x",
                                                     image->rows, ", --size says ", want_size->first, "x",
                                                     want_size->second));
    }
    if (first_image.empty()) {
      first_image = name;
      width = image->cols;
      height = image->rows;
    } else if (image->cols != width || image->rows != height) {
      return absl::InvalidArgumentError(absl::StrCat("intrinsics: ", name, ": the image is ", image->cols, "x",
                                                     image->rows, ", the first image (", first_image, ") ", width, "x",
                                                     height, ": all images must come from one camera at one resolution"));
    }
    auto corners = calib::DetectCheckerboard(*image, board);
    if (!corners.ok()) return absl::InvalidArgumentError(absl::StrCat("intrinsics: ", name, ": ", corners.status().message()));
    if (corners->empty()) {
      std::fprintf(stderr, "excaview-calib intrinsics: warning: %s: no %dx%d checkerboard found, skipped\n", name.c_str(),
                   board.inner_cols, board.inner_rows);
    } else {
      std::fprintf(stderr, "excaview-calib intrinsics: %s: %zu corners\n", name.c_str(), corners->size());
    }
    views.push_back({name, *std::move(corners)});
  }
  if (views.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("intrinsics: none of the ", files->size(),
                                                   " images is readable (", absl::StrJoin(unreadable, ", "), ")"));
  }
  auto result = calib::CalibrateFisheyeIntrinsics(board, width, height, views);
  if (!result.ok()) return absl::Status(result.status().code(), absl::StrCat("intrinsics: ", result.status().message()));
  for (const calib::IntrinsicsViewResult& v : result->views) {
    if (v.used) {
      std::fprintf(stderr, "excaview-calib intrinsics: %s: rms %.3f px, max %.3f px\n", v.name.c_str(), v.rms_px, v.max_px);
    } else if (v.rejected_in_round > 0) {
      std::fprintf(stderr, "excaview-calib intrinsics: %s: rejected, %s\n", v.name.c_str(), v.skipped.c_str());
    }
  }
  for (const std::string& w : result->warnings) {
    // Skipped and rejected views have had their line above.
    if (absl::EndsWith(w, ", skipped") || absl::EndsWith(w, ", rejected")) continue;
    std::fprintf(stderr, "excaview-calib intrinsics: warning: %s\n", w.c_str());
  }
  const calib::KannalaBrandtModel& m = result->model;
  std::fprintf(stderr,
               "excaview-calib intrinsics: %d of %zu views, %d corners, rms %.3f px, max %.3f px (%d calibrations); "
               "fx %.3f, fy %.3f, cx %.3f, cy %.3f\n",
               result->views_used, files->size(), result->corners, result->rms_px, result->max_px, result->rounds, m.fx,
               m.fy, m.cx - 0.5, m.cy - 0.5);

  // OpenCV's pixel convention, as in the file; %.17g reads back to the same doubles.
  std::string json = absl::StrFormat(
      "{\"camera_matrix\": [[%.17g, 0, %.17g], [0, %.17g, %.17g], [0, 0, 1]], \"dist_coeffs\": [%.17g, %.17g, %.17g, "
      "%.17g], \"resolution\": [%d, %d], \"rms_px\": %.6g, \"max_px\": %.6g, \"views_used\": %d, \"corners\": %d, "
      "\"rounds\": %d, \"images\": [",
      m.fx, m.cx - 0.5, m.fy, m.cy - 0.5, m.k[0], m.k[1], m.k[2], m.k[3], m.width, m.height, result->rms_px,
      result->max_px, result->views_used, result->corners, result->rounds);
  size_t next_view = 0;
  bool first = true;
  for (const std::filesystem::path& file : *files) {
    absl::StrAppend(&json, first ? "" : ", ", "{\"image\": ", JsonString(file.string()));
    first = false;
    if (next_view < result->views.size() && result->views[next_view].name == file.string()) {
      const calib::IntrinsicsViewResult& v = result->views[next_view++];
      absl::StrAppend(&json, ", \"used\": ", v.used ? "true" : "false");
      if (v.used || v.rejected_in_round > 0) {
        absl::StrAppend(&json, absl::StrFormat(", \"rms_px\": %.6g, \"max_px\": %.6g", v.rms_px, v.max_px));
      }
      if (!v.used) absl::StrAppend(&json, ", \"skipped\": ", JsonString(v.skipped));
    } else {
      absl::StrAppend(&json, ", \"used\": false, \"skipped\": \"not a readable image\"");
    }
    json += "}";
  }
  json += "], \"warnings\": [";
  std::vector<std::string> warnings;
  for (const std::string& name : unreadable) warnings.push_back(absl::StrCat(name, ": not a readable image, skipped"));
  warnings.insert(warnings.end(), result->warnings.begin(), result->warnings.end());
  for (size_t i = 0; i < warnings.size(); ++i) absl::StrAppend(&json, i ? ", " : "", JsonString(warnings[i]));
  json += "]}\n";

  if (auto s = calib::WriteOpenCvFisheyeYaml(m, output); !s.ok()) return s;
  std::cout << json;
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
  if (command == "extrinsics") return RunExtrinsics(argc - 1, argv + 1);
  if (command == "hand-eye") return RunHandEye(argc - 1, argv + 1);
  if (command == "intrinsics") return RunIntrinsics(argc - 1, argv + 1);
  return absl::InvalidArgumentError(
      absl::StrCat("unknown subcommand '", command, "' (see --help)"));
}

}  // namespace
}  // namespace excaview::tools

int main(int argc, char** argv) {
  return excaview::tools::ReportAndExit("excaview-calib", excaview::tools::Run(argc, argv));
}
