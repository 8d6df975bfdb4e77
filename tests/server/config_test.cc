// The daemon's YAML configuration read into DaemonOptions: every key, paths relative to the
// file's folder, and the defaults of docs/SERVER.md for keys left out.
#include "server/config.h"

#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>

namespace excaview::server {
namespace {

namespace fs = std::filesystem;

// A fresh folder per test, named after it.
fs::path TestDir() {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  const fs::path dir = fs::path(::testing::TempDir()) / (std::string("config_test_") + info->name());
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

fs::path WriteFile(const fs::path& path, const std::string& text) {
  fs::create_directories(path.parent_path());
  std::ofstream(path) << text;
  return path;
}

// docs/SERVER.md, "Configuration", with the values written out rather than taken from the
// code's own defaults: a changed default must change this test too.
void ExpectDocumentedDefaults(const DaemonOptions& o, bool limits_too) {
  EXPECT_EQ(o.stale_after_s, 0.25);
  EXPECT_EQ(o.decode_scale, 1);
  EXPECT_EQ(o.dome_sampling, scene::DomeSampling::kTexture);
  EXPECT_TRUE(o.frame_pacing);
  EXPECT_EQ(o.renders_at_once, 1);
  if (!limits_too) return;
  EXPECT_EQ(o.max_viewers, 16);
  EXPECT_EQ(o.view_limits.max_width, 4096);
  EXPECT_EQ(o.view_limits.max_height, 4096);
  EXPECT_EQ(o.view_limits.max_fps, 0.0);
  EXPECT_EQ(o.max_message_bytes, 64ll << 20);
  EXPECT_EQ(o.max_image_bytes, 16ll << 20);
}

TEST(DaemonConfig, EveryKeyIsReadAndPathsAreRelativeToTheFile) {
  const fs::path dir = TestDir();
  const fs::path config = WriteFile(dir / "etc" / "daemon.yaml",
                                    "listen: 0.0.0.0:6001\n"
                                    "rig: ../rigs/machine.yaml\n"
                                    "record: sessions/today.exvrec\n"
                                    "stale_after_s: 0.5\n"
                                    "decode_scale: 2\n"
                                    "dome_sampling: cameras\n"
                                    "frame_pacing: false\n"
                                    "renders_at_once: 3\n"
                                    "limits:\n"
                                    "  max_viewers: 3\n"
                                    "  max_width: 1920\n"
                                    "  max_height: 1080\n"
                                    "  max_fps: 12.5\n"
                                    "  max_message_mb: 32\n"
                                    "  max_image_mb: 2.5\n");
  auto o = ReadDaemonConfig(config);
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->listen, "0.0.0.0:6001");
  // Resolved against etc/, not against the working directory.
  EXPECT_EQ(o->rig_path, dir / "etc" / "../rigs/machine.yaml");
  EXPECT_EQ(fs::weakly_canonical(o->rig_path), fs::weakly_canonical(dir / "rigs" / "machine.yaml"));
  EXPECT_EQ(o->record_path, dir / "etc" / "sessions" / "today.exvrec");
  EXPECT_EQ(o->stale_after_s, 0.5);
  EXPECT_EQ(o->decode_scale, 2);
  EXPECT_EQ(o->dome_sampling, scene::DomeSampling::kCameras);
  EXPECT_FALSE(o->frame_pacing);
  EXPECT_EQ(o->renders_at_once, 3);
  EXPECT_EQ(o->max_viewers, 3);
  EXPECT_EQ(o->view_limits.max_width, 1920);
  EXPECT_EQ(o->view_limits.max_height, 1080);
  EXPECT_EQ(o->view_limits.max_fps, 12.5);
  EXPECT_EQ(o->max_message_bytes, 32ll << 20);
  EXPECT_EQ(o->max_image_bytes, 5ll << 19);  // 2.5 MiB
}

TEST(DaemonConfig, AbsolutePathsAreKept) {
  const fs::path dir = TestDir();
  const fs::path rig = dir / "elsewhere" / "rig.yaml";
  const fs::path record = dir / "recordings" / "a.exvrec";
  const fs::path config =
      WriteFile(dir / "etc" / "daemon.yaml", "rig: " + rig.string() + "\nrecord: " + record.string() + "\n");
  auto o = ReadDaemonConfig(config);
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->rig_path, rig);
  EXPECT_EQ(o->record_path, record);
}

TEST(DaemonConfig, OmittedKeysTakeTheDocumentedDefaults) {
  const fs::path dir = TestDir();
  // Only the address: everything else as documented, no rig and no recording.
  auto o = ReadDaemonConfig(WriteFile(dir / "listen_only.yaml", "listen: 127.0.0.1:7000\n"));
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->listen, "127.0.0.1:7000");
  EXPECT_TRUE(o->rig_path.empty());
  EXPECT_TRUE(o->record_path.empty());
  ExpectDocumentedDefaults(*o, /*limits_too=*/true);

  // An empty file is a valid config of defaults.
  o = ReadDaemonConfig(WriteFile(dir / "empty.yaml", ""));
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->listen, "127.0.0.1:50051");
  EXPECT_TRUE(o->record_path.empty());
  ExpectDocumentedDefaults(*o, /*limits_too=*/true);

  // One limit given: the other limits keep theirs.
  o = ReadDaemonConfig(WriteFile(dir / "one_limit.yaml", "limits:\n  max_fps: 20\n"));
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->view_limits.max_fps, 20.0);
  EXPECT_EQ(o->max_viewers, 16);
  EXPECT_EQ(o->view_limits.max_width, 4096);
  EXPECT_EQ(o->view_limits.max_height, 4096);
  EXPECT_EQ(o->max_message_bytes, 64ll << 20);
  EXPECT_EQ(o->max_image_bytes, 16ll << 20);
  ExpectDocumentedDefaults(*o, /*limits_too=*/false);
}

TEST(DaemonConfig, RendersAtOnceOutsideItsRangeIsAnErrorNamingTheLine) {
  const fs::path dir = TestDir();
  for (const char* bad : {"0", "-2", "65", "two"}) {
    const fs::path config = WriteFile(dir / "gate.yaml", std::string("listen: 127.0.0.1:7000\nrenders_at_once: ") + bad + "\n");
    auto o = ReadDaemonConfig(config);
    ASSERT_FALSE(o.ok()) << bad;
    EXPECT_EQ(o.status().code(), absl::StatusCode::kInvalidArgument) << bad;
    const std::string message(o.status().message());
    EXPECT_NE(message.find("gate.yaml:2"), std::string::npos) << message;
    EXPECT_NE(message.find("renders_at_once"), std::string::npos) << message;
  }
  auto o = ReadDaemonConfig(WriteFile(dir / "gate.yaml", "renders_at_once: 64\n"));
  ASSERT_TRUE(o.ok()) << o.status();
  EXPECT_EQ(o->renders_at_once, 64);
}

}  // namespace
}  // namespace excaview::server
