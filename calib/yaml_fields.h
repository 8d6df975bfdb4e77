// Reading small calibration description files (YAML) with errors that name the file and line.
// Used by the marker layout and the marker board readers; header-only, yaml-cpp stays private
// to the calib library.
#pragma once

#include <filesystem>
#include <set>
#include <string>

#include <yaml-cpp/yaml.h>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"

namespace excaview::calib::yaml_fields {

inline std::string Where(const std::filesystem::path& file, const YAML::Node& node) {
  const YAML::Mark mark = node.Mark();
  if (mark.line < 0) return file.string();
  return absl::StrCat(file.string(), ":", mark.line + 1);
}

// Loads the file; NotFound if it cannot be opened, InvalidArgument if it is not YAML or its top
// level is not a map.
inline absl::StatusOr<YAML::Node> LoadMap(const std::filesystem::path& file) {
  std::error_code error;
  if (!std::filesystem::is_regular_file(file, error)) {
    return absl::NotFoundError(absl::StrCat("cannot open '", file.string(), "'"));
  }
  YAML::Node root;
  try {
    root = YAML::LoadFile(file.string());
  } catch (const YAML::BadFile&) {
    return absl::NotFoundError(absl::StrCat("cannot open '", file.string(), "'"));
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(
        absl::StrCat(file.string(), ":", e.mark.line + 1, ": not valid YAML: ", e.msg));
  }
  if (!root.IsMap()) return absl::InvalidArgumentError(absl::StrCat(file.string(), ": expected a YAML map"));
  return root;
}

inline absl::Status Unknown(const std::filesystem::path& file, const YAML::Node& map,
                            const std::set<std::string>& allowed, const std::string& section) {
  for (const auto& kv : map) {
    const std::string key = kv.first.as<std::string>();
    if (!allowed.count(key)) {
      return absl::InvalidArgumentError(absl::StrCat(Where(file, kv.first), ": unknown key '", key, "' in ", section));
    }
  }
  return absl::OkStatus();
}

template <typename T>
absl::StatusOr<T> Get(const std::filesystem::path& file, const YAML::Node& map, const std::string& key,
                      const std::string& section) {
  const YAML::Node node = map[key];
  if (!node) return absl::InvalidArgumentError(absl::StrCat(Where(file, map), ": missing '", key, "' in ", section));
  try {
    return node.as<T>();
  } catch (const YAML::Exception&) {
    return absl::InvalidArgumentError(
        absl::StrCat(Where(file, node), ": '", key, "' in ", section, " has the wrong type"));
  }
}

}  // namespace excaview::calib::yaml_fields
