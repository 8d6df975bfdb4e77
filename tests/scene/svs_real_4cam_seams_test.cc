// How well the four real fisheyes of docs/examples/svs_real_4cam agree on the ground.
//
// Everything is measured in the raw photographs through the shipped rig (each camera's model
// and upper_from_cam; the upper frame is the ground frame, z = 0 the ground), not in a
// rendering, so the numbers say what the calibration does and not what the blending hides:
//  - Seams: a cloth corner found in camera A is put on the ground through A, projected into
//    camera B and refined there to sub-pixel; the distance between the two ground points is the
//    seam error. Only corners found the same way from A to B and from B to A are kept.
//  - Straightness: the cloth's four outer borders are located across their edge profile in
//    every camera that sees them; one line per border is fitted to all cameras' points.
// The photographs are not in the repository (docs/examples/svs_real_4cam/README.md): without
// them the tests skip.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "calib/rigid.h"
#include "scene/rig.h"

namespace excaview::scene {
namespace {

namespace fs = std::filesystem;

fs::path RepoDir() { return fs::path(EXCAVIEW_ASSETS_DIR).parent_path(); }
fs::path ExampleDir() { return RepoDir() / "docs/examples/svs_real_4cam"; }
// Next to the checkout, as regenerate.sh expects them.
fs::path ImagesDir() { return RepoDir().parent_path() / "shared/data/svs_real_4cam/images"; }

// ---------------------------------------------------------------------------------------------
// The scene, in the ground frame (metres; x forward, y left, origin under the car's centre).
//
// The bird's-eye canvas of the data set puts the car in a 2 m x 5 m rectangle and the cloth
// between an outer border 6 m x 10 m and an inner one 2.4 m x 6 m around the car; the cloth's
// corners (x beyond +-3 m, y beyond +-1.2 m) are the checkered parts two cameras see.
constexpr double kCarHalfLength = 2.5;
constexpr double kCarHalfWidth = 1.0;
constexpr double kClothHalfLength = 5.0;
constexpr double kClothHalfWidth = 3.0;
constexpr double kHoleHalfLength = 3.0;
constexpr double kHoleHalfWidth = 1.2;

// Inside the cloth by at least `margin`: not the pavement, not the car nor anything within the
// cloth's inner border (the car's body, its wheels and the reflections of the cloth on them).
bool OnCloth(const Eigen::Vector2d& g, double margin) {
  const double ax = std::abs(g.x()), ay = std::abs(g.y());
  if (ax > kClothHalfLength - margin || ay > kClothHalfWidth - margin) return false;
  return ax > kHoleHalfLength + margin || ay > kHoleHalfWidth + margin;
}
bool OutsideCar(const Eigen::Vector2d& g, double margin) {
  return std::abs(g.x()) > kCarHalfLength + margin || std::abs(g.y()) > kCarHalfWidth + margin;
}

// Rays that meet the ground at less than this angle spread a pixel over many centimetres
// (and make any height of the cloth's wrinkles a large shift): not used.
constexpr double kMinDepressionDeg = 8.0;
// Where a pixel covers more ground than this (its footprint's longer axis), a one-pixel error
// is already more than the centimetres asked for, and the cloth's 39 cm squares are only a few
// pixels long: such points are not used.
constexpr double kMaxGroundPerPixelM = 0.05;
// Image points this close to the frame are not used (cornerSubPix and the profiles need room).
constexpr double kFrameMarginPx = 12.0;

struct View {
  std::string id;
  calib::CameraModel model;
  Eigen::Isometry3d ground_from_cam;
  Eigen::Isometry3d cam_from_ground;
  cv::Mat gray;      // CV_8U, for the corner detector
  cv::Mat smoothed;  // CV_32F, Gaussian sigma 1 px, for the edge profiles
};

// The ground point of a pixel (project convention), if its ray is within the model's field of
// view and meets the ground steeply enough.
std::optional<Eigen::Vector2d> GroundFromPixel(const View& v, const Eigen::Vector2d& pixel) {
  const Eigen::Vector3d ray_in_cam = v.model.CamFromImg(pixel);
  if (ray_in_cam.z() < std::cos(v.model.MaxIncidenceRad())) return std::nullopt;
  const Eigen::Vector3d ray = v.ground_from_cam.linear() * ray_in_cam;
  if (ray.z() > -std::sin(kMinDepressionDeg * M_PI / 180.0)) return std::nullopt;
  const Eigen::Vector3d centre = v.ground_from_cam.translation();
  return (centre + ray * (-centre.z() / ray.z())).head<2>();
}

// The pixel (project convention) of a ground point, under the same conditions, well inside
// the frame.
std::optional<Eigen::Vector2d> PixelFromGround(const View& v, const Eigen::Vector2d& g) {
  const Eigen::Vector3d point(g.x(), g.y(), 0.0);
  const Eigen::Vector3d ray = (point - v.ground_from_cam.translation()).normalized();
  if (ray.z() > -std::sin(kMinDepressionDeg * M_PI / 180.0)) return std::nullopt;
  Eigen::Vector2d pixel;
  if (!v.model.ImgFromCam(v.cam_from_ground * point, &pixel)) return std::nullopt;
  if (pixel.x() < kFrameMarginPx || pixel.y() < kFrameMarginPx ||
      pixel.x() > v.model.width() - kFrameMarginPx || pixel.y() > v.model.height() - kFrameMarginPx) {
    return std::nullopt;
  }
  return pixel;
}

// Ground distance covered by one pixel there (the longer axis of its footprint), metres.
double GroundPerPixel(const View& v, const Eigen::Vector2d& pixel) {
  const auto g = GroundFromPixel(v, pixel);
  const auto gx = GroundFromPixel(v, pixel + Eigen::Vector2d(1, 0));
  const auto gy = GroundFromPixel(v, pixel + Eigen::Vector2d(0, 1));
  if (!g || !gx || !gy) return INFINITY;
  const Eigen::Matrix2d j = (Eigen::Matrix2d() << *gx - *g, *gy - *g).finished();
  return Eigen::JacobiSVD<Eigen::Matrix2d>(j).singularValues()(0);
}

// Loads the shipped rig and the photographs, or explains why not (empty list).
std::vector<View> LoadViews(std::string* why_not) {
  std::vector<View> views;
  auto rig = ReadRig(ExampleDir() / "rig.yaml");
  if (!rig.ok()) {
    *why_not = std::string(rig.status().message());
    return views;
  }
  for (const RigCamera& cam : rig->cameras) {
    const fs::path path = ImagesDir() / (cam.id + ".png");
    if (!fs::exists(path)) {
      *why_not = "the photographs of docs/examples/svs_real_4cam are not here: " + path.string() +
                 " is missing (see that README)";
      views.clear();
      return views;
    }
    View v;
    v.id = cam.id;
    v.model = cam.model;
    v.ground_from_cam = cam.upper_from_cam;
    v.cam_from_ground = cam.upper_from_cam.inverse();
    v.gray = cv::imread(path.string(), cv::IMREAD_GRAYSCALE);
    if (v.gray.cols != v.model.width() || v.gray.rows != v.model.height()) {
      *why_not = path.string() + " is not " + std::to_string(v.model.width()) + " x " +
                 std::to_string(v.model.height());
      views.clear();
      return views;
    }
    v.gray.convertTo(v.smoothed, CV_32F);
    cv::GaussianBlur(v.smoothed, v.smoothed, cv::Size(0, 0), 1.0);
    views.push_back(std::move(v));
  }
  return views;
}

const View& ViewById(const std::vector<View>& views, const std::string& id) {
  for (const View& v : views) {
    if (v.id == id) return v;
  }
  ADD_FAILURE() << "no camera " << id;
  return views.front();
}

// Pixel conventions: OpenCV's feature functions put the first pixel's centre at 0, the
// project's camera models at 0.5.
Eigen::Vector2d ProjectFromCv(const cv::Point2f& p) { return {p.x + 0.5, p.y + 0.5}; }
cv::Point2f CvFromProject(const Eigen::Vector2d& p) {
  return {static_cast<float>(p.x() - 0.5), static_cast<float>(p.y() - 0.5)};
}

// ---------------------------------------------------------------------------------------------
// Seams.

// cornerSubPix's half window: the cloth's squares are 12 px or more wide where both cameras of
// a seam see them steeply enough, so a 5 px half window holds one corner.
constexpr int kRefineHalfWindowPx = 5;
// A corner predicted from the other camera may move this far while it is refined: larger
// moves are counted as lost (a pose 1 degree off moves the prediction by 2 to 5 px).
constexpr double kMaxRefineMovePx = 6.0;
// The refined patch must hold black and white cloth (grey levels 0..255).
constexpr double kMinPatchContrast = 80.0;
// The same physical corner from both directions: the refined pixels agree this well.
constexpr double kSameCornerPx = 2.0;
// goodFeaturesToTrack's quality level: corners at least this fraction as strong as the
// strongest one in the overlap.
constexpr double kCornerQuality = 0.05;
// Corners are taken this far inside the cloth (off its border and off the car's surroundings).
constexpr double kClothMarginM = 0.10;

struct CornerPair {
  Eigen::Vector2d pixel_a, pixel_b;  // project convention
};

// Refines a corner near `predicted` in v's photograph; nullopt if it moved too far or the patch
// there is not a black-and-white corner.
std::optional<Eigen::Vector2d> RefineCorner(const View& v, const Eigen::Vector2d& predicted) {
  std::vector<cv::Point2f> p = {CvFromProject(predicted)};
  cv::cornerSubPix(v.gray, p, cv::Size(kRefineHalfWindowPx, kRefineHalfWindowPx), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 40, 0.01));
  const Eigen::Vector2d refined = ProjectFromCv(p[0]);
  if ((refined - predicted).norm() > kMaxRefineMovePx) return std::nullopt;
  const int cx = static_cast<int>(std::lround(p[0].x)), cy = static_cast<int>(std::lround(p[0].y));
  const int r = kRefineHalfWindowPx;
  if (cx - r < 0 || cy - r < 0 || cx + r >= v.gray.cols || cy + r >= v.gray.rows) return std::nullopt;
  double lo = 0.0, hi = 0.0;
  cv::minMaxLoc(v.gray(cv::Rect(cx - r, cy - r, 2 * r + 1, 2 * r + 1)), &lo, &hi);
  if (hi - lo < kMinPatchContrast) return std::nullopt;
  return refined;
}

// Corners of the cloth found in a's photograph where a and b both see the cloth, each with its
// refined position in b's photograph.
std::vector<CornerPair> CornersFromTo(const View& a, const View& b) {
  // Where a's pixels show cloth that b sees too (decided every 2 px).
  cv::Mat mask(a.gray.size(), CV_8U, cv::Scalar(0));
  for (int y = 0; y < mask.rows; y += 2) {
    for (int x = 0; x < mask.cols; x += 2) {
      const auto g = GroundFromPixel(a, Eigen::Vector2d(x + 1.0, y + 1.0));
      if (!g || !OnCloth(*g, kClothMarginM) || !OutsideCar(*g, kClothMarginM)) continue;
      if (x < kFrameMarginPx || y < kFrameMarginPx || x > mask.cols - kFrameMarginPx ||
          y > mask.rows - kFrameMarginPx || !PixelFromGround(b, *g)) {
        continue;
      }
      mask(cv::Rect(x, y, 2, 2)).setTo(255);
    }
  }
  std::vector<cv::Point2f> corners;
  cv::goodFeaturesToTrack(a.gray, corners, 1000, kCornerQuality, 6.0, mask, 5);
  if (corners.empty()) return {};
  cv::cornerSubPix(a.gray, corners, cv::Size(kRefineHalfWindowPx, kRefineHalfWindowPx), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 40, 0.01));
  std::vector<CornerPair> pairs;
  for (const cv::Point2f& c : corners) {
    const Eigen::Vector2d pixel_a = ProjectFromCv(c);
    const auto ground = GroundFromPixel(a, pixel_a);
    if (!ground || !OnCloth(*ground, kClothMarginM)) continue;
    const auto predicted = PixelFromGround(b, *ground);
    if (!predicted || GroundPerPixel(a, pixel_a) > kMaxGroundPerPixelM ||
        GroundPerPixel(b, *predicted) > kMaxGroundPerPixelM) {
      continue;
    }
    const auto pixel_b = RefineCorner(b, *predicted);
    if (!pixel_b) continue;
    pairs.push_back({pixel_a, *pixel_b});
  }
  return pairs;
}

