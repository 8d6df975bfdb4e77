// excaview-view's interactive window: the daemon's live stream on the desktop, steered with
// the mouse and keys.
//
// Threads: the window, its events and the overlay live on the calling (main) thread; one
// thread per connection reads and decodes frames, another writes view requests. They meet in
// two latest-wins slots (the newest frame, the newest request), so the window never waits for
// the network and the network never queues stale work.
#pragma once

#include <memory>
#include <string>

#include "absl/status/status.h"
#include "excaview/v1/excaview.pb.h"

namespace grpc {
class Channel;
}  // namespace grpc

namespace excaview::tools {

// The keys and mouse buttons, as printed by `h` and by --help.
extern const char kViewWindowControls[];

// Opens a window on the X display and shows the stream of `server` (reached over `channel`)
// for `initial`, whose request_id the window counts on from, until the operator quits. A
// daemon that is not there or goes away is shown in the window and retried every second.
// Returns InvalidArgument, naming the headless modes, when no window can open.
absl::Status RunViewWindow(const std::string& server, const v1::ViewRequest& initial,
                           std::shared_ptr<grpc::Channel> channel);

}  // namespace excaview::tools
