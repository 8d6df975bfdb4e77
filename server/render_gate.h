// How many viewers' renders run at once, and in which order the others start.
//
// A render spreads over every core (TBB). With more viewers than cores, renders that run
// side by side only take turns on the same cores: each one then takes as long as all of them
// together, and the state it shows was picked when it began, so a frame is as old as all the
// renders in flight. The gate lets `slots` renders in at a time, in the order they asked: a
// render that waited then starts from the state newest when it gets in (the daemon picks it
// again), and its frame is as old as one render. Eight moving viewers on two cores: the
// newest capture shown after 64 - 70 ms at the median instead of 160 - 164 ms, at the same
// mean frame rate (docs/PERFORMANCE.md). Thread-safe.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <mutex>

namespace excaview::server {

class RenderGate {
 public:
  // At least one slot.
  explicit RenderGate(int slots) : slots_(slots < 1 ? 1 : slots) {}
  RenderGate(const RenderGate&) = delete;
  RenderGate& operator=(const RenderGate&) = delete;

  // A slot held until Leave() or the end of its scope, whichever comes first.
  class Pass {
   public:
    Pass() = default;
    Pass(Pass&& other) noexcept : gate_(other.gate_) { other.gate_ = nullptr; }
    Pass& operator=(Pass&& other) noexcept;
    Pass(const Pass&) = delete;
    Pass& operator=(const Pass&) = delete;
    ~Pass() { Leave(); }
    void Leave();
    bool held() const { return gate_ != nullptr; }

   private:
    friend class RenderGate;
    explicit Pass(RenderGate* gate) : gate_(gate) {}
    RenderGate* gate_ = nullptr;
  };

  // Blocks until a slot is free and every caller that asked earlier has had one.
  Pass Enter();

  int slots() const { return slots_; }
  // Callers inside, and callers blocked in Enter().
  int inside() const;
  int waiting() const;

 private:
  void Release();

  const int slots_;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::uint64_t next_ticket_ = 0;  // the ticket the next caller of Enter draws
  std::uint64_t admitted_ = 0;     // tickets let in so far (they are let in in order)
  int inside_ = 0;
};

}  // namespace excaview::server
