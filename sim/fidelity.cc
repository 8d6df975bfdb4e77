#include "sim/fidelity.h"

#include <cmath>

#include <opencv2/imgproc.hpp>

namespace excaview::sim {
namespace {

bool Differs(const cv::Vec3b& a, const cv::Vec3b& b, int threshold) {
  return std::abs(a[0] - b[0]) > threshold || std::abs(a[1] - b[1]) > threshold || std::abs(a[2] - b[2]) > threshold;
}
bool IsBlack(const cv::Vec3b& a) { return a[0] == 0 && a[1] == 0 && a[2] == 0; }

RTCRay Segment(const Eigen::Vector3f& from, const Eigen::Vector3f& to, float tnear) {
  const Eigen::Vector3f d = to - from;
  const float len = d.norm();
  return scene::MakeRay(from, d / len, tnear, len - 0.02f);  // stop short of the ground point
}

}  // namespace

double MaskedNcc(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask, long* count) {
  double sa = 0, sb = 0, saa = 0, sbb = 0, sab = 0;
  long n = 0;
  for (int y = 0; y < a.rows; ++y) {
    for (int x = 0; x < a.cols; ++x) {
      if (!mask.at<std::uint8_t>(y, x)) continue;
      const cv::Vec3b pa = a.at<cv::Vec3b>(y, x), pb = b.at<cv::Vec3b>(y, x);
      const double ga = 0.299 * pa[0] + 0.587 * pa[1] + 0.114 * pa[2];
      const double gb = 0.299 * pb[0] + 0.587 * pb[1] + 0.114 * pb[2];
      sa += ga; sb += gb; saa += ga * ga; sbb += gb * gb; sab += ga * gb;
      ++n;
    }
  }
  if (count) *count = n;
  if (n < 2) return 0.0;
  const double cov = sab / n - (sa / n) * (sb / n);
  const double va = saa / n - (sa / n) * (sa / n);
  const double vb = sbb / n - (sb / n) * (sb / n);
  return va > 0 && vb > 0 ? cov / std::sqrt(va * vb) : 0.0;
}

void FidelityReport::UpdateShares() {
  recovered_share_of_occluded = occluded_px ? double(restored_px) / occluded_px : 0.0;
  recovered_share_of_recoverable = recoverable_px ? double(restored_recoverable_px) / recoverable_px : 0.0;
  remnant_share = occluded_px ? double(remnant_px) / occluded_px : 0.0;
}

void FidelityReport::Accumulate(const FidelityReport& other) {
  occluded_px += other.occluded_px;
  recoverable_px += other.recoverable_px;
  restored_px += other.restored_px;
  restored_recoverable_px += other.restored_recoverable_px;
  remnant_px += other.remnant_px;
  UpdateShares();
}

absl::StatusOr<FidelityReport> EvaluateFidelity(const Simulator& sim, const scene::Renderer& renderer,
                                                const FidelityOptions& options) {
  const scene::JointAngles angles = DiggingCycle::At(options.time_s);
  auto with_machine = sim.RenderCameras(angles, MachineVisibility::kVisible);
  if (!with_machine.ok()) return with_machine.status();
  auto without_machine = sim.RenderCameras(angles, MachineVisibility::kArmInvisible);
  if (!without_machine.ok()) return without_machine.status();
  auto frame = renderer.PrepareFrame(angles, *with_machine);
  if (!frame.ok()) return frame.status();
  auto clean_frame = renderer.PrepareFrame(angles, *without_machine);
  if (!clean_frame.ok()) return clean_frame.status();

  auto view = scene::ViewPreset("birdseye", options.size_px, options.size_px, options.metres_per_pixel);
  if (!view.ok()) return view.status();
  scene::RenderOptions conventional{scene::RenderMode::kConventional, scene::ArmStyle::kHidden};
  scene::RenderOptions judged{options.judged_mode, scene::ArmStyle::kHidden};
  conventional.dome = judged.dome = options.dome;
  FidelityReport report;
  cv::Mat conv_clean, judged_clean;
  renderer.Render(**frame, *view, conventional, &report.conventional);
  renderer.Render(**clean_frame, *view, conventional, &conv_clean);
  renderer.Render(**frame, *view, judged, &report.proposed);
  renderer.Render(**clean_frame, *view, judged, &judged_clean);
  cv::Mat labels;
  auto truth = sim.RenderTruth(*view, angles, /*with_machine=*/false, &labels);
  if (!truth.ok()) return truth.status();
  report.truth = *truth;

  // The true machine and the site's obstacles, for the visibility of ground points.
  const scene::MachineScenes& scenes = renderer.machine_scenes();
  const scene::FrameState& f = **frame;
  scene::ScenePtr true_machine = scenes.device().MakeInstanceScene(
      scenes.Instances(f.upper_from_links, scene::MachineScenes::Representation::kVisual, false));
  const Eigen::Isometry3f base_from_upper = scene::MachineModel::BaseFromUpper(f.swing_rad).cast<float>();
  const scene::Rig& rig = renderer.rig();

  report.occluded_mask = cv::Mat::zeros(view->height, view->width, CV_8U);
  cv::Mat ncc_mask = cv::Mat::zeros(view->height, view->width, CV_8U);
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  for (int y = 0; y < view->height; ++y) {
    for (int x = 0; x < view->width; ++x) {
      const auto label = static_cast<TruthLabel>(labels.at<std::uint8_t>(y, x));
      if (label != TruthLabel::kGround && label != TruthLabel::kCloth &&
          (label != TruthLabel::kPit || options.exclude_pit)) continue;
      Eigen::Vector3d o, d;
      view->RayInView(x + 0.5, y + 0.5, &o, &d);
      const Eigen::Vector3d o_upper = view->parent_from_view * o;
      const Eigen::Vector3f ground(static_cast<float>(o_upper.x()), static_cast<float>(o_upper.y()), 0.0f);
      bool seen_past_machine = false, all_views_clear = true;
      for (size_t c = 0; c < rig.cameras.size(); ++c) {
        const Eigen::Vector3d p_cam = rig.cameras[c].cam_from_upper() * ground.cast<double>();
        Eigen::Vector2d px;
        if (!rig.cameras[c].model.ImgFromCam(p_cam, &px) || !rig.cameras[c].model.InImage(px)) continue;
        const Eigen::Vector3f center = rig.cameras[c].upper_from_cam.translation().cast<float>();
        RTCRay ray = Segment(center, ground, 0.05f);
        rtcOccluded1(true_machine.get(), &context, &ray);
        const bool machine_free = ray.tfar >= 0.0f;
        seen_past_machine |= machine_free;
        RTCRay site_ray = Segment(base_from_upper * center, base_from_upper * ground, 0.05f);
        rtcOccluded1(sim.site().scene(), &context, &site_ray);
        if (!machine_free || site_ray.tfar < 0.0f) all_views_clear = false;
      }
      const cv::Vec3b conv = report.conventional.at<cv::Vec3b>(y, x);
      const cv::Vec3b prop = report.proposed.at<cv::Vec3b>(y, x);
      const bool occluded = Differs(conv, conv_clean.at<cv::Vec3b>(y, x), options.difference_threshold);
      if (occluded) {
        report.occluded_mask.at<std::uint8_t>(y, x) = 255;
        ++report.occluded_px;
        const cv::Vec3b clean = judged_clean.at<cv::Vec3b>(y, x);
        const bool leaks = Differs(prop, clean, options.difference_threshold);
        const bool restored = !leaks && !IsBlack(prop);
        report.remnant_px += leaks && !IsBlack(prop);
        report.restored_px += restored;
        if (seen_past_machine) {
          ++report.recoverable_px;
          report.restored_recoverable_px += restored;
        }
      } else if (label != TruthLabel::kPit && all_views_clear && !IsBlack(prop)) {
        ncc_mask.at<std::uint8_t>(y, x) = 255;
      }
    }
  }
  report.UpdateShares();
  report.ncc = MaskedNcc(report.proposed, report.truth, ncc_mask, &report.ncc_px);
  return report;
}

}  // namespace excaview::sim