struct SeamMatch {
  Eigen::Vector2d pixel_a, pixel_b;
  Eigen::Vector2d ground_a, ground_b;
  double error_m = 0.0;
};

struct SeamResult {
  std::string a, b;
  int found_a_to_b = 0, found_b_to_a = 0;
  std::vector<SeamMatch> matches;
  std::vector<double> errors_m;  // sorted
};

SeamResult MeasureSeam(const View& a, const View& b) {
  SeamResult seam;
  seam.a = a.id;
  seam.b = b.id;
  const std::vector<CornerPair> ab = CornersFromTo(a, b);
  const std::vector<CornerPair> ba = CornersFromTo(b, a);  // pixel_a is in b here
  seam.found_a_to_b = static_cast<int>(ab.size());
  seam.found_b_to_a = static_cast<int>(ba.size());
  for (const CornerPair& p : ab) {
    for (const CornerPair& q : ba) {
      if ((p.pixel_a - q.pixel_b).norm() > kSameCornerPx || (p.pixel_b - q.pixel_a).norm() > kSameCornerPx) {
        continue;
      }
      SeamMatch m;
      m.pixel_a = 0.5 * (p.pixel_a + q.pixel_b);
      m.pixel_b = 0.5 * (p.pixel_b + q.pixel_a);
      // Two detections that cornerSubPix took to the same corner count once.
      if (std::any_of(seam.matches.begin(), seam.matches.end(),
                      [&](const SeamMatch& o) { return (o.pixel_a - m.pixel_a).norm() < kSameCornerPx; })) {
        break;
      }
      const auto ga = GroundFromPixel(a, m.pixel_a);
      const auto gb = GroundFromPixel(b, m.pixel_b);
      if (!ga || !gb) continue;
      m.ground_a = *ga;
      m.ground_b = *gb;
      m.error_m = (*ga - *gb).norm();
      seam.matches.push_back(m);
      seam.errors_m.push_back(m.error_m);
      break;
    }
  }
  std::sort(seam.errors_m.begin(), seam.errors_m.end());
  // To look at the matches: side-by-side crops of both photographs, 6x, named by the error.
  if (const char* dir = std::getenv("EXCAVIEW_SEAM_CROPS")) {
    int k = 0;
    for (const SeamMatch& m : seam.matches) {
      auto crop = [](const View& v, const Eigen::Vector2d& p) {
        cv::Mat c;
        cv::getRectSubPix(v.gray, cv::Size(31, 31), CvFromProject(p), c);
        cv::resize(c, c, cv::Size(), 6, 6, cv::INTER_NEAREST);
        cv::cvtColor(c, c, cv::COLOR_GRAY2BGR);
        cv::drawMarker(c, cv::Point(93, 93), cv::Scalar(0, 0, 255), cv::MARKER_CROSS, 20, 1);
        return c;
      };
      cv::Mat both;
      cv::hconcat(crop(a, m.pixel_a), crop(b, m.pixel_b), both);
      char name[256];
      std::snprintf(name, sizeof(name), "%s/%s_%s_%02d_%.0fmm_%.2f_%.2f_fp%.0f_%.0f.png", dir, a.id.c_str(), b.id.c_str(), k++,
                    1000 * m.error_m, m.ground_a.x(), m.ground_a.y(), 1000 * GroundPerPixel(a, m.pixel_a), 1000 * GroundPerPixel(b, m.pixel_b));
      cv::imwrite(name, both);
    }
  }
  return seam;
}

