// Result tables: known answers for the published layout, '-' for missing groups, and the
// CSV / JSON files carrying exactly what each run's eval.json says.
#include <gtest/gtest.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/error.h"
#include "experiments/results.h"
#include "tests/common/test_support.h"

namespace liftkit::experiments {
namespace {

namespace fs = std::filesystem;

std::vector<std::string> split(const std::string& text, char sep) {
  std::vector<std::string> out;
  std::string item;
  std::istringstream in(text);
  while (std::getline(in, item, sep)) out.push_back(item);
  return out;
}

// "| a | b |" -> {"a", "b"}
std::vector<std::string> cells(const std::string& line) {
  std::vector<std::string> out;
  for (auto& c : split(line, '|')) {
    const size_t b = c.find_first_not_of(' '), e = c.find_last_not_of(' ');
    if (b != std::string::npos) out.push_back(c.substr(b, e - b + 1));
  }
  return out;
}

// Two runs evaluated on Walking and Sitting only; the second without P-MPJPE for Sitting.
ExperimentResults two_runs() {
  ExperimentResults r;
  r.description = "Table X";
  r.subjects_test = {"S9", "S11"};
  r.epochs = 2;
  RunResult a;
  a.name = "vp3d";
  a.label = "VideoPose3D";
  a.parameters = 8555571;
  a.groups = {{"Sitting", 400, {50.04, 40.0, 45.0, 3.0}}, {"Walking", 200, {30.0, 20.26, 25.0, 2.0}}};
  a.average = {40.02, 30.13, 35.0, 2.5};
  a.train_mm = {100, 80};
  a.val_mm = {110, 90};
  a.train_seconds = 12.5;
  a.samples_per_s = 1000;
  RunResult b = a;
  b.name = "gcn";
  b.label = "GCN, attention";
  b.parameters = 2900000;
  b.groups[0].errors.p_mpjpe_mm = NAN;
  b.average.p_mpjpe_mm = NAN;
  r.runs = {a, b};
  return r;
}

TEST(Results, MarkdownTableHasThePublishedLayout) {
  const std::string md = markdown_table(two_runs(), &eval::Errors::mpjpe_mm, "MPJPE (Protocol #1)");
  const auto lines = split(md, '\n');
  ASSERT_EQ(lines.size(), 6u) << md;  // caption, blank, header, rule, two rows
  EXPECT_EQ(lines[0], "Table X. MPJPE (Protocol #1) in mm on S9, S11 after 2 epochs, with test-time flip "
                      "augmentation; parameters in millions.");
  EXPECT_EQ(cells(lines[2]),
            (std::vector<std::string>{"Method", "Dir.", "Disc.", "Eat", "Greet", "Phone", "Photo", "Pose",
                                      "Purch.", "Sit", "SitD.", "Smoke", "Wait", "WalkD.", "Walk", "WalkT.",
                                      "Avg", "Parameters"}));
  const auto row = cells(lines[4]);
  ASSERT_EQ(row.size(), 18u);
  EXPECT_EQ(row[0], "VideoPose3D");
  EXPECT_EQ(row[1], "-");   // Directions: not in the data
  EXPECT_EQ(row[9], "50.0");   // Sitting
  EXPECT_EQ(row[14], "30.0");  // Walking
  EXPECT_EQ(row[16], "40.0");  // Avg is the report's average, not recomputed
  EXPECT_EQ(row[17], "8.56M");
  EXPECT_EQ(cells(lines[5])[17], "2.90M");
  // Every line has the same width: the raw text reads as a table too.
  for (size_t i = 2; i < lines.size(); ++i) EXPECT_EQ(lines[i].size(), lines[2].size()) << lines[i];

  const std::string p = markdown_table(two_runs(), &eval::Errors::p_mpjpe_mm, "P-MPJPE (Protocol #2)");
  const auto p_rows = split(p, '\n');
  EXPECT_EQ(cells(p_rows[4])[14], "20.3");
  EXPECT_EQ(cells(p_rows[5])[9], "-");   // not computed
  EXPECT_EQ(cells(p_rows[5])[16], "-");
}

TEST(Results, MarkdownCellsShowLabelsAsWritten) {
  // A label may hold markdown and HTML syntax: each is shown, never rendered or run.
  ExperimentResults r = two_runs();
  r.runs[0].label = "<script>alert(1)</script> a|b *c* [d](e) `f` x_y & \\";
  r.description = "Table <b>X</b>";
  const std::string md = markdown_table(r, &eval::Errors::mpjpe_mm, "MPJPE (Protocol #1)");
  EXPECT_EQ(md.find("<script>"), std::string::npos) << md;
  EXPECT_EQ(md.find("<b>"), std::string::npos) << md;
  EXPECT_NE(md.find("&lt;script&gt;alert(1)&lt;/script&gt; a\\|b \\*c\\* \\[d\\](e) \\`f\\` x\\_y &amp; \\\\"),
            std::string::npos)
      << md;
  EXPECT_EQ(split(md, '\n').size(), 6u) << md;
}

TEST(Results, CsvHasEveryMetricExactly) {
  const auto lines = split(results_csv(two_runs()), '\n');
  ASSERT_EQ(lines.size(), 7u);  // header + (2 groups + Avg) per run
  EXPECT_EQ(lines[0],
            "run,label,group,frames,mpjpe_mm,p_mpjpe_mm,n_mpjpe_mm,mpjve_mm,parameters,epochs,train_seconds,"
            "samples_per_s");
  EXPECT_EQ(lines[1], "vp3d,VideoPose3D,Sitting,400,50.04,40,45,3,8555571,2,12.5,1000");
  EXPECT_EQ(lines[3], "vp3d,VideoPose3D,Avg,600,40.02,30.13,35,2.5,8555571,2,12.5,1000");
  EXPECT_EQ(lines[4], "gcn,\"GCN, attention\",Sitting,400,50.04,,45,3,2900000,2,12.5,1000");
}

TEST(Results, JsonCarriesEachRunsEvaluation) {
  const auto j = nlohmann::json::parse(results_json(two_runs()));
  EXPECT_EQ(j["description"], "Table X");
  EXPECT_EQ(j["epochs"], 2);
  ASSERT_EQ(j["runs"].size(), 2u);
  const auto& b = j["runs"][1];
  EXPECT_EQ(b["name"], "gcn");
  EXPECT_EQ(b["parameters"], 2900000);
  EXPECT_DOUBLE_EQ(b["actions"]["Walking"]["p_mpjpe"].get<double>(), 20.26);
  EXPECT_TRUE(b["actions"]["Sitting"]["p_mpjpe"].is_null());
  EXPECT_EQ(b["actions"]["Sitting"]["frames"], 400);
  EXPECT_DOUBLE_EQ(b["average"]["mpjpe"].get<double>(), 40.02);
  EXPECT_DOUBLE_EQ(b["train_seconds"].get<double>(), 12.5);
}

TEST(Results, ReadsWhatEvalWrote) {
  const liftkit::testing::ScopedTempDir tmp("results");
  const fs::path path = tmp.path() / "eval.json";
  eval::EvalReport report;
  report.model_name = "videopose3d-27f";
  report.parameters = 1234;
  report.receptive_field = 27;
  report.groups["Walking"] = eval::GroupSums{10, 8, 100.0, 80.0, 90.0, 16.0};
  report.groups["Eating"] = eval::GroupSums{20, 18, 600.0, 400.0, 500.0, 36.0};
  eval::write_json(report, path.string());
  RunResult r;
  read_eval_json(path.string(), r);
  EXPECT_EQ(r.model, "videopose3d-27f");
  EXPECT_EQ(r.parameters, 1234);
  ASSERT_EQ(r.groups.size(), 2u);
  EXPECT_EQ(r.groups[0].group, "Eating");  // the published order, not the map's
  EXPECT_EQ(r.find("Walking")->frames, 10);
  EXPECT_DOUBLE_EQ(r.find("Walking")->errors.mpjve_mm, 2.0);
  EXPECT_DOUBLE_EQ(r.average.mpjpe_mm, (10.0 + 30.0) / 2);
  std::ofstream(path) << "{\"model\": 1}";
  EXPECT_THROW(read_eval_json(path.string(), r), Error);
  fs::remove(path);
  EXPECT_THROW(read_eval_json(path.string(), r), Error);
}

TEST(Results, Median) {
  EXPECT_EQ(median({}), 0.0);
  EXPECT_EQ(median({3, 1, 2}), 2.0);
  EXPECT_EQ(median({4, 1, 3, 2}), 2.5);
}

}  // namespace
}  // namespace liftkit::experiments
