// `excaview-view --health`: the daemon's overall health for scripts and container health
// checks.
#pragma once

#include <string>

#include "absl/status/status.h"

namespace excaview::tools {

// Asks grpc.health.v1.Health/Check with service "" (the daemon as a whole) at `server`.
// OK when it answers SERVING; UNAVAILABLE otherwise, with the answer or the transport's error
// in the message. Gives up after `timeout_s`.
absl::Status CheckDaemonHealth(const std::string& server, double timeout_s);

}  // namespace excaview::tools
