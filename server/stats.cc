#include "server/stats.h"

#include <algorithm>
#include <cmath>
#include <vector>

namespace excaview::server {

void TimingWindow::Expire(Clock::time_point now) const {
  while (!samples_.empty() && now - samples_.front().first > window_) samples_.pop_front();
}

void TimingWindow::Add(double ms) {
  const auto now = Clock::now();
  std::lock_guard<std::mutex> lock(mu_);
  samples_.emplace_back(now, ms);
  if (samples_.size() > max_samples_) samples_.pop_front();
  Expire(now);
}

TimingStats TimingWindow::Summary() const {
  std::vector<double> v;
  {
    std::lock_guard<std::mutex> lock(mu_);
    Expire(Clock::now());
    v.reserve(samples_.size());
    for (const auto& s : samples_) v.push_back(s.second);
  }
  TimingStats out;
  if (v.empty()) return out;
  std::sort(v.begin(), v.end());
  out.count = v.size();
  double sum = 0;
  for (double x : v) sum += x;
  out.mean_ms = sum / v.size();
  // Nearest-rank percentiles: an actual sample, never an interpolation between two.
  auto rank = [&](double p) { return v[std::min(v.size() - 1, static_cast<size_t>(std::ceil(p * v.size())) - 1)]; };
  out.p50_ms = rank(0.50);
  out.p99_ms = rank(0.99);
  out.max_ms = v.back();
  return out;
}

double TimingWindow::Rate() const {
  std::lock_guard<std::mutex> lock(mu_);
  Expire(Clock::now());
  if (samples_.size() < 2) return 0.0;
  // Intervals between the first and the last sample in the window.
  const double span = std::chrono::duration<double>(samples_.back().first - samples_.front().first).count();
  return span > 0.0 ? static_cast<double>(samples_.size() - 1) / span : 0.0;
}

}  // namespace excaview::server