// Nearest-rank quantile of sorted values.
double Quantile(const std::vector<double>& sorted, double q) {
  if (sorted.empty()) return NAN;
  const size_t rank = static_cast<size_t>(std::ceil(q * static_cast<double>(sorted.size())));
  return sorted[std::clamp<size_t>(rank, 1, sorted.size()) - 1];
}

const std::array<std::array<const char*, 2>, 4> kSeams = {{{"front", "left"}, {"front", "right"},
                                                           {"back", "left"}, {"back", "right"}}};

std::vector<SeamResult> MeasureSeams(const std::vector<View>& views) {
  std::vector<SeamResult> seams;
  for (const auto& s : kSeams) seams.push_back(MeasureSeam(ViewById(views, s[0]), ViewById(views, s[1])));
  return seams;
}

// ---------------------------------------------------------------------------------------------
// Straightness.

struct Border {
  std::string name;
  Eigen::Vector2d origin;  // on the nominal border
  Eigen::Vector2d along;   // unit
  Eigen::Vector2d outward; // unit, off the cloth
  double half_length;      // sampled from -half_length to +half_length along
};

// The outer borders, short of the cloth's corners (where two borders meet).
const std::array<Border, 4> kBorders = {{
    {"front (x = +5 m)", {kClothHalfLength, 0}, {0, 1}, {1, 0}, kClothHalfWidth - 0.3},
    {"back (x = -5 m)", {-kClothHalfLength, 0}, {0, 1}, {-1, 0}, kClothHalfWidth - 0.3},
    {"left (y = +3 m)", {0, kClothHalfWidth}, {1, 0}, {0, 1}, kClothHalfLength - 0.3},
    {"right (y = -3 m)", {0, -kClothHalfWidth}, {1, 0}, {0, -1}, kClothHalfLength - 0.3},
}};

