// A small command-line parser: --name value, --name=value and boolean --flag, with clear
// errors for unknown options and missing or malformed values.
#pragma once

#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "absl/status/statusor.h"

namespace excaview::tools {

class CliArgs {
 public:
  // `with_value`: options that take a value; `flags`: options that do not.
  static absl::StatusOr<CliArgs> Parse(int argc, char** argv, const std::set<std::string>& with_value,
                                       const std::set<std::string>& flags);

  bool Has(const std::string& name) const { return values_.count(name) > 0; }
  std::string Get(const std::string& name, const std::string& fallback = "") const;
  absl::StatusOr<double> GetDouble(const std::string& name, double fallback) const;
  // "a,b,c" -> numbers; exactly `count` of them.
  absl::StatusOr<std::vector<double>> GetDoubles(const std::string& name, size_t count) const;
  // "WxH".
  absl::StatusOr<std::pair<int, int>> GetSize(const std::string& name, int w, int h) const;
  const std::vector<std::string>& positional() const { return positional_; }

 private:
  std::map<std::string, std::string> values_;
  std::vector<std::string> positional_;
};

// Prints a failed status as "PROGRAM: message" and returns the exit code: 0 on success, 2 when
// the input was wrong (options, files, angles), 1 when something failed while working.
int ReportAndExit(const char* program, const absl::Status& status);

}  // namespace excaview::tools
