#include "calib/camera_model.h"

#include <type_traits>

namespace excaview::calib {

std::string_view CameraModel::ModelName() const {
  return Visit([](const auto& model) -> std::string_view {
    using Model = std::decay_t<decltype(model)>;
    if constexpr (std::is_same_v<Model, PinholeModel>) {
      return "pinhole";
    } else if constexpr (std::is_same_v<Model, OCamModel>) {
      return "ocam";
    } else {
      static_assert(std::is_same_v<Model, KannalaBrandtModel>, "name the new model here");
      return "kannala_brandt";
    }
  });
}

}  // namespace excaview::calib