// The border is searched this far either side of its nominal place, on the ground: less than
// a square of the cloth (so the next black/white edge inwards is out of reach).
constexpr double kBorderSearchM = 0.15;
constexpr double kProfileStepM = 0.005;
constexpr double kBorderSampleStepM = 0.05;
// The border's grey step over 2 profile steps (1 cm), at least.
constexpr double kMinBorderGradient = 6.0;

struct EdgePoint {
  std::string camera;
  double along = 0.0;   // position along the border, metres
  double across = 0.0;  // outward offset from the nominal border, metres
};

float SampleGray(const cv::Mat& smoothed, const Eigen::Vector2d& pixel) {
  const float x = static_cast<float>(pixel.x() - 0.5), y = static_cast<float>(pixel.y() - 0.5);
  const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
  const float fx = x - x0, fy = y - y0;
  const float* r0 = smoothed.ptr<float>(y0);
  const float* r1 = smoothed.ptr<float>(y0 + 1);
  return (1 - fy) * ((1 - fx) * r0[x0] + fx * r0[x0 + 1]) + fy * ((1 - fx) * r1[x0] + fx * r1[x0 + 1]);
}

// The border's crossing of the profile at `along` in v's photograph: the strongest grey step
// across it within the search window, to a fraction of a profile step.
std::optional<EdgePoint> BorderPoint(const View& v, const Border& border, double along) {
  const int n = static_cast<int>(std::lround(kBorderSearchM / kProfileStepM));
  std::vector<float> profile;
  for (int i = -n - 1; i <= n + 1; ++i) {
    const Eigen::Vector2d g = border.origin + along * border.along + (i * kProfileStepM) * border.outward;
    const auto pixel = PixelFromGround(v, g);
    if (!pixel) return std::nullopt;
    if (i == 0 && GroundPerPixel(v, *pixel) > kMaxGroundPerPixelM) return std::nullopt;
    profile.push_back(SampleGray(v.smoothed, *pixel));
  }
  // Central differences at i = -n..n (profile index i + n + 1).
  int best = -1;
  double best_abs = 0.0;
  std::vector<double> d(2 * n + 1);
  for (int k = 0; k <= 2 * n; ++k) {
    d[k] = profile[k + 2] - profile[k];
    if (std::abs(d[k]) > best_abs) {
      best_abs = std::abs(d[k]);
      best = k;
    }
  }
  if (best <= 0 || best >= 2 * n || best_abs < kMinBorderGradient) return std::nullopt;
  // A second step of similar strength elsewhere in the window (pavement joints, a fold): ambiguous.
  for (int k = 0; k <= 2 * n; ++k) {
    if (std::abs(k - best) > 4 && std::abs(d[k]) > 0.6 * best_abs &&
        (k == 0 || k == 2 * n || (std::abs(d[k]) >= std::abs(d[k - 1]) && std::abs(d[k]) >= std::abs(d[k + 1])))) {
      return std::nullopt;
    }
  }
  const double l = std::abs(d[best - 1]), c = best_abs, r = std::abs(d[best + 1]);
  const double denom = l - 2 * c + r;
  const double sub = denom < 0 ? 0.5 * (l - r) / denom : 0.0;
  return EdgePoint{v.id, along, (best - n + sub) * kProfileStepM};
}

