#include "tools/cli_args.h"

#include <cstdio>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"

namespace excaview::tools {

absl::StatusOr<CliArgs> CliArgs::Parse(int argc, char** argv, const std::set<std::string>& with_value,
                                       const std::set<std::string>& flags) {
  CliArgs args;
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
    if (arg.rfind("--", 0) != 0 && !(arg.size() == 2 && arg[0] == '-')) {
      args.positional_.push_back(arg);
      continue;
    }
    std::string name = arg.substr(arg[1] == '-' ? 2 : 1);
    std::string value;
    bool has_inline = false;
    if (const size_t eq = name.find('='); eq != std::string::npos) {
      value = name.substr(eq + 1);
      name = name.substr(0, eq);
      has_inline = true;
    }
    if (flags.count(name)) {
      if (has_inline) return absl::InvalidArgumentError(absl::StrCat("option --", name, " takes no value"));
      args.values_[name] = "1";
    } else if (with_value.count(name)) {
      if (!has_inline) {
        if (i + 1 >= argc) return absl::InvalidArgumentError(absl::StrCat("option --", name, " needs a value"));
        value = argv[++i];
      }
      args.values_[name] = value;
    } else {
      return absl::InvalidArgumentError(absl::StrCat("unknown option '", arg, "' (see --help)"));
    }
  }
  return args;
}

std::string CliArgs::Get(const std::string& name, const std::string& fallback) const {
  auto it = values_.find(name);
  return it == values_.end() ? fallback : it->second;
}

absl::StatusOr<double> CliArgs::GetDouble(const std::string& name, double fallback) const {
  if (!Has(name)) return fallback;
  double v = 0.0;
  if (!absl::SimpleAtod(Get(name), &v)) {
    return absl::InvalidArgumentError(absl::StrCat("--", name, ": '", Get(name), "' is not a number"));
  }
  return v;
}

absl::StatusOr<std::vector<double>> CliArgs::GetDoubles(const std::string& name, size_t count) const {
  std::vector<double> out;
  for (const std::string& part : std::vector<std::string>(absl::StrSplit(Get(name), ','))) {
    double v = 0.0;
    if (!absl::SimpleAtod(part, &v)) {
      return absl::InvalidArgumentError(absl::StrCat("--", name, ": '", part, "' is not a number"));
    }
    out.push_back(v);
  }
  if (out.size() != count) {
    return absl::InvalidArgumentError(absl::StrCat("--", name, " needs ", count, " comma-separated numbers, got ", out.size()));
  }
  return out;
}

absl::StatusOr<std::pair<int, int>> CliArgs::GetSize(const std::string& name, int w, int h) const {
  if (!Has(name)) return std::make_pair(w, h);
  const std::vector<std::string> parts = absl::StrSplit(Get(name), 'x');
  int width = 0, height = 0;
  if (parts.size() != 2 || !absl::SimpleAtoi(parts[0], &width) || !absl::SimpleAtoi(parts[1], &height)) {
    return absl::InvalidArgumentError(absl::StrCat("--", name, ": expected WxH such as 1280x720, got '", Get(name), "'"));
  }
  return std::make_pair(width, height);
}

int ReportAndExit(const char* program, const absl::Status& status) {
  if (status.ok()) return 0;
  std::fprintf(stderr, "%s: %s\n", program, std::string(status.message()).c_str());
  const absl::StatusCode code = status.code();
  return code == absl::StatusCode::kInvalidArgument || code == absl::StatusCode::kOutOfRange ||
                 code == absl::StatusCode::kNotFound
             ? 2
             : 1;
}

}  // namespace excaview::tools
