#include "tools/progress.h"

#include <unistd.h>

#include <cstdio>

namespace excaview::tools {

ProgressBar::ProgressBar(std::string label)
    : label_(std::move(label)), start_(std::chrono::steady_clock::now()), tty_(isatty(STDERR_FILENO) != 0) {}

void ProgressBar::Update(int done, int total) {
  if (total <= 0) return;
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  const double eta = done > 0 ? elapsed * (total - done) / done : 0.0;
  const int percent = done * 100 / total;
  if (!tty_) {
    const int tenth = done * 10 / total;
    if (tenth == last_tenth_) return;
    last_tenth_ = tenth;
  }
  constexpr int kWidth = 30;
  char bar[kWidth + 1];
  for (int i = 0; i < kWidth; ++i) bar[i] = i < done * kWidth / total ? '#' : '.';
  bar[kWidth] = '\0';
  std::fprintf(stderr, "%s%s [%s] %3d%% %d/%d, %.0f s elapsed, ETA %.0f s%s", tty_ ? "\r" : "", label_.c_str(), bar,
               percent, done, total, elapsed, eta, tty_ ? "   " : "\n");
  std::fflush(stderr);
  drawn_ = true;
}

void ProgressBar::Finish() {
  if (tty_ && drawn_) std::fputc('\n', stderr);
}

}  // namespace excaview::tools