struct LineFit {
  double offset = 0.0, slope = 0.0;  // across = offset + slope * along
  double Across(double along) const { return offset + slope * along; }
};

LineFit FitLine(const std::vector<EdgePoint>& points) {
  double sa = 0, sc = 0, saa = 0, sac = 0;
  for (const EdgePoint& p : points) {
    sa += p.along;
    sc += p.across;
    saa += p.along * p.along;
    sac += p.along * p.across;
  }
  const double n = static_cast<double>(points.size());
  const double det = n * saa - sa * sa;
  LineFit fit;
  fit.slope = det > 1e-12 ? (n * sac - sa * sc) / det : 0.0;
  fit.offset = (sc - fit.slope * sa) / n;
  return fit;
}

struct CameraMeeting {
  std::string a, b;
  double at_along = 0.0;
  double offset_m = 0.0;  // b's line minus a's line, outward, where they meet
};

struct BorderResult {
  std::string name;
  int sampled = 0, outliers = 0;
  std::vector<EdgePoint> points;  // inliers
  LineFit line;
  double rms_m = 0.0, max_m = 0.0;
  std::vector<std::string> cameras;
  std::vector<CameraMeeting> meetings;
};

// Points farther than this from the line fitted to the rest are not the border (a paver joint,
// a shadow): removed one by one, largest first, and counted.
constexpr double kBorderOutlierM = 0.06;

