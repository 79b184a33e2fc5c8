// Plan files: overrides layer shared -> run -> command line, every mistake is reported at
// the plan's file:line with what was expected, and the shipped plans load.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "core/error.h"
#include "experiments/plan.h"
#include "tests/common/test_support.h"

namespace liftkit::experiments {
namespace {

namespace fs = std::filesystem;

// A directory with two tiny configs, "a" (videopose3d) and "b" (gcn_attention), standing
// in for configs/, and room for plans; a fresh directory per test.
class PlanDir {
 public:
  PlanDir() {
    dir_ = tmp_.path();
    fs::create_directories(dir_ / "configs");
    write("configs/a.toml", "[model]\nfamily = \"videopose3d\"\nchannels = 16\n[train]\nepochs = 5\n");
    write("configs/b.toml", "[model]\nfamily = \"gcn_attention\"\nchannels = 16\n[train]\nepochs = 5\n");
  }
  std::string write(const std::string& name, const std::string& text) const {
    std::ofstream(dir_ / name) << text;
    return (dir_ / name).string();
  }
  Plan load(const std::string& text, PlanOverrides o = {}) const {
    o.configs_dir = (dir_ / "configs").string();
    return load_plan(write("plan.toml", text), o);
  }
  std::string plan_path() const { return (dir_ / "plan.toml").string(); }

