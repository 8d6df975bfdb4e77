#include "tools/view_window.h"

#include <xcb/xcb.h>

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include <grpcpp/grpcpp.h>
#include <opencv2/highgui.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_replace.h"
#include "absl/strings/str_split.h"
#include "excaview/v1/excaview.grpc.pb.h"
#include "tools/view_orbit.h"

namespace excaview::tools {

const char kViewWindowControls[] = R"(Window controls:
  left-drag          orbit the viewpoint around the point looked at on the ground
  right-drag, arrows pan: move that point over the ground
  wheel, + / -       zoom (distance for a pinhole view, metres per pixel for the bird's-eye)
  1 2 3 4 5 6        presets: birdseye, rear, left, right, front-high, operator
  m                  mode: proposed (arm removed) / conventional
  a                  arm: solid / ghost / hidden
  l                  RGB-D depth layers on / off
  r                  back to the view given on the command line
  h                  print these keys
  q, Esc             quit
)";

namespace {

using Clock = std::chrono::steady_clock;

std::int64_t NowUnixUs() {
  return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// Qt aborts the process when it cannot reach the display, so ask the X server first, the way
// Qt's xcb platform will.
absl::Status CheckDisplay() {
  const char* display = std::getenv("DISPLAY");
  if (display == nullptr || *display == '\0') {
    return absl::InvalidArgumentError(
        "no display (DISPLAY is not set), so no window can open: give --snapshot FILE or --record DIR to view "
        "without one");
  }
  xcb_connection_t* connection = xcb_connect(nullptr, nullptr);
  const bool failed = xcb_connection_has_error(connection) != 0;
  xcb_disconnect(connection);
  if (failed) {
    return absl::InvalidArgumentError(absl::StrCat("cannot open display '", display,
                                                   "', so no window can open: give --snapshot FILE or --record DIR to "
                                                   "view without one"));
  }
  return absl::OkStatus();
}

// ============================================================================================
// The connection: reads on one thread, writes on another, latest wins both ways
// ============================================================================================

// A frame decoded on the reading thread, ready to show.
struct ShownFrame {
  cv::Mat bgr;
  v1::Frame meta;  // without the JPEG bytes
  std::int64_t received_unix_us = 0;
};

// A failed stream in a few words for the overlay. Transport errors run to a line of
// addresses; their last clause ("Connection refused") is the part an operator acts on.
std::string Describe(const grpc::Status& status) {
  std::string message = status.error_message();
  if (status.error_code() != grpc::StatusCode::UNAVAILABLE) return message;
  if (const size_t colon = message.rfind(": "); colon != std::string::npos) message = message.substr(colon + 2);
  return absl::StrCat("unavailable (", message, ")");
}

class ViewStream {
 public:
  struct State {
    bool streaming = false;      // a stream is open and has delivered a frame
    std::string problem;         // why there is no stream, "" while connecting or streaming
    std::uint64_t frames = 0;    // frames received since the window opened
  };

  ViewStream(std::shared_ptr<grpc::Channel> channel, v1::ViewRequest first)
      : stub_(v1::OperatorView::NewStub(std::move(channel))), request_(std::move(first)) {
    session_ = std::thread([this] { Session(); });
  }
  ~ViewStream() {
    {
      std::lock_guard lock(mu_);
      stopping_ = true;
      if (context_ != nullptr) context_->TryCancel();
    }
    wake_.notify_all();
    session_.join();
  }

  // Replaces the view; the writer sends the newest one as soon as the stream takes it.
  void Send(const v1::ViewRequest& request) {
    {
      std::lock_guard lock(mu_);
      request_ = request;
      ++generation_;
    }
    wake_.notify_all();
  }

  // The newest frame not taken yet.
  std::optional<ShownFrame> TakeFrame() {
    std::lock_guard lock(mu_);
    std::optional<ShownFrame> f = std::move(newest_);
    newest_.reset();
    return f;
  }

  State state() const {
    std::lock_guard lock(mu_);
    return state_;
  }

 private:
  // One stream after another until the window closes.
  void Session() {
    while (true) {
      grpc::ClientContext context;
      {
        std::lock_guard lock(mu_);
        if (stopping_) return;
        context_ = &context;
      }
      const grpc::Status status = RunStream(&context);
      std::unique_lock lock(mu_);
      context_ = nullptr;
      state_.streaming = false;
      if (stopping_) return;
      const std::uint64_t refused_generation = generation_;
      if (status.error_code() == grpc::StatusCode::INVALID_ARGUMENT) {
        // The same request would be refused again: wait for the operator to change the view.
        state_.problem = absl::StrCat("the daemon refused the view: ", status.error_message());
        wake_.wait(lock, [&] { return stopping_ || generation_ != refused_generation; });
      } else {
        state_.problem = status.ok() ? "the daemon ended the stream" : Describe(status);
        wake_.wait_for(lock, std::chrono::seconds(1), [&] { return stopping_; });
      }
    }
  }

  grpc::Status RunStream(grpc::ClientContext* context) {
    auto stream = stub_->StreamView(context);
    bool reading_done = false;
    // gRPC allows one Read and one Write in flight at a time, from different threads: the
    // writer may block on flow control without holding up frames.
    std::thread writer([&] {
      std::uint64_t sent = 0;
      std::unique_lock lock(mu_);
      while (true) {
        wake_.wait(lock, [&] { return stopping_ || reading_done || generation_ != sent; });
        if (stopping_ || reading_done) return;
        const v1::ViewRequest request = request_;
        sent = generation_;
        lock.unlock();
        const bool ok = stream->Write(request);
        lock.lock();
        if (!ok) return;
      }
    });
    v1::Frame frame;
    while (stream->Read(&frame)) {
      ShownFrame shown;
      shown.received_unix_us = NowUnixUs();
      const std::string& jpeg = frame.jpeg();
      shown.bgr = cv::imdecode(cv::Mat(1, static_cast<int>(jpeg.size()), CV_8U, const_cast<char*>(jpeg.data())),
                               cv::IMREAD_COLOR);
      frame.clear_jpeg();
      shown.meta = std::move(frame);
      std::lock_guard lock(mu_);
      ++state_.frames;
      if (shown.bgr.empty()) {
        state_.problem = "a frame's JPEG did not decode";
        continue;
      }
      state_.streaming = true;
      state_.problem.clear();
      newest_ = std::move(shown);
    }
    {
      std::lock_guard lock(mu_);
      reading_done = true;
    }
    wake_.notify_all();
    writer.join();
    return stream->Finish();
  }

  std::unique_ptr<v1::OperatorView::Stub> stub_;
  mutable std::mutex mu_;
  std::condition_variable wake_;
  v1::ViewRequest request_;
  std::uint64_t generation_ = 1;  // the first request is due as soon as a stream opens
  bool stopping_ = false;
  grpc::ClientContext* context_ = nullptr;  // the open stream's, so that closing cancels it
  std::optional<ShownFrame> newest_;
  State state_;
  std::thread session_;
};

// ============================================================================================
// The window
// ============================================================================================

constexpr double kKeyPanPx = 40.0;  // an arrow key pans like a drag of this many pixels
constexpr auto kOverlayRefresh = std::chrono::milliseconds(250);

// Key codes of cv::waitKeyEx: X keysyms for keys without a character, on Qt and GTK alike.
constexpr int kKeyEsc = 27;
constexpr int kKeyLeft = 0xff51, kKeyUp = 0xff52, kKeyRight = 0xff53, kKeyDown = 0xff54;

// VIEW_PRESET_FRONT_HIGH -> "front-high", the spelling of --view.
std::string PresetLabel(v1::ViewPreset preset) {
  constexpr absl::string_view kPrefix = "VIEW_PRESET_";
  const std::string& name = v1::ViewPreset_Name(preset == v1::VIEW_PRESET_UNSPECIFIED ? v1::VIEW_PRESET_BIRDSEYE : preset);
  return absl::StrReplaceAll(absl::AsciiStrToLower(name.substr(kPrefix.size())), {{"_", "-"}});
}

std::string ViewLabel(const v1::ViewRequest& r, bool orbiting) {
  if (orbiting) return "orbit";
  if (r.has_pose()) return "pose";
  return PresetLabel(r.preset());
}

BodyPose FromProto(const v1::ViewPose& p) {
  return {p.x_m(), p.y_m(), p.z_m(), p.roll_rad(), p.pitch_rad(), p.yaw_rad()};
}

// The size the daemon will send, for the canvas shown before the first frame.
cv::Size RequestedSize(const v1::ViewRequest& r) {
  int w = r.width(), h = r.height();
  if (w <= 0 && h <= 0) return {1280, 720};
  if (w <= 0) w = static_cast<int>(h * 16.0 / 9.0 + 0.5);
  if (h <= 0) h = static_cast<int>(w * 9.0 / 16.0 + 0.5);
  return {w, h};
}

class ViewWindow {
 public:
  ViewWindow(std::string title, std::string server, const v1::ViewRequest& initial,
             std::shared_ptr<grpc::Channel> channel)
      : title_(std::move(title)), server_(std::move(server)), initial_(initial), request_(initial),
        stream_(std::move(channel), initial) {
    next_request_id_ = initial.request_id() + 1;
  }

  void Run() {
    cv::setMouseCallback(title_, &ViewWindow::OnMouseEvent, this);
    std::optional<ShownFrame> frame;
    Clock::time_point last_draw{}, fps_mark = Clock::now();
    std::uint64_t fps_frames = 0;
    bool dirty = true;
    while (!quit_) {
      if (auto f = stream_.TakeFrame()) {
        frame = std::move(f);
        dirty = true;
      }
      const ViewStream::State state = stream_.state();
      const Clock::time_point now = Clock::now();
      if (now - fps_mark >= std::chrono::seconds(1)) {
        fps_ = (state.frames - fps_frames) / std::chrono::duration<double>(now - fps_mark).count();
        fps_frames = state.frames;
        fps_mark = now;
      }
      ApplySteering(frame ? &frame->meta : nullptr);
      if (dirty || now - last_draw >= kOverlayRefresh) {
        cv::imshow(title_, Compose(frame ? &*frame : nullptr, state));
        last_draw = now;
        dirty = false;
      }
      const int key = cv::waitKeyEx(10);
      if (key != -1) OnKey(key, frame ? &frame->meta : nullptr);
      // The window manager's close button.
      if (cv::getWindowProperty(title_, cv::WND_PROP_VISIBLE) < 1.0) quit_ = true;
    }
  }

 private:
  // ---- input ----

  static void OnMouseEvent(int event, int x, int y, int flags, void* self) {
    static_cast<ViewWindow*>(self)->OnMouse(event, x, y, flags);
  }

  // Only records what the mouse did; ApplySteering turns it into at most one request per
  // loop turn, however many events the turn brought.
  void OnMouse(int event, int x, int y, int flags) {
    switch (event) {
      case cv::EVENT_LBUTTONDOWN: drag_ = Drag::kOrbit; break;
      case cv::EVENT_RBUTTONDOWN: drag_ = Drag::kPan; break;
      case cv::EVENT_LBUTTONUP:
      case cv::EVENT_RBUTTONUP: drag_ = Drag::kNone; break;
      case cv::EVENT_MOUSEMOVE:
        if (drag_ == Drag::kOrbit) {
          orbit_dx_ += x - mouse_x_;
          orbit_dy_ += y - mouse_y_;
        } else if (drag_ == Drag::kPan) {
          pan_dx_ += x - mouse_x_;
          pan_dy_ += y - mouse_y_;
        }
        break;
      case cv::EVENT_MOUSEWHEEL: zoom_steps_ += cv::getMouseWheelDelta(flags) / 120.0; break;
      default: break;
    }
    mouse_x_ = x;
    mouse_y_ = y;
  }

  void ApplySteering(const v1::Frame* shown) {
    if (orbit_dx_ == 0 && orbit_dy_ == 0 && pan_dx_ == 0 && pan_dy_ == 0 && zoom_steps_ == 0) return;
    if (Orbit* o = StartOrbit(shown)) {
      RotateOrbit(o, orbit_dx_, orbit_dy_);
      PanOrbit(o, pan_dx_, pan_dy_, RequestedSize(request_).width);
      ZoomOrbit(o, zoom_steps_);
      SendOrbit();
    }
    orbit_dx_ = orbit_dy_ = pan_dx_ = pan_dy_ = 0;
    zoom_steps_ = 0;
  }

  void OnKey(int key, const v1::Frame* shown) {
    static constexpr v1::ViewPreset kPresets[] = {v1::VIEW_PRESET_BIRDSEYE, v1::VIEW_PRESET_REAR,
                                                  v1::VIEW_PRESET_LEFT,     v1::VIEW_PRESET_RIGHT,
                                                  v1::VIEW_PRESET_FRONT_HIGH, v1::VIEW_PRESET_OPERATOR};
    if (key >= '1' && key <= '6') {
      orbit_.reset();
      request_.clear_pose();
      request_.clear_pose_frame();
      request_.clear_projection();
      request_.clear_horizontal_fov_deg();
      request_.clear_metres_per_pixel();
      request_.set_preset(kPresets[key - '1']);
      SendRequest();
      return;
    }
    switch (key) {
      case 'q':
      case kKeyEsc: quit_ = true; return;
      case 'h':
        std::fputs(kViewWindowControls, stdout);
        std::fflush(stdout);
        return;
      case 'r':
        orbit_.reset();
        request_ = initial_;
        SendRequest();
        return;
      case 'm':
        request_.set_mode(request_.mode() == v1::RENDER_MODE_CONVENTIONAL ? v1::RENDER_MODE_PROPOSED
                                                                           : v1::RENDER_MODE_CONVENTIONAL);
        SendRequest();
        return;
      case 'a':
        request_.set_arm(request_.arm() == v1::ARM_STYLE_GHOST    ? v1::ARM_STYLE_HIDDEN
                         : request_.arm() == v1::ARM_STYLE_HIDDEN ? v1::ARM_STYLE_SOLID
                                                                  : v1::ARM_STYLE_GHOST);
        SendRequest();
        return;
      case 'l':
        if (DepthLayersOn()) {
          v1::DepthLayers* layers = request_.mutable_depth_layers();
          layers->set_surface(v1::TOGGLE_OFF);
          layers->set_wireframe(v1::TOGGLE_OFF);
          layers->set_points(v1::TOGGLE_OFF);
        } else {
          request_.clear_depth_layers();  // each layer back to its default
        }
        SendRequest();
        return;
      case '+':
      case '=': zoom_steps_ += 1; break;
      case '-':
      case '_': zoom_steps_ -= 1; break;
      // An arrow shows what lies that way: the ground moves the other way, as under a drag.
      case kKeyLeft: pan_dx_ += kKeyPanPx; break;
      case kKeyRight: pan_dx_ -= kKeyPanPx; break;
      case kKeyUp: pan_dy_ += kKeyPanPx; break;
      case kKeyDown: pan_dy_ -= kKeyPanPx; break;
      default: return;
    }
    ApplySteering(shown);
  }

  // The orbit being steered; the first steering starts it from the pose of the frame on
  // screen, so the view does not jump. Null until a frame of the current request is shown
  // (its pose is the one the operator sees).
  Orbit* StartOrbit(const v1::Frame* shown) {
    if (orbit_) return &*orbit_;
    if (shown == nullptr || shown->request_id() != request_.request_id()) return nullptr;
    const v1::ViewGeometry& g = shown->view();
    const bool ortho = g.projection() == v1::PROJECTION_ORTHOGRAPHIC;
    orbit_ = OrbitFromPose(FromProto(g.pose_in_upper()), ortho ? OrbitProjection::kOrthographic : OrbitProjection::kPinhole,
                           g.horizontal_fov_deg(), g.metres_per_pixel());
    return &*orbit_;
  }

  // Orbits live in the upper frame, as the presets do: they turn with the cab.
  void SendOrbit() {
    const BodyPose p = PoseFromOrbit(*orbit_);
    v1::ViewPose* pose = request_.mutable_pose();
    pose->set_x_m(p.x_m);
    pose->set_y_m(p.y_m);
    pose->set_z_m(p.z_m);
    pose->set_roll_rad(p.roll_rad);
    pose->set_pitch_rad(p.pitch_rad);
    pose->set_yaw_rad(p.yaw_rad);
    request_.set_pose_frame(v1::POSE_FRAME_UPPER);
    if (orbit_->projection == OrbitProjection::kOrthographic) {
      request_.set_projection(v1::PROJECTION_ORTHOGRAPHIC);
      request_.set_metres_per_pixel(orbit_->metres_per_pixel);
      request_.clear_horizontal_fov_deg();
    } else {
      request_.set_projection(v1::PROJECTION_PINHOLE);
      request_.set_horizontal_fov_deg(orbit_->horizontal_fov_deg);
      request_.clear_metres_per_pixel();
    }
    SendRequest();
  }

  void SendRequest() {
    request_.set_request_id(next_request_id_++);
    stream_.Send(request_);
  }

  bool DepthLayersOn() const {
    return !request_.has_depth_layers() || request_.depth_layers().surface() != v1::TOGGLE_OFF ||
           request_.depth_layers().wireframe() != v1::TOGGLE_OFF;
  }

  // ---- drawing ----

  cv::Mat Compose(const ShownFrame* frame, const ViewStream::State& state) const {
    cv::Mat canvas;
    if (frame != nullptr) {
      canvas = frame->bgr.clone();
    } else {
      canvas = cv::Mat(RequestedSize(request_), CV_8UC3, cv::Scalar(0, 0, 0));
    }
    std::vector<std::pair<std::string, cv::Scalar>> lines;
    const cv::Scalar white(255, 255, 255), amber(0, 190, 255);
    if (frame != nullptr) {
      const double latency_ms = (frame->received_unix_us - frame->meta.capture_unix_us()) / 1000.0;
      lines.emplace_back(absl::StrFormat("%.1f fps   latency %.0f ms", state.streaming ? fps_ : 0.0, latency_ms), white);
    }
    const char* arm = request_.arm() == v1::ARM_STYLE_GHOST ? "ghost" : request_.arm() == v1::ARM_STYLE_HIDDEN ? "hidden" : "solid";
    lines.emplace_back(absl::StrFormat("%s | %s | arm %s | depth %s | h: keys", ViewLabel(request_, orbit_.has_value()),
                                       request_.mode() == v1::RENDER_MODE_CONVENTIONAL ? "conventional" : "proposed", arm,
                                       DepthLayersOn() ? "on" : "off"),
                       white);
    if (!state.streaming) {
      lines.emplace_back(state.problem.empty() ? absl::StrCat("connecting to ", server_, " ...")
                                               : absl::StrCat(server_, ": ", state.problem, " - retrying"),
                         amber);
    }
    DrawLines(canvas, lines);
    if (frame != nullptr && !state.streaming) {
      DrawTag(canvas, "DISCONNECTED", cv::Scalar(0, 0, 200));
    } else if (frame != nullptr && frame->meta.stale()) {
      DrawTag(canvas, "STALE", cv::Scalar(0, 0, 220));
    }
    return canvas;
  }

  // Text on a darkened band in the top-left corner, legible on any picture; lines wider than
  // the picture wrap at spaces.
  static void DrawLines(cv::Mat& canvas, const std::vector<std::pair<std::string, cv::Scalar>>& lines) {
    constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
    constexpr double kScale = 0.5;
    constexpr int kLineH = 20, kPad = 6;
    const auto text_width = [](const std::string& text) {
      int baseline = 0;
      return cv::getTextSize(text, kFont, kScale, 1, &baseline).width;
    };
    std::vector<std::pair<std::string, cv::Scalar>> wrapped;
    int width = 0;
    for (const auto& [text, colour] : lines) {
      std::string line;
      for (const absl::string_view word : absl::StrSplit(text, ' ')) {
        std::string longer = line.empty() ? std::string(word) : absl::StrCat(line, " ", word);
        if (!line.empty() && text_width(longer) > canvas.cols - 2 * kPad) {
          wrapped.emplace_back(line, colour);
          longer = std::string(word);
        }
        line = std::move(longer);
      }
      wrapped.emplace_back(line, colour);
    }
    for (const auto& line : wrapped) width = std::max(width, text_width(line.first));
    const cv::Rect band = cv::Rect(0, 0, width + 2 * kPad, static_cast<int>(wrapped.size()) * kLineH + kPad) &
                          cv::Rect(0, 0, canvas.cols, canvas.rows);
    cv::Mat darkened = canvas(band);
    darkened *= 0.35;
    int y = kPad + 13;
    for (const auto& [text, colour] : wrapped) {
      cv::putText(canvas, text, {kPad, y}, kFont, kScale, colour, 1, cv::LINE_AA);
      y += kLineH;
    }
  }

  // A filled label in the top-right corner.
  static void DrawTag(cv::Mat& canvas, const std::string& text, const cv::Scalar& fill) {
    constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
    constexpr double kScale = 0.8;
    constexpr int kPad = 8;
    int baseline = 0;
    const cv::Size size = cv::getTextSize(text, kFont, kScale, 2, &baseline);
    const cv::Rect box(canvas.cols - size.width - 2 * kPad, 0, size.width + 2 * kPad, size.height + 2 * kPad);
    cv::rectangle(canvas, box & cv::Rect(0, 0, canvas.cols, canvas.rows), fill, cv::FILLED);
    cv::putText(canvas, text, {box.x + kPad, box.y + kPad + size.height}, kFont, kScale, cv::Scalar(255, 255, 255), 2,
                cv::LINE_AA);
  }

  enum class Drag { kNone, kOrbit, kPan };

  const std::string title_, server_;
  const v1::ViewRequest initial_;
  v1::ViewRequest request_;
  std::uint64_t next_request_id_ = 1;
  std::optional<Orbit> orbit_;  // set while the view is steered by mouse or arrows
  ViewStream stream_;
  bool quit_ = false;
  double fps_ = 0.0;
  Drag drag_ = Drag::kNone;
  int mouse_x_ = 0, mouse_y_ = 0;
  double orbit_dx_ = 0, orbit_dy_ = 0, pan_dx_ = 0, pan_dy_ = 0, zoom_steps_ = 0;
};

}  // namespace

absl::Status RunViewWindow(const std::string& server, const v1::ViewRequest& initial,
                           std::shared_ptr<grpc::Channel> channel) {
  if (auto s = CheckDisplay(); !s.ok()) return s;
  const std::string title = absl::StrCat("excaview-view ", server);
  // GUI_NORMAL: no toolbar or status bar, the window is the picture. An OpenGL view, because
  // Qt's plain view magnifies the picture itself on every wheel turn; builds without OpenGL
  // fall back to it.
  const int flags = cv::WINDOW_AUTOSIZE | cv::WINDOW_KEEPRATIO | cv::WINDOW_GUI_NORMAL;
  try {
    cv::namedWindow(title, flags | cv::WINDOW_OPENGL);
  } catch (const cv::Exception&) {
    std::fputs("excaview-view: no OpenGL window, the mouse wheel also magnifies the picture: zoom with + and -\n", stderr);
    cv::namedWindow(title, flags);
  }
  {
    ViewWindow window(title, server, initial, std::move(channel));
    window.Run();
  }
  cv::destroyAllWindows();
  return absl::OkStatus();
}

}  // namespace excaview::tools
