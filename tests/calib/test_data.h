// Shared helpers for the calib tests: where the copied data lives, a fixed-seed RNG, and a
// scratch directory per test.
#pragma once

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <gtest/gtest.h>

namespace excaview::calib::testing {

inline std::filesystem::path TestData(const std::string& relative) {
  return std::filesystem::path(EXCAVIEW_TEST_DATA_DIR) / relative;
}

inline std::string ReadText(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

// A fresh directory named after the running test, removed at the start of the next run.
inline std::filesystem::path ScratchDir() {
  const ::testing::TestInfo* info = ::testing::UnitTest::GetInstance()->current_test_info();
  const std::filesystem::path dir = std::filesystem::path(::testing::TempDir()) /
                                    "excaview_calib" /
                                    (std::string(info->test_suite_name()) + "." + info->name());
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

// For RecordProperty: small errors in a readable form (std::to_string prints 1e-9 as 0.000000).
inline std::string Measured(double value) {
  std::ostringstream text;
  text.precision(3);
  text << value;
  return text.str();
}

inline std::filesystem::path WriteText(const std::filesystem::path& path, const std::string& text) {
  std::ofstream(path, std::ios::binary) << text;
  return path;
}

}  // namespace excaview::calib::testing
