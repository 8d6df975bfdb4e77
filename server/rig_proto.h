// The rig as the wire API describes it (excaview.v1.Rig): what a machine must send.
#pragma once

#include <string>

#include "excaview/v1/excaview.pb.h"
#include "scene/machine_model.h"
#include "scene/rig.h"

namespace excaview::server {

// Default ingest limits. A 2048 x 2048 fisheye JPEG at quality 95 is about 2 MB; four of
// them and an RGB-D frame fit a message with room to spare.
constexpr std::int64_t kDefaultMaxMessageBytes = 64ll << 20;
constexpr std::int64_t kDefaultMaxImageBytes = 16ll << 20;

v1::Rig RigToProto(const scene::Rig& rig, const scene::MachineModel& machine,
                   std::int64_t max_message_bytes = kDefaultMaxMessageBytes,
                   std::int64_t max_image_bytes = kDefaultMaxImageBytes);

}  // namespace excaview::server
