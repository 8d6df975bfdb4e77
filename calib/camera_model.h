// Camera models behind one interface.
//
// Every model follows the same conventions, whatever its file format uses:
//  - the camera frame is x right, y down, z forward along the optical axis;
//  - pixel coordinates are continuous, (u, v) = (column, row), and the centre of pixel
//    (column i, row j) is at (i + 0.5, j + 0.5);
//  - CamFromImg returns a unit ray; ImgFromCam returns false for a point the model cannot image
//    (behind a pinhole, outside a fisheye's field of view). The pixel may still fall outside the
//    image rectangle: callers that sample check InImage.
//
// Dispatch is a std::variant: per-point calls go through one switch, and hot loops call Visit()
// once and run the concrete model's inline methods, so there is no virtual call per pixel.
//
// How to add a model:
//  1. Write a struct with `width`, `height`, inline `ImgFromCam`, `CamFromImg`, and
//     `MaxIncidenceRad()` (half field of view about +z), with its parameter order documented.
//  2. Add it to CameraModel::Variant and to ModelName().
//  3. Add a round-trip test (pixel -> ray -> pixel) over its whole valid image.
#pragma once

#include <concepts>
#include <string_view>
#include <type_traits>
#include <utility>
#include <variant>

#include <Eigen/Core>

#include "calib/kannala_brandt_model.h"
#include "calib/ocam_model.h"
#include "calib/pinhole_model.h"

namespace excaview::calib {

class CameraModel {
 public:
  using Variant = std::variant<PinholeModel, OCamModel, KannalaBrandtModel>;

  CameraModel() = default;
  // Only the variant's models convert, so a CameraModel is never wrapped in itself.
  template <typename Model>
    requires(!std::same_as<std::remove_cvref_t<Model>, CameraModel> &&
             std::is_constructible_v<Variant, Model>)
  CameraModel(Model model) : model_(std::move(model)) {}  // NOLINT: implicit on purpose

  bool ImgFromCam(const Eigen::Vector3d& point_in_cam, Eigen::Vector2d* pixel) const {
    return std::visit([&](const auto& m) { return m.ImgFromCam(point_in_cam, pixel); }, model_);
  }
  Eigen::Vector3d CamFromImg(const Eigen::Vector2d& pixel) const {
    return std::visit([&](const auto& m) { return m.CamFromImg(pixel); }, model_);
  }
  // Half-angle of the field of view about the optical axis, radians (> pi/2 for wide fisheyes).
  double MaxIncidenceRad() const {
    return std::visit([](const auto& m) { return m.MaxIncidenceRad(); }, model_);
  }
  int width() const { return std::visit([](const auto& m) { return m.width; }, model_); }
  int height() const { return std::visit([](const auto& m) { return m.height; }, model_); }

  bool InImage(const Eigen::Vector2d& pixel) const {
    return pixel.x() >= 0.0 && pixel.y() >= 0.0 && pixel.x() <= width() && pixel.y() <= height();
  }

  // Runs `f(const ConcreteModel&)`: the way to hoist dispatch out of a per-pixel loop.
  template <typename F>
  decltype(auto) Visit(F&& f) const {
    return std::visit(std::forward<F>(f), model_);
  }
  const Variant& variant() const { return model_; }

  // "pinhole", "ocam" or "kannala_brandt".
  std::string_view ModelName() const;

 private:
  Variant model_;
};

}  // namespace excaview::calib
