// excaview-calib: the calibration procedures, one subcommand each.
#include <iostream>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "calib/dlt.h"
#include "tools/cli_args.h"

namespace excaview::tools {
namespace {

constexpr char kUsage[] = R"(excaview-calib: calibration procedures.

Usage: excaview-calib SUBCOMMAND [options]   (excaview-calib SUBCOMMAND --help for its options)

Subcommands:
  dlt --pairs FILE.csv       projection matrix of a perspective camera from >= 6 3D-2D point
                             pairs (direct linear transform); prints JSON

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

// Subcommands the design plans; naming them apart from typos tells the user they are coming.
constexpr const char* kPlanned[] = {"extrinsics", "hand-eye"};

absl::Status RunDlt(int argc, char** argv) {
  auto parsed = CliArgs::Parse(argc, argv, {"pairs"}, {"help", "h"});
  if (!parsed.ok()) return parsed.status();
  const CliArgs& args = *parsed;
  if (args.Has("help") || args.Has("h")) {
    std::cout << kDltUsage;
    return absl::OkStatus();
  }
  if (!args.positional().empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat("dlt: unexpected argument '", args.positional()[0], "'"));
  }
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

absl::Status Run(int argc, char** argv) {
  if (argc < 2) return absl::InvalidArgumentError("missing subcommand (see --help)");
  const std::string command = argv[1];
  if (command == "--help" || command == "-h" || command == "help") {
    std::cout << kUsage;
    return absl::OkStatus();
  }
  // The subcommand's own parser sees it as argv[0], the program name.
  if (command == "dlt") return RunDlt(argc - 1, argv + 1);
  for (const char* planned : kPlanned) {
    if (command == planned) {
      return absl::InvalidArgumentError(absl::StrCat(
          "subcommand '", command, "' is not available yet; only 'dlt' is (see --help)"));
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
