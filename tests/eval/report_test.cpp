// Per-group accumulation and weighting (hand-computed), the table's columns, and the JSON
// report (exact text, and parsed back by Python's json module).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>

#include "core/error.h"
#include "eval/accumulator.h"
#include "eval/report.h"
#include "data/text.h"
#include "tests/common/test_support.h"

namespace liftkit::eval {
namespace {

// T random poses [T, J, 3] in metres and a copy shifted by `offset_mm` along one axis.
std::pair<torch::Tensor, torch::Tensor> shifted(int64_t T, double offset_mm, int axis,
                                                uint64_t seed) {
  torch::manual_seed(seed);
  const auto target = torch::randn({T, 17, 3}) * 0.3;
  auto pred = target.clone();
  pred.select(2, axis) += offset_mm / 1000.0;
  return {pred, target};
}

std::vector<std::string> split_words(const std::string& line) {
  std::istringstream in(line);
  std::vector<std::string> words;
  for (std::string w; in >> w;) words.push_back(w);
  return words;
}

std::vector<std::string> lines_of(const std::string& text) {
  std::istringstream in(text);
  std::vector<std::string> lines;
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  return lines;
}

TEST(Accumulator, GroupsSubActionsAndWeightsByFrames) {
  MetricAccumulator acc;
  const auto [p1, t1] = shifted(10, 10.0, 0, 1);
  acc.begin_sequence("S9", "Walking 1", "54138969");
  acc.add(p1, t1);
  const auto [p2, t2] = shifted(30, 20.0, 1, 2);
  acc.begin_sequence("S9", "Walking", "54138969");
  acc.add(p2, t2);
  const auto [p3, t3] = shifted(5, 4.0, 2, 3);
  acc.begin_sequence("S9", "Eating 2", "54138969");
  acc.add(p3, t3);

  EvalReport report;
  report.groups = acc.groups();
  ASSERT_EQ(report.groups.size(), 2u);
  EXPECT_EQ(report.groups.at("Walking").frames, 40);
  EXPECT_EQ(report.groups.at("Walking").velocity_frames, 9 + 29);
  // (10 * 10 + 30 * 20) / 40 frames
  EXPECT_NEAR(report.group_errors("Walking").mpjpe_mm, 17.5, 1e-4);
  EXPECT_NEAR(report.group_errors("Eating").mpjpe_mm, 4.0, 1e-4);
  // Constant offsets: no velocity error, and the rigid alignment removes them.
  EXPECT_NEAR(report.group_errors("Walking").mpjve_mm, 0.0, 1e-4);
  EXPECT_NEAR(report.group_errors("Walking").p_mpjpe_mm, 0.0, 1e-3);
  // Avg is the unweighted mean over groups; the pooled mean weights frames.
  EXPECT_NEAR(report.average().mpjpe_mm, (17.5 + 4.0) / 2, 1e-4);
  EXPECT_NEAR(report.frame_weighted().mpjpe_mm, (100.0 + 600.0 + 20.0) / 45.0, 1e-4);
  EXPECT_EQ(report.total_frames(), 45);
  EXPECT_THROW(report.group_errors("Posing"), Error);
  // Each sequence keeps its own sums, in evaluation order.
  const auto& seqs = acc.sequences();
  ASSERT_EQ(seqs.size(), 3u);
  EXPECT_EQ(seqs[1].action, "Walking");
  EXPECT_EQ(seqs[1].subject, "S9");
  EXPECT_EQ(seqs[1].sums.frames, 30);
  EXPECT_NEAR(seqs[1].sums.mpjpe_mm / 30, 20.0, 1e-4);
  EXPECT_NEAR(seqs[0].sums.mpjpe_mm + seqs[1].sums.mpjpe_mm, report.groups.at("Walking").mpjpe_mm, 1e-9);
}

TEST(Accumulator, WindowsGiveTheSameSumsAsOneCall) {
  torch::manual_seed(4);
  const auto target = torch::randn({23, 17, 3}) * 0.3;
  const auto pred = target + torch::randn({23, 17, 3}) * 0.02;
  MetricAccumulator whole, windows;
  whole.begin_sequence("S9", "Sitting 1", "54138969");
  whole.add(pred, target);
  windows.begin_sequence("S9", "Sitting 1", "54138969");
  for (int64_t s = 0; s < 23; s += 4) {
    const int64_t w = std::min<int64_t>(4, 23 - s);
    windows.add(pred.narrow(0, s, w), target.narrow(0, s, w));
  }
  const auto& a = whole.groups().at("Sitting");
  const auto& b = windows.groups().at("Sitting");
  EXPECT_EQ(a.frames, b.frames);
  EXPECT_EQ(a.velocity_frames, 22);
  EXPECT_EQ(b.velocity_frames, 22);
  EXPECT_NEAR(a.mpjpe_mm, b.mpjpe_mm, 1e-9 * a.mpjpe_mm);
  EXPECT_NEAR(a.p_mpjpe_mm, b.p_mpjpe_mm, 1e-9 * a.p_mpjpe_mm);
  EXPECT_NEAR(a.n_mpjpe_mm, b.n_mpjpe_mm, 1e-9 * a.n_mpjpe_mm);
  EXPECT_NEAR(a.mpjve_mm, b.mpjve_mm, 1e-9 * a.mpjve_mm);
  EXPECT_GT(a.mpjve_mm, 0.0);
}

TEST(Accumulator, MpjpeOnlySkipsTheOtherProtocols) {
  MetricAccumulator acc(/*full_metrics=*/false);
  const auto [p, t] = shifted(8, 10.0, 0, 5);
  acc.begin_sequence("S9", "Posing", "54138969");
  acc.add(p, t);
  EvalReport report;
  report.full_metrics = false;
  report.groups = acc.groups();
  EXPECT_NEAR(report.group_errors("Posing").mpjpe_mm, 10.0, 1e-4);
  EXPECT_TRUE(std::isnan(report.group_errors("Posing").p_mpjpe_mm));
  EXPECT_TRUE(std::isnan(report.average().mpjve_mm));
}

// A report with a hand-set mean per group: errors = value * frames.
EvalReport sample_report() {
  EvalReport r;
  r.model_name = "videopose3d-27f";
  r.parameters = 8562739;
  r.receptive_field = 27;
  r.tta = true;
  auto put = [&](const std::string& group, int64_t frames, double mpjpe, double p,
                 double n, double v) {
    GroupSums& g = r.groups[group];
    g.frames = frames;
    g.velocity_frames = frames - 1;
    g.mpjpe_mm = mpjpe * frames;
    g.p_mpjpe_mm = p * frames;
    g.n_mpjpe_mm = n * frames;
    g.mpjve_mm = v * (frames - 1);
  };
  put("Walking", 100, 30.0, 20.0, 28.0, 2.0);
  put("Yoga", 11, 50.0, 40.0, 44.0, 4.0);
  put("Directions", 51, 40.0, 30.0, 38.0, 3.0);
  put("Eating", 21, 20.0, 16.0, 18.0, 1.0);
  return r;
}

TEST(Report, TableHasPublishedColumnOrderOtherGroupsThenAvg) {
  const auto lines = lines_of(format_table(sample_report()));
  ASSERT_EQ(lines.size(), 6u);
  EXPECT_NE(lines[0].find("videopose3d-27f"), std::string::npos);
  EXPECT_NE(lines[0].find("8,562,739 parameters"), std::string::npos);
  EXPECT_NE(lines[0].find("receptive field 27 frames"), std::string::npos);
  EXPECT_NE(lines[0].find("183 frames"), std::string::npos);
  // Only groups present, Human3.6M's in paper order, then others, then Avg.
  EXPECT_EQ(split_words(lines[1]),
            (std::vector<std::string>{"Dir.", "Eat", "Walk", "Yoga", "Avg"}));
  EXPECT_EQ(split_words(lines[2]),
            (std::vector<std::string>{"MPJPE", "40.0", "20.0", "30.0", "50.0", "35.0"}));
  EXPECT_EQ(split_words(lines[3]),
            (std::vector<std::string>{"P-MPJPE", "30.0", "16.0", "20.0", "40.0", "26.5"}));
  EXPECT_EQ(split_words(lines[4]),
            (std::vector<std::string>{"N-MPJPE", "38.0", "18.0", "28.0", "44.0", "32.0"}));
  EXPECT_EQ(split_words(lines[5]),
            (std::vector<std::string>{"MPJVE", "3.0", "1.0", "2.0", "4.0", "2.5"}));
  // Columns line up under their headers.
  EXPECT_EQ(lines[1].size(), lines[2].size());
  EXPECT_EQ(lines[1].size(), lines[5].size());
}

TEST(Report, AllFifteenShortNamesInOrder) {
  EvalReport r;
  r.model_name = "m-1f";
  const std::vector<std::string> actions{
      "WalkTogether 1", "Walking", "WalkDog 2", "Waiting", "Smoking", "SittingDown 1",
      "Sitting",        "Purchases", "Posing", "Photo 1", "Phoning", "Greeting",
      "Eating",         "Discussion 2", "Directions"};
  for (const auto& a : actions) {
    MetricAccumulator acc;
    const auto [p, t] = shifted(3, 1.0, 0, 6);
    acc.begin_sequence("S9", a, "54138969");
    acc.add(p, t);
    for (const auto& [name, sums] : acc.groups()) r.groups[name] = sums;
  }
  const auto lines = lines_of(format_table(r));
  EXPECT_EQ(split_words(lines.at(1)),
            (std::vector<std::string>{"Dir.", "Disc.", "Eat", "Greet", "Phone", "Photo", "Pose",
                                      "Purch.", "Sit", "SitD.", "Smoke", "Wait", "WalkD.",
                                      "Walk", "WalkT.", "Avg"}));
}

TEST(Report, MpjpeOnlyTablePrintsOneRow) {
  auto r = sample_report();
  r.full_metrics = false;
  const auto lines = lines_of(format_table(r));
  ASSERT_EQ(lines.size(), 3u);
  EXPECT_EQ(split_words(lines[2]).front(), "MPJPE");
}

// issue 9, D21: with --mpjpe-only a NaN or infinite MPJPE printed "-", like a value not
// computed, and nothing said so.
TEST(Report, NonFiniteMetricsShowAsNanOrInfAndAreListed) {
  auto r = sample_report();
  r.groups["Walking"].mpjpe_mm = std::numeric_limits<double>::quiet_NaN();
  r.groups["Yoga"].mpjpe_mm = std::numeric_limits<double>::infinity();
  for (const bool full : {false, true}) {
    r.full_metrics = full;
    const auto lines = lines_of(format_table(r));
    const auto mpjpe = split_words(lines[2]);
    // Columns: Dir., Eat, Walk, Yoga, Avg.
    EXPECT_EQ(mpjpe, (std::vector<std::string>{"MPJPE", "40.0", "20.0", "nan", "inf", "nan"}))
        << lines[2];
    EXPECT_EQ(non_finite_metrics(r),
              (std::vector<std::string>{"MPJPE of action group 'Walking' is nan",
                                        "MPJPE of action group 'Yoga' is inf"}));
  }
  // "-" stays for what was not computed: MPJVE without velocity frames.
  auto v = sample_report();
  v.groups["Yoga"].velocity_frames = 0;
  const auto lines = lines_of(format_table(v));
  EXPECT_EQ(split_words(lines[5])[4], "-") << lines[5];
  EXPECT_EQ(split_words(lines[5])[5], "-") << lines[5];  // Avg of a group without them
  EXPECT_TRUE(non_finite_metrics(v).empty());
  EXPECT_TRUE(non_finite_metrics(sample_report()).empty());
}

// issue 9, D12: multi-byte group names misaligned the columns (widths counted bytes).
TEST(Report, MultiByteGroupNamesAlignByDisplayWidth) {
  auto r = sample_report();
  r.groups["Größe"] = r.groups.at("Yoga");
  r.groups["歩く"] = r.groups.at("Yoga");
  r.groups["Überschreitungsgröße"] = r.groups.at("Yoga");  // wider than its numbers
  const auto lines = lines_of(format_table(r));
  ASSERT_GE(lines.size(), 3u);
  for (size_t i = 2; i < lines.size(); ++i)
    EXPECT_EQ(data::display_width(lines[i]), data::display_width(lines[1]))
        << lines[1] << "\n" << lines[i];
  EXPECT_EQ(data::display_width("Größe"), 5u);
  EXPECT_EQ(data::display_width("歩く"), 4u);
}

TEST(Report, JsonIsValidUtf8WhateverTheNames) {
  EvalReport r = sample_report();
  for (const char* bad : {"Walk\xC3", "\xE2\x82", "x\xED\xA0\x80y", "\xC0\xAF", "\xF8\x88\x80\x80\x80"})
    r.groups[bad] = r.groups.at("Yoga");
  r.model_name = "m\xC3";
  const std::string json = to_json(r);
  EXPECT_EQ(data::valid_utf8(json), json);
  EXPECT_EQ(data::valid_utf8(json_string("a\xC3")), json_string("a\xC3"));
}

TEST(Report, JsonHasTheDocumentedStructure) {
  auto r = sample_report();
  r.groups.erase("Yoga");
  r.groups.erase("Directions");
  r.sequences.push_back({"S9", "Walking 1", "54138969", r.groups.at("Walking")});
  const std::string expected =
      "{\n"
      "  \"model\": \"videopose3d-27f\",\n"
      "  \"parameters\": 8562739,\n"
      "  \"receptive_field\": 27,\n"
      "  \"tta\": true,\n"
      "  \"actions\": {\n"
      "    \"Eating\": {\n"
      "      \"frames\": 21,\n"
      "      \"mpjpe\": 20.0,\n"
      "      \"p_mpjpe\": 16.0,\n"
      "      \"n_mpjpe\": 18.0,\n"
      "      \"mpjve\": 1.0\n"
      "    },\n"
      "    \"Walking\": {\n"
      "      \"frames\": 100,\n"
      "      \"mpjpe\": 30.0,\n"
      "      \"p_mpjpe\": 20.0,\n"
      "      \"n_mpjpe\": 28.0,\n"
      "      \"mpjve\": 2.0\n"
      "    }\n"
      "  },\n"
      "  \"average\": {\n"
      "    \"mpjpe\": 25.0,\n"
      "    \"p_mpjpe\": 18.0,\n"
      "    \"n_mpjpe\": 23.0,\n"
      "    \"mpjve\": 1.5\n"
      "  },\n"
      "  \"sequences\": [\n"
      "    {\n"
      "      \"subject\": \"S9\",\n"
      "      \"action\": \"Walking 1\",\n"
      "      \"camera\": \"54138969\",\n"
      "      \"frames\": 100,\n"
      "      \"mpjpe\": 30.0,\n"
      "      \"p_mpjpe\": 20.0,\n"
      "      \"n_mpjpe\": 28.0,\n"
      "      \"mpjve\": 2.0\n"
      "    }\n"
      "  ]\n"
      "}\n";
  EXPECT_EQ(to_json(r), expected);
}

TEST(Report, JsonEscapesNamesAndWritesNullForSkippedMetrics) {
  EXPECT_EQ(json_string("a\"b\\c\n\t\x01"), "\"a\\\"b\\\\c\\n\\t\\u0001\"");
  // UTF-8 passes through; a byte that is not UTF-8 becomes U+FFFD instead of an exception.
  EXPECT_EQ(json_string("S\xC3\xA9 \xFF"), "\"S\xC3\xA9 \xEF\xBF\xBD\"");
  EvalReport empty;
  empty.model_name = "m-\xFF";
  EXPECT_NE(to_json(empty).find("\"m-\xEF\xBF\xBD\""), std::string::npos);
  EXPECT_NE(to_json(empty).find("\"actions\": {},\n"), std::string::npos);
  EvalReport r = sample_report();
  r.full_metrics = false;
  r.tta = false;
  r.groups["Odd \"name\"\\ here"] = r.groups.at("Yoga");

  const liftkit::testing::ScopedTempDir tmp("eval_report");
  const std::filesystem::path dir = tmp.path();
  const auto path = (dir / "report.json").string();
  write_json(r, path);
  // Only the report remains: the temporary file was renamed.
  int files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(dir)) {
    (void)entry;
    ++files;
  }
  EXPECT_EQ(files, 1);

