// RenderGate: at most `slots` callers inside, let in strictly in the order they asked.
#include "server/render_gate.h"

#include <atomic>
#include <chrono>
#include <future>
#include <mutex>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

namespace excaview::server {
namespace {

using namespace std::chrono_literals;

// Spins until `gate` has `n` callers blocked in Enter() (each thread below starts only once
// the one before it waits, so that their tickets are drawn in a known order).
void AwaitWaiting(const RenderGate& gate, int n) {
  const auto give_up = std::chrono::steady_clock::now() + 30s;
  while (gate.waiting() < n) {
    ASSERT_LT(std::chrono::steady_clock::now(), give_up) << "never " << n << " waiting";
    std::this_thread::sleep_for(1ms);
  }
}

TEST(RenderGate, OneSlotLetsCallersInOneAtATimeInTheOrderTheyAsked) {
  RenderGate gate(1);
  RenderGate::Pass first = gate.Enter();
  EXPECT_TRUE(first.held());
  EXPECT_EQ(gate.inside(), 1);

  constexpr int kCallers = 6;
  std::mutex mu;
  std::vector<int> order;
  std::atomic<int> inside_now{0}, most_inside{0};
  std::vector<std::thread> callers;
  for (int i = 0; i < kCallers; ++i) {
    callers.emplace_back([&, i] {
      RenderGate::Pass pass = gate.Enter();
      const int n = ++inside_now;
      int seen = most_inside.load();
      while (n > seen && !most_inside.compare_exchange_weak(seen, n)) {
      }
      {
        std::lock_guard<std::mutex> lock(mu);
        order.push_back(i);
      }
      std::this_thread::sleep_for(2ms);  // long enough for a wrongly admitted caller to overlap
      --inside_now;
    });
    AwaitWaiting(gate, i + 1);
  }
  EXPECT_EQ(gate.waiting(), kCallers);
  {
    std::lock_guard<std::mutex> lock(mu);
    EXPECT_TRUE(order.empty());  // nobody got past the held slot
  }
  first.Leave();
  EXPECT_FALSE(first.held());
  for (std::thread& t : callers) t.join();

  std::vector<int> expected(kCallers);
  for (int i = 0; i < kCallers; ++i) expected[i] = i;
  EXPECT_EQ(order, expected);
  EXPECT_EQ(most_inside.load(), 1);
  EXPECT_EQ(gate.inside(), 0);
  EXPECT_EQ(gate.waiting(), 0);
}

TEST(RenderGate, TwoSlotsLetTwoInAndTheThirdWaitsForOneToLeave) {
  RenderGate gate(2);
  RenderGate::Pass a = gate.Enter();
  // The second gets in at once: in a thread, so that a wrong gate fails instead of hanging.
  auto second = std::async(std::launch::async, [&] { return gate.Enter(); });
  ASSERT_EQ(second.wait_for(30s), std::future_status::ready);
  RenderGate::Pass b = second.get();
  EXPECT_EQ(gate.inside(), 2);

  auto third = std::async(std::launch::async, [&] { return gate.Enter(); });
  AwaitWaiting(gate, 1);
  EXPECT_EQ(third.wait_for(20ms), std::future_status::timeout);  // both slots are taken
  b.Leave();
  ASSERT_EQ(third.wait_for(30s), std::future_status::ready);
  RenderGate::Pass c = third.get();
  EXPECT_TRUE(c.held());
  EXPECT_EQ(gate.inside(), 2);
}

TEST(RenderGate, APassGivesItsSlotBackOnceWhetherLeftMovedOrDropped) {
  RenderGate gate(1);
  {
    RenderGate::Pass p = gate.Enter();
    RenderGate::Pass moved = std::move(p);
    EXPECT_FALSE(p.held());  // NOLINT(bugprone-use-after-move): a moved-from pass holds nothing
    EXPECT_TRUE(moved.held());
    EXPECT_EQ(gate.inside(), 1);
    p.Leave();  // nothing to give back
    EXPECT_EQ(gate.inside(), 1);
    moved.Leave();
    moved.Leave();
    EXPECT_EQ(gate.inside(), 0);
  }
  EXPECT_EQ(gate.inside(), 0);
  {
    RenderGate::Pass p = gate.Enter();
    RenderGate::Pass q;
    q = std::move(p);
    EXPECT_EQ(gate.inside(), 1);
  }  // dropped: the slot comes back
  EXPECT_EQ(gate.inside(), 0);
  RenderGate::Pass again = gate.Enter();  // would block for good if a slot had leaked
  EXPECT_TRUE(again.held());
}

TEST(RenderGate, FewerThanOneSlotMeansOne) {
  RenderGate gate(0);
  EXPECT_EQ(gate.slots(), 1);
  RenderGate::Pass p = gate.Enter();
  EXPECT_EQ(gate.inside(), 1);
}

}  // namespace
}  // namespace excaview::server
