// The daemon's configuration file (YAML). Every key is optional; unknown keys are errors.
//
//   listen: 127.0.0.1:50051         # host:port; 0.0.0.0:50051 to serve the network
//   rig: ../assets/sim_rig/rig.yaml # relative to this file's folder
//   record: /var/lib/excaview/session.exvrec   # record the machine's stream (optional)
//   limits:
//     max_viewers: 16
//     max_width: 4096
//     max_height: 4096
//     max_fps: 0                    # per viewer; 0 = no cap
//     max_message_mb: 64            # one SensorFrame
//     max_image_mb: 16              # one JPEG
//   stale_after_s: 0.25             # a camera silent this long is reported stale
//   decode_scale: 1                 # decode camera JPEGs at 1/1, 1/2 or 1/4 size
//   dome_sampling: texture          # texture (shared per frame) or cameras (exact, per view)
//   frame_pacing: true              # wait for a sensor state due within half a render
//   renders_at_once: 1              # viewers' renders side by side; the rest wait their turn
#pragma once

#include <filesystem>
#include <string_view>

#include "absl/status/statusor.h"
#include "server/daemon.h"

namespace excaview::server {

// Errors name the file and line (InvalidArgument), or NotFound.
absl::StatusOr<DaemonOptions> ReadDaemonConfig(const std::filesystem::path& path);
// "texture" or "cameras" (DaemonOptions::dome_sampling).
absl::StatusOr<scene::DomeSampling> ParseDomeSampling(std::string_view name);

}  // namespace excaview::server
