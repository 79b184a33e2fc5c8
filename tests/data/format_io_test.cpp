// liftkit-pose format tests: atomic writes (full disks, failed renames, FIFOs, missing directories) and the predictions writer.
#include <gtest/gtest.h>
#include <hdf5.h>

#include "tests/data/format_fixture.h"

namespace liftkit::data {
namespace {

using namespace format_testing;

// ---------------------------------------------------------------- atomic writes

// issue 9, D19: a FIFO with no writer made the reader block forever in open().
TEST_F(FormatTest, ReadRefusesAFifoWithoutBlocking) {
  const std::string p = path("pipe.h5");
  ASSERT_EQ(::mkfifo(p.c_str(), 0600), 0);
  expect_mentions(error_of([&] { read_dataset(p); }),
                  {p + ": is a named pipe (FIFO), not a regular file"});
  expect_mentions(error_of([&] { read_predictions(p); }), {p + ": is a named pipe (FIFO)"});
  expect_mentions(error_of([&] { hdf5_format(p); }), {p + ": is a named pipe (FIFO)"});
  expect_mentions(error_of([&] { read_dataset(dir_.string()); }),
                  {dir_.string() + ": is a directory, not a regular file"});
}

// issue 9, D2: a full disk while writing gave the right error, then a segfault at exit
// (HDF5 1.10 cannot close a file whose metadata flush failed; its atexit crashed). The
// write runs in a child with RLIMIT_FSIZE (EFBIG, SIGXFSZ ignored), which then exits
// normally, running HDF5's exit-time clean-up.
TEST_F(FormatTest, FullDiskFailsCleanlyAndExitsWithoutCrashing) {
  Dataset big = fixture();
  // ~400 actions of small arrays: many metadata objects, so the failure hits a flush.
  for (int i = 0; i < 400; ++i)
    big.subjects.at("S1").actions["Walking " + std::to_string(100 + i)] = walking(big);
  const std::string p = path("full.h5");
  for (const rlim_t limit : {rlim_t{4096}, rlim_t{64 * 1024}}) {
    std::fflush(nullptr);
    const pid_t pid = ::fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      std::signal(SIGXFSZ, SIG_IGN);
      const rlimit lim{limit, limit};
      ::setrlimit(RLIMIT_FSIZE, &lim);
      int code = 4;  // no error: wrong
      try {
        write_dataset(big, p);
      } catch (const Error& e) {
        const std::string msg = e.what();
        code = msg.find(p + ": cannot write: File too large") != std::string::npos ? 3 : 5;
        if (code != 3) std::fprintf(stderr, "unexpected message: %s\n", e.what());
      }
      std::exit(code);  // not _exit: HDF5's atexit clean-up must run
    }
    int status = 0;
    ASSERT_EQ(::waitpid(pid, &status, 0), pid);
    ASSERT_TRUE(WIFEXITED(status)) << "limit " << limit << ": child died of signal "
                                   << (WIFSIGNALED(status) ? WTERMSIG(status) : 0);
    EXPECT_EQ(WEXITSTATUS(status), 3) << "limit " << limit;
    EXPECT_TRUE(listing().empty()) << "nothing may be left behind";
  }
  write_dataset(big, p);  // and without the limit it works
  EXPECT_EQ(read_dataset(p).subjects.at("S1").actions.size(), big.subjects.at("S1").actions.size());
}

TEST_F(FormatTest, FailedWriteLeavesTheExistingFileIntact) {
  const std::string p = good_file();
  Dataset bad = fixture();
  bad.fps = 25;
  walking(bad).keypoints_2d.values[0] = NAN;
  expect_mentions(error_of([&] { write_dataset(bad, p); }), {p + ": "});
  expect_same(read_dataset(p), fixture());
  EXPECT_EQ(listing(), std::set<std::string>{"good.h5"});
}

TEST_F(FormatTest, FailedRenameRemovesTheTempFile) {
  // A directory where the file should go: the temp file is written, the rename fails.
  const std::string p = path("taken");
  fs::create_directory(p);
  std::ofstream(path("taken/keep.txt")) << "x";
  expect_mentions(error_of([&] { write_dataset(fixture(), p); }), {p + ": cannot rename"});
  EXPECT_EQ(listing(), std::set<std::string>{"taken"});
  EXPECT_TRUE(fs::exists(path("taken/keep.txt")));
}

TEST_F(FormatTest, WriteIntoAMissingDirectoryFails) {
  const std::string p = path("no/such/dir/x.h5");
  expect_mentions(error_of([&] { write_dataset(fixture(), p); }), {p + ": cannot create"});
  EXPECT_TRUE(listing().empty());
}

TEST_F(FormatTest, WriteReplacesAnExistingFile) {
  const std::string p = good_file();
  Dataset d = fixture();
  d.fps = 25;
  d.subjects.erase("S9");
  write_dataset(d, p);
  expect_same(read_dataset(p), d);
  EXPECT_EQ(listing(), std::set<std::string>{"good.h5"});
}

// ---------------------------------------------------------------- predictions

std::vector<PredictionRecord> prediction_records() {
  return {
      {"S9", "Walking 1", {"cam_a", "cam_b"}, ramp({2, 4, 3, 3}, 0.25f), ramp({2, 4, 3, 3}, -9.0f),
       ramp({2, 4, 1, 3}, 2.0f), ramp({2, 4, 1, 3}, 4.0f)},  // with a trajectory model's roots
      {"S9", "Sitting", {"cam_b"}, ramp({1, 7, 3, 3}, 3.0f), ramp({1, 7, 3, 3}, 5.0f), {}, {}},
      {"S11", "Walking 1", {"cam_a"}, ramp({1, 2, 3, 3}, 8.0f), ramp({1, 2, 3, 3}, 1.0f), {}, {}}};
}

TEST_F(FormatTest, PredictionsRoundTripThroughTheCApi) {
  const std::string p = path("predictions.h5");
  const std::vector<PredictionRecord> records = prediction_records();
  write_predictions(p, small_skeleton(), 50.0, records);
  EXPECT_EQ(listing(), std::set<std::string>{"predictions.h5"});
  Id f(H5Fopen(p.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
  EXPECT_EQ(get_strings(f, "format"), std::vector<std::string>{"liftkit-pose-predictions"});
  EXPECT_EQ(get_doubles(f, "version"), std::vector<double>{1});
  EXPECT_EQ(get_doubles(f, "fps"), std::vector<double>{50});
  EXPECT_EQ(get_strings(f, "layout"), std::vector<std::string>{"h36m17"});
  Id sk = open_object(f, "/skeleton");
  EXPECT_EQ(get_strings(sk, "joint_names"), small_skeleton().joint_names);
  EXPECT_EQ(get_doubles(sk, "parents"), (std::vector<double>{-1, 0, 0}));
  for (const PredictionRecord& r : records) {
    Id g = open_object(f, "/subjects/" + r.subject + "/actions/" + r.action);
    EXPECT_EQ(get_strings(g, "cameras"), r.cameras);
    expect_same(get_dataset(g, "predictions_3d"), r.predictions_3d, r.subject + r.action);
    expect_same(get_dataset(g, "targets_3d"), r.targets_3d, r.subject + r.action);
    if (!r.root_3d.empty()) {
      expect_same(get_dataset(g, "root_3d"), r.root_3d, r.subject + r.action);
      expect_same(get_dataset(g, "target_root_3d"), r.target_root_3d, r.subject + r.action);
    }
  }
  // The reader gives back what was written, roots included.
  const Predictions back = read_predictions(path("predictions.h5"));
  ASSERT_EQ(back.records.size(), records.size());
  bool roots_seen = false;
  for (const PredictionRecord& got : back.records)
    for (const PredictionRecord& r : records)
      if (got.subject == r.subject && got.action == r.action) {
        EXPECT_EQ(got.root_3d.values, r.root_3d.values) << r.subject << r.action;
        EXPECT_EQ(got.target_root_3d.shape, r.target_root_3d.shape) << r.subject << r.action;
        roots_seen = roots_seen || !got.root_3d.empty();
      }
  EXPECT_TRUE(roots_seen);
}

TEST_F(FormatTest, PredictionsAreCheckedBeforeWriting) {
  const std::string p = path("predictions.h5");
  write_predictions(p, small_skeleton(), 50.0, prediction_records());
  struct Case {
    std::function<void(std::vector<PredictionRecord>&)> breaks;
    std::vector<std::string> mentions;
  };
  const std::string walk = "/subjects/S9/actions/Walking 1";
  const std::vector<Case> cases = {
      {[](auto& r) {
         r[0].targets_3d = ramp({2, 5, 3, 3}, 0);
       },
       {walk + ": predictions_3d has shape [2, 4, 3, 3] but targets_3d has [2, 5, 3, 3]"}},
      {[](auto& r) {
         r[0].predictions_3d = ramp({2, 4, 17, 3}, 0);
       },
       {walk + "/predictions_3d: expected shape [C=2, T, J=3, 3]"}},
      {[](auto& r) { r[0].cameras.pop_back(); }, {walk + "/predictions_3d: expected shape [C=1"}},
      {[](auto& r) { r[0].targets_3d.values.pop_back(); }, {walk + "/targets_3d: holds 71 values"}},
      {[](auto& r) { r.push_back(r[0]); }, {walk + ": two prediction records"}},
      {[](auto& r) { r[1].action = "a/b"; }, {"/subjects/S9/actions: action name 'a/b'"}},
      {[](auto& r) { r[0].root_3d = ramp({2, 4, 3, 3}, 0); }, {walk + "/root_3d: expected shape [C=2, T=4, 1, 3]"}},
      {[](auto& r) { r[1].target_root_3d = ramp({1, 7, 1, 3}, 0); },
       {"/subjects/S9/actions/Sitting/target_root_3d: is present without root_3d"}},
  };
  for (const Case& c : cases) {
    std::vector<PredictionRecord> records = prediction_records();
    c.breaks(records);
    const std::string msg =
        error_of([&] { write_predictions(p, small_skeleton(), 25.0, records); });
    expect_mentions(msg, {p + ": "});
    expect_mentions(msg, c.mentions);
  }
  Skeleton broken = small_skeleton();
  broken.parents[1] = 7;
  expect_mentions(error_of([&] { write_predictions(p, broken, 50.0, prediction_records()); }),
                  {p + ": /skeleton: attribute 'parents' entry 1 is 7"});
  // The first file is still there, unchanged, and nothing else is.
  EXPECT_EQ(listing(), std::set<std::string>{"predictions.h5"});
  Id f(H5Fopen(p.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
  EXPECT_EQ(get_doubles(f, "fps"), std::vector<double>{50});
}

}  // namespace
}  // namespace liftkit::data
