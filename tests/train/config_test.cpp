// Typed configs: defaults are the published recipe, unknown keys list the valid ones, type
// and range errors name the line, --set overrides, and the resolved TOML round-trips. Also
// loads every shipped config in configs/.
#include <gtest/gtest.h>

#include <fmt/format.h>

#include <algorithm>
#include <filesystem>

#include "core/error.h"
#include "train/config.h"

namespace liftkit::train {
namespace {

std::string config_error(const std::string& text, const std::vector<std::string>& overrides = {}) {
  try {
    TomlDocument doc = parse_toml(text, "run.toml");
    for (const auto& o : overrides) apply_toml_override(doc, o);
    config_from_toml(doc);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

RunConfig parse(const std::string& text) { return config_from_toml(parse_toml(text, "run.toml")); }

TEST(Config, DefaultsAreThePublishedRecipe) {
  const RunConfig c = parse("");
  EXPECT_STREQ(c.model.family(), "videopose3d");
  EXPECT_EQ(c.model.get<models::VideoPose3DOptions>().filter_widths, (std::vector<int64_t>{3, 3, 3}));
  EXPECT_EQ(c.model.get<models::VideoPose3DOptions>().channels, 1024);
  EXPECT_DOUBLE_EQ(c.model.get<models::VideoPose3DOptions>().dropout, 0.25);
  EXPECT_EQ(c.train.epochs, 60);
  EXPECT_EQ(c.train.batch_size, 1024);
  EXPECT_DOUBLE_EQ(c.train.lr, 1e-3);
  EXPECT_DOUBLE_EQ(c.train.lr_decay, 0.95);
  EXPECT_TRUE(c.train.amsgrad);
  EXPECT_DOUBLE_EQ(c.train.bn_momentum_start, 0.1);
  EXPECT_DOUBLE_EQ(c.train.bn_momentum_end, 0.001);
  EXPECT_TRUE(c.train.augment_flip);
  EXPECT_EQ(c.data.subjects_train, (std::vector<std::string>{"S1", "S5", "S6", "S7", "S8"}));
  EXPECT_EQ(c.data.subjects_test, (std::vector<std::string>{"S9", "S11"}));
  EXPECT_TRUE(c.data.path.empty());
}

TEST(Config, ReadsEveryTable) {
  const RunConfig c = parse(
      "description = \"tiny\"\n"
      "[model]\nfilter_widths = [3, 5]\nchannels = 64\ndropout = 0\ncausal = true\n"
      "[data]\npath = \"h36m.h5\"\nsubjects_train = [\"S1\"]\nsubjects_test = [\"S9\"]\n"
      "actions = [\"Walk\"]\ndownsample = 2\nsubset = 0.5\n"
      "[synth]\nsubjects = [\"S1\", \"S9\"]\nframes = 100\nseed = 7\nnoise_px = 1.5\nfps = 25\n"
      "[train]\nepochs = 3\nbatch_size = 256\nlr = 2e-3\nlr_decay = 0.9\namsgrad = false\n"
      "bn_momentum_start = 0.2\nbn_momentum_end = 0.01\naugment_flip = false\nseed = 99\n"
      "checkpoint_every = 2\n");
  EXPECT_EQ(c.description, "tiny");
  EXPECT_EQ(c.model.get<models::VideoPose3DOptions>().filter_widths, (std::vector<int64_t>{3, 5}));
  EXPECT_EQ(c.model.get<models::VideoPose3DOptions>().channels, 64);
  EXPECT_DOUBLE_EQ(c.model.get<models::VideoPose3DOptions>().dropout, 0.0);  // an integer where a float is expected
  EXPECT_TRUE(c.model.get<models::VideoPose3DOptions>().causal);
  EXPECT_EQ(c.data.path, "h36m.h5");
  EXPECT_EQ(c.data.actions, (std::vector<std::string>{"Walk"}));
  EXPECT_EQ(c.data.downsample, 2);
  EXPECT_DOUBLE_EQ(c.data.subset, 0.5);
  EXPECT_EQ(c.data.synth.subjects, (std::vector<std::string>{"S1", "S9"}));
  EXPECT_EQ(c.data.synth.frames, 100);
  EXPECT_EQ(c.data.synth.seed, 7u);
  EXPECT_DOUBLE_EQ(c.data.synth.noise_px, 1.5);
  EXPECT_DOUBLE_EQ(c.data.synth.fps, 25.0);
  EXPECT_EQ(c.train.epochs, 3);
  EXPECT_EQ(c.train.batch_size, 256);
  EXPECT_DOUBLE_EQ(c.train.lr, 2e-3);
  EXPECT_DOUBLE_EQ(c.train.lr_decay, 0.9);
  EXPECT_FALSE(c.train.amsgrad);
  EXPECT_DOUBLE_EQ(c.train.bn_momentum_start, 0.2);
  EXPECT_DOUBLE_EQ(c.train.bn_momentum_end, 0.01);
  EXPECT_FALSE(c.train.augment_flip);
  EXPECT_EQ(c.train.seed, 99u);
  EXPECT_EQ(c.train.checkpoint_every, 2);
}

TEST(Config, UnknownKeysListTheValidOnes) {
  const std::string m = config_error("[train]\nepochs = 3\nepoch = 4\n");
  EXPECT_NE(m.find("run.toml:3: unknown key 'epoch' in [train]; valid keys: epochs, batch_size, lr, "
                   "lr_decay, amsgrad, bn_momentum_start, bn_momentum_end, augment_flip, seed, "
                   "checkpoint_every"),
            std::string::npos)
      << m;
  const std::string root = config_error("epochs = 3\n");
  EXPECT_NE(root.find("run.toml:1: unknown key 'epochs' in the top level; valid keys: description"),
            std::string::npos)
      << root;
  const std::string table = config_error("[optim]\n");
  EXPECT_NE(table.find("run.toml:1: unknown table [optim]; valid tables: model, data, synth, train"),
            std::string::npos)
      << table;
  // Typed on the command line: a usage error (exit 2); in a file: a data error (exit 1).
  TomlDocument from_set = parse_toml("", "run.toml");
  apply_toml_override(from_set, "train.learning_rate=1");
  EXPECT_THROW(config_from_toml(from_set), UsageError);
  try {
    config_from_toml(parse_toml("[train]\nlearning_rate = 1\n", "run.toml"));
  } catch (const UsageError&) {
    ADD_FAILURE() << "a file's mistake is not a usage error";
  } catch (const Error&) {
  }
  const std::string set = config_error("", {"train.learning_rate=1"});
  EXPECT_NE(set.find("--set train.learning_rate=1: unknown key 'learning_rate' in [train]"),
            std::string::npos)
      << set;
}

TEST(Config, TypeAndRangeErrorsNameTheLine) {
  struct Case {
    std::string text, expected;
  };
  const std::vector<Case> cases{
      {"[train]\n\nepochs = \"ten\"\n", "run.toml:3: train.epochs must be an integer, got string \"ten\""},
      {"[train]\nepochs = 2.0\n", "run.toml:2: train.epochs must be an integer, got float 2.0"},
      {"[train]\nepochs = 0\n", "run.toml:2: train.epochs must be >= 1, got 0"},
      {"[train]\nlr = -1e-3\n", "run.toml:2: train.lr must be > 0"},
      {"[train]\nlr_decay = 1.5\n", "train.lr_decay must be in (0, 1]"},
      {"[train]\nseed = -1\n", "run.toml:2: train.seed must be >= 0"},
      {"[train]\namsgrad = 1\n", "train.amsgrad must be a boolean, got integer 1"},
      {"[model]\nfilter_widths = [3, 4]\n", "run.toml:2: model.filter_widths must be odd and in [1, 243]"},
      {"[model]\nfilter_widths = []\n", "model.filter_widths must not be empty"},
      {"[model]\nfilter_widths = [3, \"5\"]\n", "run.toml:2: model.filter_widths must be an integer in each item, got string \"5\""},
      {"[model]\nfamily = \"transformer\"\n", "run.toml:2: model.family 'transformer' is not a known family"},
      {"[model]\ndropout = 1.0\n", "model.dropout must be in [0, 1)"},
      {"[model]\nchannels = 0\n", "model.channels must be >= 1"},
      {"[data]\nsubjects_train = []\n", "data.subjects_train must name at least one subject"},
      {"[data]\nsubjects_test = [\"S1\"]\n", "data.subjects_test shares 'S1' with data.subjects_train"},
      {"[data]\nsubjects_test = [\"S9\", \"S9\"]\n", "data.subjects_test lists 'S9' twice"},
      {"[data]\nsubset = 0\n", "data.subset must be in (0, 1]"},
      {"[data]\ndownsample = 0\n", "data.downsample must be >= 1"},
      {"[data]\npath = 3\n", "data.path must be a string, got integer 3"},
      {"[synth]\nframes = 0\n", "synth.frames must be >= 1"},
      {"[synth]\nnoise_px = -1\n", "synth.noise_px must be >= 0"},
      {"[synth]\n\nsubjects = [\"S1\", \"S99\"]\n",
       "run.toml:3: synth.subjects names 'S99', which is not a Human3.6M subject (the synthetic subjects are S1, "},
  };
  for (const auto& c : cases) {
    const std::string m = config_error(c.text);
    EXPECT_NE(m.find(c.expected), std::string::npos)
        << "input: " << c.text << "\nmessage: " << m << "\nexpected to contain: " << c.expected;
  }
  const std::string set = config_error("[train]\nepochs = 3\n", {"train.epochs=0"});
  EXPECT_NE(set.find("--set train.epochs=0: train.epochs must be >= 1"), std::string::npos) << set;
}

TEST(Config, OverridesWin) {
  TomlDocument doc = parse_toml("[train]\nepochs = 60\nlr = 1e-3\n", "run.toml");
  apply_toml_override(doc, "train.epochs=5");
  apply_toml_override(doc, "model.channels=128");
  apply_toml_override(doc, "data.subjects_test=[\"S11\"]");
  const RunConfig c = config_from_toml(doc);
  EXPECT_EQ(c.train.epochs, 5);
  EXPECT_DOUBLE_EQ(c.train.lr, 1e-3);
  EXPECT_EQ(c.model.get<models::VideoPose3DOptions>().channels, 128);
  EXPECT_EQ(c.data.subjects_test, (std::vector<std::string>{"S11"}));
}

TEST(Config, ResolvedTomlRoundTrips) {
  RunConfig c = parse("");
  c.description = "round \"trip\"";
  c.model.get<models::VideoPose3DOptions>().filter_widths = {3, 3, 5};
  c.model.get<models::VideoPose3DOptions>().channels = 96;
  c.model.get<models::VideoPose3DOptions>().dropout = 0.1;
  c.model.get<models::VideoPose3DOptions>().causal = true;
  c.data.path = "dir/h36m.h5";
  c.data.actions = {"Walking", "Eating"};
  c.data.subset = 1.0 / 3.0;
  c.data.synth.subjects = {"S1", "S9"};
  c.data.synth.noise_px = 0.7;
  c.train.lr = 7e-4;
  c.train.lr_decay = 0.97;
  c.train.seed = 4321;
  c.train.checkpoint_every = 10;
  const std::string text = config_to_toml(c);
  const RunConfig back = config_from_toml(parse_toml(text, "resolved.toml"));
  EXPECT_EQ(config_to_toml(back), text);
  EXPECT_EQ(back.description, c.description);
  EXPECT_EQ(back.model.get<models::VideoPose3DOptions>().filter_widths, c.model.get<models::VideoPose3DOptions>().filter_widths);
  EXPECT_EQ(back.model.get<models::VideoPose3DOptions>().causal, true);
  EXPECT_EQ(back.data.subset, c.data.subset);  // exact: floats are written to round-trip
  EXPECT_EQ(back.data.actions, c.data.actions);
  EXPECT_EQ(back.data.synth.subjects, c.data.synth.subjects);
  EXPECT_EQ(back.train.lr, c.train.lr);
  EXPECT_EQ(back.train.seed, c.train.seed);
}

// [model] holds exactly its family's keys (models/options.h): the valid-key list is the
// family's, and every key can be set from a file or with --set.
// The typed comparison behind resume's refusals: every differing key, in config.toml's
// order, with values as TOML writes them; another family is one difference, not a field list.
TEST(Config, DifferencesNameEveryChangedKeyInOrder) {
  RunConfig a, b;
  EXPECT_TRUE(config_differences(a, b).empty());
  b.description = "other";
  b.model.get<models::VideoPose3DOptions>().channels = 64;
  b.data.downsample = 2;
  b.data.subjects_test = {"S11"};
  b.data.synth.noise_px = 1.5;
  b.train.lr = 0.01;
  b.train.precision = "bf16";
  std::vector<std::string> keys, values;
  for (const ConfigDifference& d : config_differences(a, b)) {
    keys.push_back(d.key);
    values.push_back(d.before + " -> " + d.after);
  }
  EXPECT_EQ(keys, (std::vector<std::string>{"description", "model.channels", "data.subjects_test", "data.downsample",
                                            "synth.noise_px", "train.lr", "train.precision"}));
  EXPECT_EQ(values[1], "1024 -> 64");
  EXPECT_EQ(values[2], "[\"S9\", \"S11\"] -> [\"S11\"]");
  EXPECT_EQ(values[3], "1 -> 2");
  EXPECT_EQ(values[6], "\"fp32\" -> \"bf16\"");

  RunConfig c;
  c.model.options = models::default_options("gcn_attention");
  const auto family = config_differences(a, c);
  ASSERT_EQ(family.size(), 1u);
  EXPECT_EQ(family[0].key, "model.family");
  EXPECT_EQ(family[0].before + " -> " + family[0].after, "\"videopose3d\" -> \"gcn_attention\"");
}

TEST(Config, ModelKeysAreTheFamilysOwn) {
  const std::string wrong = config_error("[model]\nfamily = \"gcn_attention\"\nfilter_widths = [3, 3]\n");
  EXPECT_NE(wrong.find("run.toml:3: unknown key 'filter_widths' in [model]; valid keys: family, channels, "
                       "dropout, skeleton, intrinsic, attention, negative_slope, intrinsic_init"),
            std::string::npos)
      << wrong;
  const std::string unknown = config_error("[model]\nfamily = \"gcn\"\n");
  EXPECT_NE(unknown.find("run.toml:2: model.family 'gcn' is not a known family; known families: "
                         "videopose3d, graph_attention, gcn_attention"),
            std::string::npos)
      << unknown;
  for (const std::string& family : models::model_families()) {
    // Flip every field away from its default through --set, read it back, write it out.
    TomlDocument doc = parse_toml("[model]\nfamily = \"" + family + "\"\n", "run.toml");
    RunConfig defaults = config_from_toml(doc);
    std::vector<std::string> changed;
    models::for_each_field(defaults.model.options, [&](const char* key, const auto& value, const char*, auto) {
      using T = std::decay_t<decltype(value)>;
      std::string v;
      if constexpr (std::is_same_v<T, bool>) v = value ? "false" : "true";
      else if constexpr (std::is_same_v<T, int64_t>) v = std::to_string(value * 2);
      else if constexpr (std::is_same_v<T, double>) v = fmt::format("{}", value / 2 + 0.01);
      else v = "[3, 5, 3]";
      if (std::string(key) == "attention_layers") v = "[1]";
      if (std::string(key) == "modulation_blocks") v = "3";  // a block count, at most 8
      changed.push_back(std::string(key) + "=" + v);
      apply_toml_override(doc, "model." + changed.back());
    });
    const RunConfig c = config_from_toml(doc);
    const auto fields = models::describe_fields(c.model.options);
    ASSERT_EQ(fields.size(), changed.size()) << family;
    for (size_t i = 0; i < fields.size(); ++i) {
      std::string want = changed[i];
      want.erase(std::remove(want.begin(), want.end(), ' '), want.end());
      EXPECT_EQ(fields[i], want) << family;
    }
    EXPECT_TRUE(c.model != defaults.model) << family;
    const RunConfig back = config_from_toml(parse_toml(config_to_toml(c), "resolved.toml"));
    EXPECT_TRUE(back.model == c.model) << family;
  }
}

TEST(Config, ShippedConfigsLoad) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::path(LIFTKIT_SOURCE_DIR) / "configs";
  int count = 0;
  for (const auto& entry : fs::directory_iterator(dir)) {
    if (entry.path().extension() != ".toml") continue;
    ++count;
    EXPECT_NO_THROW(load_config(entry.path().string(), {})) << entry.path();
  }
  EXPECT_GE(count, 5);
  const RunConfig r243 = load_config((dir / "videopose3d_243f.toml").string(), {});
  EXPECT_EQ(r243.model.get<models::VideoPose3DOptions>().filter_widths, (std::vector<int64_t>{3, 3, 3, 3, 3}));
  const RunConfig causal = load_config((dir / "videopose3d_243f_causal.toml").string(), {});
  EXPECT_TRUE(causal.model.get<models::VideoPose3DOptions>().causal);
  const RunConfig r81 = load_config((dir / "videopose3d_81f.toml").string(), {});
  EXPECT_EQ(r81.model.get<models::VideoPose3DOptions>().filter_widths, (std::vector<int64_t>{3, 3, 3, 3}));
}

}  // namespace
}  // namespace liftkit::train
