#include "server/config.h"

#include <cmath>
#include <set>

#include <yaml-cpp/yaml.h>

#include "absl/strings/str_cat.h"

namespace excaview::server {
namespace {

std::string Where(const std::filesystem::path& path, const YAML::Node& node) {
  return absl::StrCat(path.string(), ":", node.Mark().line + 1);
}

absl::Status CheckKeys(const std::filesystem::path& path, const YAML::Node& map, const std::set<std::string>& allowed,
                       const std::string& what) {
  if (!map.IsMap()) return absl::InvalidArgumentError(absl::StrCat(Where(path, map), ": ", what, " must be a mapping"));
  for (const auto& kv : map) {
    const std::string key = kv.first.as<std::string>();
    if (!allowed.count(key)) {
      return absl::InvalidArgumentError(absl::StrCat(Where(path, kv.first), ": unknown key '", key, "' in ", what));
    }
  }
  return absl::OkStatus();
}

template <typename T>
absl::Status Get(const std::filesystem::path& path, const YAML::Node& map, const char* key, T* out) {
  const YAML::Node node = map[key];
  if (!node) return absl::OkStatus();
  try {
    *out = node.as<T>();
  } catch (const YAML::Exception&) {
    return absl::InvalidArgumentError(absl::StrCat(Where(path, node), ": '", key, "' has the wrong type"));
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<scene::DomeSampling> ParseDomeSampling(std::string_view name) {
  if (name == "texture") return scene::DomeSampling::kTexture;
  if (name == "cameras") return scene::DomeSampling::kCameras;
  return absl::InvalidArgumentError(absl::StrCat("dome_sampling must be texture or cameras, got '", std::string(name), "'"));
}

absl::StatusOr<DaemonOptions> ReadDaemonConfig(const std::filesystem::path& path) {
  if (!std::filesystem::is_regular_file(path)) return absl::NotFoundError(absl::StrCat("config file not found: ", path.string()));
  YAML::Node root;
  try {
    root = YAML::LoadFile(path.string());
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(path.string(), ":", e.mark.line + 1, ": ", e.msg));
  }
  DaemonOptions options;
  if (root.IsNull()) return options;
  if (auto s = CheckKeys(path, root, {"listen", "rig", "record", "limits", "stale_after_s", "decode_scale", "dome_sampling", "frame_pacing", "renders_at_once"}, "the config"); !s.ok()) return s;
  const std::filesystem::path dir = path.parent_path();
  std::string rig, record;
  if (auto s = Get(path, root, "listen", &options.listen); !s.ok()) return s;
  if (auto s = Get(path, root, "rig", &rig); !s.ok()) return s;
  if (auto s = Get(path, root, "record", &record); !s.ok()) return s;
  if (auto s = Get(path, root, "stale_after_s", &options.stale_after_s); !s.ok()) return s;
  if (auto s = Get(path, root, "decode_scale", &options.decode_scale); !s.ok()) return s;
  if (options.decode_scale != 1 && options.decode_scale != 2 && options.decode_scale != 4) {
    return absl::InvalidArgumentError(absl::StrCat(Where(path, root["decode_scale"]), ": decode_scale must be 1, 2 or 4"));
  }
  if (auto s = Get(path, root, "frame_pacing", &options.frame_pacing); !s.ok()) return s;
  if (auto s = Get(path, root, "renders_at_once", &options.renders_at_once); !s.ok()) return s;
  if (options.renders_at_once < 1 || options.renders_at_once > kMaxRendersAtOnce) {
    return absl::InvalidArgumentError(
        absl::StrCat(Where(path, root["renders_at_once"]), ": renders_at_once must be 1 to ", kMaxRendersAtOnce));
  }
  std::string sampling;
  if (auto s = Get(path, root, "dome_sampling", &sampling); !s.ok()) return s;
  if (!sampling.empty()) {
    auto parsed = ParseDomeSampling(sampling);
    if (!parsed.ok()) return absl::InvalidArgumentError(absl::StrCat(Where(path, root["dome_sampling"]), ": ", parsed.status().message()));
    options.dome_sampling = *parsed;
  }
  if (!rig.empty()) options.rig_path = std::filesystem::path(rig).is_absolute() ? std::filesystem::path(rig) : dir / rig;
  if (!record.empty()) options.record_path = std::filesystem::path(record).is_absolute() ? std::filesystem::path(record) : dir / record;
  if (!(options.stale_after_s > 0.0 && std::isfinite(options.stale_after_s))) {
    return absl::InvalidArgumentError(absl::StrCat(Where(path, root["stale_after_s"]), ": stale_after_s must be > 0"));
  }
  if (const YAML::Node limits = root["limits"]) {
    if (auto s = CheckKeys(path, limits, {"max_viewers", "max_width", "max_height", "max_fps", "max_message_mb", "max_image_mb"},
                           "limits");
        !s.ok())
      return s;
    double message_mb = options.max_message_bytes / 1048576.0, image_mb = options.max_image_bytes / 1048576.0;
    if (auto s = Get(path, limits, "max_viewers", &options.max_viewers); !s.ok()) return s;
    if (auto s = Get(path, limits, "max_width", &options.view_limits.max_width); !s.ok()) return s;
    if (auto s = Get(path, limits, "max_height", &options.view_limits.max_height); !s.ok()) return s;
    if (auto s = Get(path, limits, "max_fps", &options.view_limits.max_fps); !s.ok()) return s;
    if (auto s = Get(path, limits, "max_message_mb", &message_mb); !s.ok()) return s;
    if (auto s = Get(path, limits, "max_image_mb", &image_mb); !s.ok()) return s;
    const std::string where = Where(path, limits);
    if (options.max_viewers < 1) return absl::InvalidArgumentError(absl::StrCat(where, ": max_viewers must be >= 1"));
    for (int v : {options.view_limits.max_width, options.view_limits.max_height}) {
      if (v < 1 || v > 4096) return absl::InvalidArgumentError(absl::StrCat(where, ": max_width and max_height must be in 1..4096"));
    }
    if (!(options.view_limits.max_fps >= 0.0)) return absl::InvalidArgumentError(absl::StrCat(where, ": max_fps must be >= 0"));
    if (!(message_mb >= 1.0 && message_mb <= 1024.0) || !(image_mb >= 0.1 && image_mb <= message_mb)) {
      return absl::InvalidArgumentError(absl::StrCat(where, ": need 1 <= max_message_mb <= 1024 and 0.1 <= max_image_mb <= max_message_mb"));
    }
    options.max_message_bytes = static_cast<std::int64_t>(message_mb * 1048576.0);
    options.max_image_bytes = static_cast<std::int64_t>(image_mb * 1048576.0);
  }
  return options;
}

}  // namespace excaview::server
