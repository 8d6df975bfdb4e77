// A scratch folder with one 256 x 256 OCamCalib camera (cams/a.txt) for tests that write rig
// files next to it and read them back.
#pragma once

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>

#include "calib/calib_io.h"

namespace excaview::scene {

class RigFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() / ("excaview_rig_test_" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir_ / "cams");
    ASSERT_TRUE(calib::WriteOCamCalib(calib::MakeEquidistantOCam(256, 256, 185.0, 125.0), dir_ / "cams/a.txt").ok());
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  std::filesystem::path Write(const std::string& name, const std::string& text) {
    std::ofstream(dir_ / name) << text;
    return dir_ / name;
  }

  std::filesystem::path dir_;
};

}  // namespace excaview::scene
