#include "server/render_gate.h"

namespace excaview::server {

RenderGate::Pass& RenderGate::Pass::operator=(Pass&& other) noexcept {
  if (this != &other) {
    Leave();
    gate_ = other.gate_;
    other.gate_ = nullptr;
  }
  return *this;
}

void RenderGate::Pass::Leave() {
  if (gate_ == nullptr) return;
  gate_->Release();
  gate_ = nullptr;
}

RenderGate::Pass RenderGate::Enter() {
  std::unique_lock<std::mutex> lock(mu_);
  const std::uint64_t ticket = next_ticket_++;
  // Only the oldest ticket may take a free slot: a later caller never overtakes one that waits.
  cv_.wait(lock, [&] { return ticket == admitted_ && inside_ < slots_; });
  ++admitted_;
  ++inside_;
  // The next ticket may find a slot free too (slots_ > 1).
  cv_.notify_all();
  return Pass(this);
}

void RenderGate::Release() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    --inside_;
  }
  cv_.notify_all();
}

int RenderGate::inside() const {
  std::lock_guard<std::mutex> lock(mu_);
  return inside_;
}

int RenderGate::waiting() const {
  std::lock_guard<std::mutex> lock(mu_);
  return static_cast<int>(next_ticket_ - admitted_);
}

}  // namespace excaview::server