 private:
  liftkit::testing::ScopedTempDir tmp_{"plan"};
  fs::path dir_;
};

// The message of the liftkit::Error that `f` throws ("" when it throws none).
template <typename F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

const char* kTwoRuns =
    "description = \"two\"\n"
    "runs = [\"x\", \"y\"]\n"           // line 2
    "[shared]\n"
    "set = [\"train.epochs=3\", \"train.lr=0.5\"]\n"  // line 4
    "[x]\n"                             // line 5
    "config = \"a\"\n"
    "label = \"Row X\"\n"
    "set = [\"train.lr=0.25\"]\n"       // line 8
    "[y]\n"                             // line 9
    "config = \"b\"\n";

TEST(Plan, OverridesLayerSharedThenRunThenCommandLine) {
  PlanDir d;
  const Plan plan = d.load(kTwoRuns);
  EXPECT_EQ(plan.description, "two");
  ASSERT_EQ(plan.runs.size(), 2u);
  const PlanRun& x = plan.runs[0];
  const PlanRun& y = plan.runs[1];
  EXPECT_EQ(x.name, "x");
  EXPECT_EQ(x.label, "Row X");
  EXPECT_EQ(y.label, "y");  // defaults to the name
  EXPECT_EQ(x.origin, d.plan_path() + ":5");
  EXPECT_EQ(fs::path(x.config_path).filename(), "a.toml");
  EXPECT_EQ(x.config.model.family(), "videopose3d");
  EXPECT_EQ(y.config.model.family(), "gcn_attention");
  EXPECT_EQ(x.config.train.epochs, 3);  // shared beats the config file
  EXPECT_EQ(y.config.train.epochs, 3);
  EXPECT_DOUBLE_EQ(x.config.train.lr, 0.25);  // the run's own beats shared
  EXPECT_DOUBLE_EQ(y.config.train.lr, 0.5);

  PlanOverrides cli;
  cli.sets = {"train.lr=0.125", "train.epochs=2"};
  cli.data_path = "h36m.h5";
  const Plan over = d.load(kTwoRuns, cli);
  for (const auto& run : over.runs) {
    EXPECT_DOUBLE_EQ(run.config.train.lr, 0.125) << run.name;  // the command line beats both
    EXPECT_EQ(run.config.train.epochs, 2) << run.name;
    EXPECT_EQ(run.config.data.path, "h36m.h5") << run.name;
  }
}

TEST(Plan, ConfigPathsResolveAgainstThePlanToo) {
  PlanDir d;
  const Plan plan = d.load("runs = [\"x\"]\n[x]\nconfig = \"configs/b.toml\"\n");
  EXPECT_EQ(plan.runs[0].config.model.family(), "gcn_attention");
  EXPECT_EQ(plan.runs[0].config.train.epochs, 5);
  EXPECT_EQ(plan.description, "");
}

TEST(Plan, MistakesNameTheLineAndWhatWasExpected) {
  PlanDir d;
  const std::string p = d.plan_path();
  struct Case {
    const char* text;
    std::string where, expected;
  };
  const std::vector<Case> cases{
      {"runs = [\"x\"]\ntitle = \"t\"\n[x]\nconfig = \"a\"\n", p + ":2",
       "unknown key 'title' in the plan's top level; valid keys: description, runs"},
      {"runs = [\"x\"]\n[x]\nconfig = \"a\"\nlabels = \"X\"\n", p + ":4",
       "unknown key 'labels' in [x]; valid keys: config, label, set"},
      {"runs = [\"x\"]\n[shared]\nepochs = 3\n[x]\nconfig = \"a\"\n", p + ":3",
       "unknown key 'epochs' in [shared]; valid keys: set"},
      {"runs = [\"x\"]\n[x]\nconfig = \"a\"\n[z]\nconfig = \"a\"\n", p + ":4",
       "table [z] is neither [shared] nor a run listed in runs"},
      {"runs = [\"x\", \"w\"]\n[x]\nconfig = \"a\"\n", p + ":1", "run 'w' has no [w] table"},
      {"runs = [\"x\", \"x\"]\n[x]\nconfig = \"a\"\n", p + ":1", "run 'x' is listed twice"},
      {"runs = [\"a/b\"]\n", p + ":1", "'a/b' is not a valid run name"},
      {"runs = \"x\"\n[x]\nconfig = \"a\"\n", p + ":1", "runs must be an array of strings"},
      {"runs = []\n", p + ":1", "runs is empty"},
      {"description = \"d\"\n", p, "no runs; expected a top-level runs = ["},
      {"runs = [\"x\"]\n[x]\nlabel = \"X\"\n", p + ":2", "[x] has no config; expected config ="},
      {"runs = [\"x\"]\n[x]\nconfig = \"nope\"\n", p + ":3",
       "config nope: no such config file; shipped configs: a, b"},
      {"runs = [\"x\"]\n[x]\nconfig = 7\n", p + ":3", "config must be a string, got integer"},
      // A plan's override is checked by the config reader, and reported at the plan's line.
      {"runs = [\"x\"]\n[x]\nconfig = \"a\"\nset = [\"train.epoch=3\"]\n", p + ":4 (set train.epoch=3)",
       "unknown key 'epoch' in [train]; valid keys: epochs,"},
      // A bare word is a string (`--set train.precision=bf16`): the type is checked by key.
      {"runs = [\"x\"]\n[x]\nconfig = \"a\"\nset = [\"train.epochs=three\"]\n", p + ":4 (set train.epochs=three)",
       "train.epochs must be an integer, got string \"three\""},
      {"runs = [\"x\"]\n[x]\nconfig = \"a\"\nset = [\"epochs\"]\n", p + ":4",
       "epochs: expected table.key=value"},
      {"runs = [\"x\"]\n[shared]\nset = [\"model.filter_widths=[4]\"]\n[x]\nconfig = \"a\"\n",
       p + ":3 (set model.filter_widths=[4])", "filter_widths"},
      // Labels and the description are one line of the tables (issue 17: a newline broke mpjpe.md).
      {"runs = [\"x\"]\n[x]\nconfig = \"a\"\nlabel = \"two\\nlines\"\n", p + ":4",
       "label holds a control character (0x0A at byte 4); expected one line of printable text"},
      {"description = \"a\\tb\"\nruns = [\"x\"]\n[x]\nconfig = \"a\"\n", p + ":1",
       "description holds a control character (0x09 at byte 2)"},
  };
  for (const auto& c : cases) {
    const std::string message = error_of([&] { d.load(c.text); });
    EXPECT_EQ(message.rfind(c.where + ": ", 0), 0u) << c.text << "\n" << message;
    EXPECT_NE(message.find(c.expected), std::string::npos) << c.text << "\n" << message;
  }
  // Mistakes in the plan are data errors (exit 1); only the command line's are usage errors.
  EXPECT_THROW(d.load("runs = [\"x\"]\n[x]\nconfig = \"nope\"\n"), Error);
  try {
    d.load("runs = [\"x\"]\n[x]\nconfig = \"nope\"\n");
  } catch (const UsageError&) {
    ADD_FAILURE() << "a missing config in a plan is not a usage error";
  } catch (const Error&) {
  }
  PlanOverrides cli;
  cli.sets = {"train.bogus=1"};
  EXPECT_THROW(d.load(kTwoRuns, cli), UsageError);
}

TEST(Plan, RunsMustShareDataSeedAndEpochs) {
  PlanDir d;
  const std::string p = d.plan_path();
  const std::string two = "runs = [\"x\", \"y\"]\n[x]\nconfig = \"a\"\n[y]\nconfig = \"b\"\nset = [\"";
  const std::vector<std::pair<std::string, std::string>> cases{
      {"train.epochs=4", "train.epochs = 4 but run 'x' (" + p + ":2) has 5"},
      {"train.seed=7", "train.seed = 7 but run 'x'"},
      {"data.subjects_test=[\\\"S11\\\"]", "data.subjects_test = [\"S11\"] but run 'x'"},
      {"synth.frames=50", "synth.frames = 50 but run 'x'"},
  };
  for (const auto& [set, expected] : cases) {
    const std::string message = error_of([&] { d.load(two + set + "\"]\n"); });
    EXPECT_EQ(message.rfind(p + ":4: run 'y' has ", 0), 0u) << message;
    EXPECT_NE(message.find(expected), std::string::npos) << message;
    EXPECT_NE(message.find("[shared]"), std::string::npos) << message;  // says how to fix it
  }
  // Keys a plan compares across runs may differ in everything else, and synth.* does not
  // matter with a data file.
  EXPECT_NO_THROW(d.load(two + "train.lr=0.01\"]\n"));
  EXPECT_NO_THROW(d.load(two + "train.batch_size=64\"]\n"));
  PlanOverrides with_file;
  with_file.data_path = "h36m.h5";
  EXPECT_NO_THROW(d.load(two + "synth.frames=50\"]\n", with_file));
}

TEST(Plan, ShippedPlansLoad) {
  const fs::path dir = fs::path(LIFTKIT_SOURCE_DIR) / "experiments";
  PlanOverrides o;
  o.configs_dir = (fs::path(LIFTKIT_SOURCE_DIR) / "configs").string();
  int plans = 0;
  for (const auto& entry : fs::directory_iterator(dir)) {
    if (entry.path().extension() != ".toml") continue;
    ++plans;
    const Plan plan = load_plan(entry.path().string(), o);
    EXPECT_GE(plan.runs.size(), 2u) << entry.path();
    EXPECT_FALSE(plan.description.empty()) << entry.path();
  }
  EXPECT_GE(plans, 5);
  // The published recipe, unless told otherwise: 60 epochs, test S9 and S11.
  const Plan t33 = load_plan((dir / "table_3_3.toml").string(), o);
  ASSERT_EQ(t33.runs.size(), 2u);
  EXPECT_EQ(t33.runs[0].config.model.family(), "videopose3d");
  EXPECT_EQ(t33.runs[1].config.model.family(), "gcn_attention");
  EXPECT_EQ(t33.runs[1].label, "GCNAttention");
  EXPECT_EQ(t33.runs[1].config.train.epochs, 60);
  EXPECT_EQ(t33.runs[1].config.data.subjects_test, (std::vector<std::string>{"S9", "S11"}));
  const Plan t34 = load_plan((dir / "table_3_4.toml").string(), o);
  ASSERT_EQ(t34.runs.size(), 4u);
  EXPECT_EQ(t34.runs[1].label, "remove A");
  EXPECT_FALSE(t34.runs[1].config.model.get<models::GcnAttentionOptions>().skeleton);
}

TEST(Plan, SeedsExpandEveryRowAndABaselineNamesARow) {
  PlanDir d;
  const std::string text = std::string(kTwoRuns).replace(0, 0, "seeds = [3, 1]\nbaseline = \"y\"\n");
  const Plan plan = d.load(text);
  EXPECT_EQ(plan.seeds, (std::vector<uint64_t>{3, 1}));
  EXPECT_EQ(plan.baseline, "y");
  const auto jobs = plan_jobs(plan);
  ASSERT_EQ(jobs.size(), 4u);
  EXPECT_EQ(jobs[0].dir, "x/seed_3");
  EXPECT_EQ(jobs[1].dir, "x/seed_1");
  EXPECT_EQ(jobs[2].dir, "y/seed_3");
  EXPECT_EQ(jobs[0].config.train.seed, 3u);
  EXPECT_EQ(jobs[1].config.train.seed, 1u);
  EXPECT_TRUE(jobs[3].seeded);
  // --seeds replaces the plan's.
  PlanOverrides o;
  o.seeds = {7};
  const auto one = plan_jobs(d.load(text, o));
  ASSERT_EQ(one.size(), 2u);
  EXPECT_EQ(one[1].dir, "y/seed_7");
  // Without seeds: one run per row, in DIR/<run>, with the config's seed.
  const auto plain = plan_jobs(d.load(kTwoRuns));
  ASSERT_EQ(plain.size(), 2u);
  EXPECT_EQ(plain[0].dir, "x");
  EXPECT_FALSE(plain[0].seeded);
  // Mistakes, at the plan's line.
  for (const auto& [prefix, expected] : std::vector<std::pair<std::string, std::string>>{
           {"seeds = [1, 1]\n", "plan.toml:1: seeds lists 1 twice"},
           {"seeds = []\n", "plan.toml:1: seeds is empty"},
           {"seeds = [-2]\n", "plan.toml:1: seeds holds -2"},
           {"seeds = \"1,2\"\n", "plan.toml:1: seeds is not an array"},
           {"baseline = \"z\"\n", "plan.toml:1: baseline 'z' is not one of the rows (x, y)"}}) {
    const std::string message = error_of([&] { d.load(prefix + kTwoRuns); });
    EXPECT_NE(message.find(expected), std::string::npos) << message;
  }
}

const char* kSweep =
    "runs = [\"x\", \"y\"]\n"
    "baseline = \"x@model.channels=32,train.lr=0.0005,model.filter_widths=3-3\"\n"
    "[x]\n"
    "config = \"a\"\n"
    "label = \"VP3D\"\n"
    "set = [\"model.channels=8\", \"train.lr=0.1\"]\n"
    "sweep = { \"model.channels\" = [16, 32], \"train.lr\" = [1e-3, 5e-4], \"model.filter_widths\" = [[3, 3]] }\n"  // line 7
    "[y]\n"
    "config = \"b\"\n";

TEST(Plan, SweepsExpandIntoOneRowPerCombinationInAStableOrder) {
  PlanDir d;
  const Plan plan = d.load(kSweep);
  ASSERT_EQ(plan.runs.size(), 5u);  // 2 x 2 x 1 rows of x, then y
  const std::vector<std::string> names{"x@model.channels=16,train.lr=0.001,model.filter_widths=3-3",
                                       "x@model.channels=16,train.lr=0.0005,model.filter_widths=3-3",
                                       "x@model.channels=32,train.lr=0.001,model.filter_widths=3-3",
                                       "x@model.channels=32,train.lr=0.0005,model.filter_widths=3-3", "y"};
  for (size_t i = 0; i < names.size(); ++i) EXPECT_EQ(plan.runs[i].name, names[i]);
  EXPECT_EQ(plan.runs[1].label, "VP3D (model.channels=16, train.lr=0.0005, model.filter_widths=[3, 3])");
  // The sweep comes after the row's set: channels and lr are the sweep's.
  auto value_of = [](const PlanRun& r, const std::string& key) {
    for (const auto& [k, v] : flatten_config(r.config))
      if (k == key) return v;
    return std::string("?");
  };
  EXPECT_EQ(value_of(plan.runs[2], "model.channels"), "32");
  EXPECT_EQ(value_of(plan.runs[3], "model.filter_widths"), "[3, 3]");
  EXPECT_DOUBLE_EQ(plan.runs[1].config.train.lr, 5e-4);
  EXPECT_EQ(plan.runs[3].sweep,
            (std::vector<std::pair<std::string, std::string>>{{"model.channels", "32"}, {"train.lr", "0.0005"},
                                                             {"model.filter_widths", "[3, 3]"}}));
  EXPECT_TRUE(plan.runs[4].sweep.empty());
  // Each row its own directory; with seeds, per seed under it.
  PlanOverrides o;
  o.seeds = {1, 2};
  const auto jobs = plan_jobs(d.load(kSweep, o));
  ASSERT_EQ(jobs.size(), 10u);
  EXPECT_EQ(jobs[3].dir, names[1] + "/seed_2");
  // The command line still comes last.
  PlanOverrides cli;
  cli.sets = {"train.lr=0.25"};
  EXPECT_DOUBLE_EQ(d.load(kSweep, cli).runs[0].config.train.lr, 0.25);
}

TEST(Plan, SweepMistakesNameTheLine) {
  PlanDir d;
  const std::string sweep_line = "sweep = { \"model.channels\" = [16, 32], \"train.lr\" = [1e-3, 5e-4], \"model.filter_widths\" = [[3, 3]] }";
  auto with = [&](const std::string& replacement) {
    std::string text = kSweep;
    return text.replace(text.find(sweep_line), sweep_line.size(), replacement);
  };
  for (const auto& [line, expected] : std::vector<std::pair<std::string, std::string>>{
           // videopose3d has no attention heads: the family's keys are listed.
           {"sweep = { \"model.heads\" = [2, 4] }", "plan.toml:7 (set model.heads=2): unknown key 'heads' in [model]"},
           {"sweep = [1, 2]", "plan.toml:7: sweep must be an inline table"},
           {"sweep = { \"channels\" = [1] }", "plan.toml:7: sweep key 'channels' is not \"table.key\""},
           {"sweep = { \"model.channels\" = 16 }", "plan.toml:7: sweep key 'model.channels' must list its values"},
           {"sweep = { \"model.channels\" = [] }", "plan.toml:7: sweep key 'model.channels' must list its values"},
           {"sweep = { \"model.channels\" = [16, 16] }", "plan.toml:7: sweep key 'model.channels' lists 16 twice"},
           {"sweep = { model.channels = [16] }", "plan.toml:7: 'model' holds a table"},
           {"sweep = { \"model.channels\" = [\"wide\"] }", "plan.toml:7 (set model.channels=\"wide\")"},
           {"sweep = { \"train.epochs\" = [1, 2] }", "share data.*"},
           {"sweep = {}", "plan.toml:7: sweep is empty"}}) {
    const std::string message = error_of([&] { d.load(with(line)); });
    EXPECT_NE(message.find(expected), std::string::npos) << line << "\n" << message;
  }
  // The baseline names a row of the sweep, not the swept run.
  const std::string bad_baseline = error_of([&] {
    std::string text = kSweep;
    d.load(text.replace(text.find("baseline = "), std::string("baseline = \"x@model.channels=32,train.lr=0.0005,model.filter_widths=3-3\"").size(),
                        "baseline = \"x\""));
  });
  EXPECT_NE(bad_baseline.find("a swept run's rows are named run@key=value"), std::string::npos) << bad_baseline;
  // Configs themselves still refuse inline tables.
  d.write("configs/c.toml", "[model]\nfamily = \"videopose3d\"\nextra = { a = 1 }\n");
  const std::string config_error = error_of([&] { d.load("runs = [\"x\"]\n[x]\nconfig = \"c\"\n"); });
  EXPECT_NE(config_error.find("c.toml:3: inline tables ({...}) are not supported"), std::string::npos) << config_error;
}

}  // namespace
}  // namespace liftkit::experiments
