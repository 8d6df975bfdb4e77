// A progress line for long work on stderr: percentage, count and ETA, redrawn in place on a
// terminal, one line per tenth otherwise (logs, CI).
#pragma once

#include <chrono>
#include <string>

namespace excaview::tools {

class ProgressBar {
 public:
  explicit ProgressBar(std::string label);
  void Update(int done, int total);
  void Finish();

 private:
  std::string label_;
  std::chrono::steady_clock::time_point start_;
  bool tty_;
  int last_tenth_ = -1;
  bool drawn_ = false;
};

}  // namespace excaview::tools