BorderResult MeasureBorder(const std::vector<View>& views, const Border& border) {
  BorderResult result;
  result.name = border.name;
  for (const View& v : views) {
    int found = 0;
    for (double t = -border.half_length; t <= border.half_length + 1e-9; t += kBorderSampleStepM) {
      const auto p = BorderPoint(v, border, t);
      if (!p) continue;
      result.points.push_back(*p);
      ++found;
    }
    // A camera that sees only a few scattered points of a border does not make a segment.
    if (found > 0 && found < 8) {
      std::erase_if(result.points, [&](const EdgePoint& p) { return p.camera == v.id; });
    } else if (found > 0) {
      result.cameras.push_back(v.id);
    }
  }
  result.sampled = static_cast<int>(result.points.size());
  if (result.points.size() < 3) return result;
  for (;;) {
    result.line = FitLine(result.points);
    auto worst = std::max_element(result.points.begin(), result.points.end(), [&](const EdgePoint& p, const EdgePoint& q) {
      return std::abs(p.across - result.line.Across(p.along)) < std::abs(q.across - result.line.Across(q.along));
    });
    if (std::abs(worst->across - result.line.Across(worst->along)) <= kBorderOutlierM) break;
    result.points.erase(worst);
    ++result.outliers;
  }
  double sum2 = 0.0;
  for (const EdgePoint& p : result.points) {
    const double r = std::abs(p.across - result.line.Across(p.along));
    sum2 += r * r;
    result.max_m = std::max(result.max_m, r);
  }
  result.rms_m = std::sqrt(sum2 / static_cast<double>(result.points.size()));
  // Where two cameras' segments meet: each camera's own line, compared in the middle of the
  // stretch both see (or of the gap between them).
  for (size_t i = 0; i < result.cameras.size(); ++i) {
    for (size_t j = i + 1; j < result.cameras.size(); ++j) {
      std::vector<EdgePoint> pa, pb;
      for (const EdgePoint& p : result.points) {
        if (p.camera == result.cameras[i]) pa.push_back(p);
        if (p.camera == result.cameras[j]) pb.push_back(p);
      }
      if (pa.size() < 5 || pb.size() < 5) continue;
      auto range = [](const std::vector<EdgePoint>& ps) {
        auto [lo, hi] = std::minmax_element(ps.begin(), ps.end(), [](auto& p, auto& q) { return p.along < q.along; });
        return std::pair(lo->along, hi->along);
      };
      const auto [alo, ahi] = range(pa);
      const auto [blo, bhi] = range(pb);
      // Only neighbours along the border: the segments overlap or nearly touch.
      if (std::max(alo, blo) - std::min(ahi, bhi) > 1.0) continue;
      CameraMeeting m;
      m.a = result.cameras[i];
      m.b = result.cameras[j];
      m.at_along = 0.5 * (std::max(alo, blo) + std::min(ahi, bhi));
      m.offset_m = FitLine(pb).Across(m.at_along) - FitLine(pa).Across(m.at_along);
      result.meetings.push_back(m);
    }
  }
  return result;
}