  // Python's json module parses it back to the same structure.
  const auto out = (dir / "check.txt").string();
  const auto script = (dir / "check.py").string();
  std::ofstream(script) << R"PY(import json, sys
d = json.load(open(sys.argv[1]))
a = d["actions"]
assert list(d) == ["model", "parameters", "receptive_field", "tta", "actions", "average", "sequences"], list(d)
assert d["tta"] is False and d["parameters"] == 8562739 and d["receptive_field"] == 27
assert list(a) == ["Directions", "Eating", "Walking", 'Odd "name"\\ here', "Yoga"], list(a)
assert a["Yoga"] == {"frames": 11, "mpjpe": 50.0, "p_mpjpe": None, "n_mpjpe": None, "mpjve": None}
assert abs(d["average"]["mpjpe"] - 38.0) < 1e-9 and d["average"]["p_mpjpe"] is None
open(sys.argv[2], "w").write("ok")
)PY";
  const std::string command = LIFTKIT_PYTHON " " + script + " " + path + " " + out;
  ASSERT_EQ(std::system(command.c_str()), 0) << command;
  std::ifstream in(out);
  std::string ok;
  in >> ok;
  EXPECT_EQ(ok, "ok");
}

TEST(Report, WriteJsonIntoAMissingFolderThrowsNamingThePath) {
  try {
    write_json(sample_report(), "/nonexistent-liftkit-dir/report.json");
    FAIL() << "expected liftkit::Error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent-liftkit-dir/report.json"),
              std::string::npos);
  }
}

}  // namespace
}  // namespace liftkit::eval
