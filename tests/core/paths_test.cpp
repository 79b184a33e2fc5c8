// The path-role checks every command runs before any work (core/paths.h).
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "core/error.h"
#include "core/paths.h"

namespace {

namespace fs = std::filesystem;
using liftkit::core::check_path_uses;
using liftkit::core::PathRole;
using liftkit::core::PathUse;

class PathUses : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("liftkit-paths-" + std::to_string(::getpid()));
    fs::create_directories(dir_);
    std::ofstream(p("in.pt")) << "checkpoint";
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string p(const std::string& name) const { return (dir_ / name).string(); }

  // The message of the UsageError check_path_uses throws, or "" when it accepts.
  static std::string refusal(const std::vector<PathUse>& uses) {
    try {
      check_path_uses(uses);
    } catch (const liftkit::UsageError& e) {
      return e.what();
    }
    return "";
  }
  fs::path dir_;
};

TEST_F(PathUses, AcceptsDistinctInputsAndOutputs) {
  EXPECT_EQ(refusal({{"--checkpoint", p("in.pt"), PathRole::InputFile},
                     {"--out", p("new.onnx"), PathRole::OutputFile},
                     {"--view", p("new.html"), PathRole::OutputFile},
                     {"--repo", p("repo"), PathRole::OutputDir}}),
            "");
}

TEST_F(PathUses, RefusesAnOutputThatIsAnInputUnderAnySpelling) {
  const std::string in = p("in.pt");
  const std::string dotted = (dir_ / "." / "sub" / ".." / "in.pt").string();
  fs::create_directories(dir_ / "sub");
  fs::create_hard_link(in, p("hard.pt"));
  for (const std::string& out : {in, dotted, p("hard.pt")}) {
    const std::string why =
        refusal({{"--checkpoint", in, PathRole::InputFile}, {"--out", out, PathRole::OutputFile}});
    EXPECT_NE(why.find("--out '" + out + "' is the same file as --checkpoint"), std::string::npos) << why;
  }
}

TEST_F(PathUses, AnOutputLinkToAnInputIsFineSinceTheWriteReplacesTheLink) {
  fs::create_symlink(p("in.pt"), p("link.onnx"));
  EXPECT_EQ(refusal({{"--checkpoint", p("in.pt"), PathRole::InputFile},
                     {"--out", p("link.onnx"), PathRole::OutputFile}}),
            "");
  // ... but an input read through a link is the file it names.
  const std::string why = refusal({{"--checkpoint", p("link.onnx"), PathRole::InputFile},
                                   {"--out", p("in.pt"), PathRole::OutputFile}});
  EXPECT_NE(why.find("is the same file as --checkpoint"), std::string::npos) << why;
}

TEST_F(PathUses, RefusesTwoOutputsOfOneName) {
  const std::string why = refusal({{"--out", p("a.bvh"), PathRole::OutputFile},
                                   {"--view", (dir_ / "." / "a.bvh").string(), PathRole::OutputFile}});
  EXPECT_NE(why.find("--view"), std::string::npos) << why;
  EXPECT_NE(why.find("--out"), std::string::npos) << why;
  EXPECT_NE(why.find("name the same path"), std::string::npos) << why;
}

TEST_F(PathUses, RefusesOutputsThatAreNoRegularFile) {
  ASSERT_EQ(::mkfifo(p("fifo").c_str(), 0600), 0);
  fs::create_directories(dir_ / "d");
  EXPECT_NE(refusal({{"--out", p("fifo"), PathRole::OutputFile}}).find("is a named pipe (FIFO)"), std::string::npos);
  EXPECT_NE(refusal({{"--out", p("d"), PathRole::OutputFile}}).find("is a directory"), std::string::npos);
  EXPECT_NE(refusal({{"--out", "/dev/null", PathRole::OutputFile}}).find("is a character device"),
            std::string::npos);
  // A directory output may exist only as a directory.
  EXPECT_NE(refusal({{"--repo", p("in.pt"), PathRole::OutputDir}}).find("is a regular file; expected a directory"),
            std::string::npos);
  EXPECT_EQ(refusal({{"--repo", p("d"), PathRole::OutputDir}}), "");
}

TEST_F(PathUses, RefusesInputsThatAreMissingOrNoRegularFile) {
  ASSERT_EQ(::mkfifo(p("fifo").c_str(), 0600), 0);
  EXPECT_NE(refusal({{"--checkpoint", p("fifo"), PathRole::InputFile}}).find("is a named pipe (FIFO); expected a regular file"),
            std::string::npos);
  EXPECT_NE(refusal({{"--checkpoint", p("none.pt"), PathRole::InputFile}}).find("no such file"), std::string::npos);
  EXPECT_NE(refusal({{"--data", dir_.string(), PathRole::InputFile}}).find("is a directory"), std::string::npos);
}

TEST(RequireRegularFile, NamesTheFileAndWhatWasExpected) {
  try {
    liftkit::core::require_regular_file("/dev/null", "a BVH file");
    FAIL() << "accepted /dev/null";
  } catch (const liftkit::Error& e) {
    EXPECT_STREQ(e.what(), "/dev/null: is a character device, not a regular file; expected a BVH file");
  }
}

}  // namespace