// ---------------------------------------------------------------------------------------------
// Tests.

// Bounds a little above what the example's README reports. They catch a gross error (a wrong
// pose, a wrong pixel convention), not every 1 degree error: with 4 to 17 corners per seam a
// camera turned by 1 degree mostly loses corners rather than shifting them (see the README).
constexpr int kMinCornersPerSeam = 4;
constexpr double kMaxSeamMedianM = 0.045;
constexpr double kMaxSeamP90M = 0.065;
constexpr double kMaxBorderRmsM = 0.025;
constexpr double kMaxMeetingOffsetM = 0.08;

TEST(SvsReal4CamSeams, CornersSeenByTwoCamerasMeetOnTheGround) {
  std::string why_not;
  const std::vector<View> views = LoadViews(&why_not);
  if (views.empty()) GTEST_SKIP() << why_not;
  for (const SeamResult& s : MeasureSeams(views)) {
    const std::string name = s.a + "_" + s.b;
    std::printf("seam %-11s corners %3zu (found %d -> %d, %d <- %d), median %.1f cm, p90 %.1f cm, max %.1f cm\n",
                name.c_str(), s.errors_m.size(), s.found_a_to_b, static_cast<int>(s.errors_m.size()), s.found_b_to_a,
                static_cast<int>(s.errors_m.size()), 100 * Quantile(s.errors_m, 0.5), 100 * Quantile(s.errors_m, 0.9),
                100 * (s.errors_m.empty() ? NAN : s.errors_m.back()));
    ::testing::Test::RecordProperty(name + "_corners", std::to_string(s.errors_m.size()));
    ::testing::Test::RecordProperty(name + "_median_cm", std::to_string(100 * Quantile(s.errors_m, 0.5)));
    ::testing::Test::RecordProperty(name + "_p90_cm", std::to_string(100 * Quantile(s.errors_m, 0.9)));
    SCOPED_TRACE(name);
    EXPECT_GE(static_cast<int>(s.errors_m.size()), kMinCornersPerSeam);
    EXPECT_LT(Quantile(s.errors_m, 0.5), kMaxSeamMedianM);
    EXPECT_LT(Quantile(s.errors_m, 0.9), kMaxSeamP90M);
  }
}

TEST(SvsReal4CamSeams, TheClothsOuterBordersAreStraightAcrossCameras) {
  std::string why_not;
  const std::vector<View> views = LoadViews(&why_not);
  if (views.empty()) GTEST_SKIP() << why_not;
  for (const Border& border : kBorders) {
    const BorderResult r = MeasureBorder(views, border);
    std::string cams;
    for (const std::string& c : r.cameras) cams += (cams.empty() ? "" : "+") + c;
    std::printf("border %-17s %-17s points %3zu of %3d, rms %.2f cm, max %.2f cm, line %+.1f cm %+.2f deg\n",
                r.name.c_str(), cams.c_str(), r.points.size(), r.sampled, 100 * r.rms_m, 100 * r.max_m,
                100 * r.line.offset, std::atan(r.line.slope) * 180 / M_PI);
    for (const CameraMeeting& m : r.meetings) {
      std::printf("    %s | %s at %+.2f m: %+.2f cm\n", m.a.c_str(), m.b.c_str(), m.at_along, 100 * m.offset_m);
    }
    ::testing::Test::RecordProperty("border_" + r.name.substr(0, r.name.find(' ')) + "_rms_cm", std::to_string(100 * r.rms_m));
    SCOPED_TRACE(r.name);
    // Where a pixel covers at most 5 cm, the front and back borders are seen by their own camera
    // alone; the side borders run through three (left, right) or two cameras.
    EXPECT_GE(r.cameras.size(), border.along.x() != 0.0 ? 2u : 1u);
    EXPECT_GT(r.points.size(), 15u);
    EXPECT_LT(r.rms_m, kMaxBorderRmsM);
    for (const CameraMeeting& m : r.meetings) EXPECT_LT(std::abs(m.offset_m), kMaxMeetingOffsetM) << m.a << " | " << m.b;
  }
}

}  // namespace
}  // namespace excaview::scene
