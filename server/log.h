// Structured logs: one JSON object per line on stderr, so that journald, docker logs or jq
// can filter them by field.
#pragma once

#include <string>
#include <utility>
#include <vector>

namespace excaview::server {

enum class LogLevel { kInfo, kWarning, kError };

// {"ts":"2026-12-13T23:50:30.123Z","level":"info","component":"...","k":"v",...}
void Log(LogLevel level, const std::string& component,
         const std::vector<std::pair<std::string, std::string>>& fields);

// Suppresses info lines (tests).
void SetLogQuiet(bool quiet);

}  // namespace excaview::server
