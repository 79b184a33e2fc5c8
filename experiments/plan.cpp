// Plan files -> resolved run configs (see plan.h). Every problem names the plan's file:line;
// a plan's overrides keep that origin all the way into the config reader's messages.
#include "experiments/plan.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <filesystem>
#include <map>

#include "core/error.h"
#include "train/model_table.h"
#include "train/toml.h"

namespace liftkit::experiments {
namespace {

namespace fs = std::filesystem;
using train::TomlEntry;
using train::TomlTable;
using train::TomlValue;

const std::vector<std::string> kRootKeys{"description", "runs", "seeds", "baseline"};
const std::vector<std::string> kSharedKeys{"set"};
const std::vector<std::string> kRunKeys{"config", "label", "set", "sweep"};

[[noreturn]] void fail(const std::string& where, const std::string& what) {
  throw Error(where + ": " + what);
}

void check_keys(const TomlTable& table, const std::vector<std::string>& valid, const std::string& what) {
  for (const auto& e : table.entries)
    if (std::find(valid.begin(), valid.end(), e.key) == valid.end())
      fail(e.origin,
           fmt::format("unknown key '{}' in {}; valid keys: {}", e.key, what, fmt::join(valid, ", ")));
}

std::string string_of(const TomlEntry& e) {
  if (e.value.kind != TomlValue::Kind::String)
    fail(e.origin, fmt::format("{} must be a string, got {}", e.key, train::kind_name(e.value.kind)));
  return e.value.string;
}

// A label or description: one line of text for the tables (a newline would end a markdown
// row, a tab or escape code would garble a terminal).
std::string text_of(const TomlEntry& e) {
  const std::string s = string_of(e);
  for (size_t i = 0; i < s.size(); ++i) {
    const unsigned char c = static_cast<unsigned char>(s[i]);
    if (c < 0x20 || c == 0x7f)
      fail(e.origin, fmt::format("{} holds a control character (0x{:02X} at byte {}); expected one line of "
                                 "printable text",
                                 e.key, static_cast<unsigned>(c), i + 1));
  }
  return s;
}

std::vector<std::string> strings_of(const TomlEntry& e, const char* example) {
  const auto bad = [&] {
    fail(e.origin, fmt::format("{} must be an array of strings, e.g. {}", e.key, example));
  };
  if (e.value.kind != TomlValue::Kind::Array) bad();
  std::vector<std::string> out;
  for (const auto& item : e.value.array) {
    if (item.kind != TomlValue::Kind::String) bad();
    out.push_back(item.string);
  }
  return out;
}

// Run names become directory names: keep them to what a bare TOML key allows.
bool is_run_name(const std::string& s) {
  return !s.empty() && std::all_of(s.begin(), s.end(), [](char c) {
    return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '-';
  });
}

// apply_toml_override, with the plan's file:line as the origin of what it sets, so that an
// unknown key or bad value in a plan's `set` is reported there (and as a data error).
void apply_plan_override(train::TomlDocument& doc, const std::string& assignment, const std::string& where) {
  const std::string cli_origin = "--set " + assignment;
  try {
    train::apply_toml_override(doc, assignment);
  } catch (const Error& e) {
    std::string message = e.what();
    if (message.rfind(cli_origin, 0) == 0) message = assignment + message.substr(cli_origin.size());
    fail(where, message);
  }
  const std::string origin = where + " (set " + assignment + ")";
  for (auto& t : doc.tables) {
    if (t.origin == cli_origin) t.origin = origin;
    for (auto& e : t.entries)
      if (e.origin == cli_origin) e.origin = origin;
  }
}

// A shipped name first (configs_dir/NAME[.toml]), then a path relative to the plan, then
// one relative to the working directory.
std::string resolve_config(const TomlEntry& entry, const std::string& plan_dir,
                           const std::string& configs_dir) {
  const std::string name = string_of(entry);
  std::error_code ec;
  std::vector<fs::path> candidates;
  if (name.find('/') == std::string::npos && !configs_dir.empty())
    candidates = {fs::path(configs_dir) / name, fs::path(configs_dir) / (name + ".toml")};
  if (!name.empty() && name[0] != '/') candidates.push_back(fs::path(plan_dir) / name);
  for (const auto& c : candidates)
    if (fs::is_regular_file(c, ec)) return c.lexically_normal().string();
  try {
    return train::resolve_config_path(name, configs_dir);
  } catch (const UsageError& e) {
    fail(entry.origin, std::string("config ") + e.what());
  }
}

// Keys every run of a plan must agree on: one table compares like with like. synth.* only
// matters without a data file. data.subjects_unlabeled may differ: which 2D-only subjects a
// run adds is what a semi-supervised plan compares (the labelled and test data stay shared).
bool is_shared_key(const std::string& key, bool synthetic) {
  if (key == "data.subjects_unlabeled") return false;
  return key.rfind("data.", 0) == 0 || (synthetic && key.rfind("synth.", 0) == 0) || key == "train.seed" ||
         key == "train.epochs";
}

void check_runs_agree(const Plan& plan) {
  if (plan.runs.empty()) return;
  const PlanRun& first = plan.runs.front();
  std::map<std::string, std::string> reference;
  for (auto& [key, value] : flatten_config(first.config)) reference[key] = value;
  for (size_t i = 1; i < plan.runs.size(); ++i) {
    const PlanRun& run = plan.runs[i];
    for (const auto& [key, value] : flatten_config(run.config)) {
      if (!is_shared_key(key, first.config.data.path.empty()) || reference[key] == value) continue;
      fail(run.origin, fmt::format("run '{}' has {} = {} but run '{}' ({}) has {}; the runs of a plan "
                                   "share data.* (data.subjects_unlabeled aside), synth.*, train.seed and train.epochs (set them in "
                                   "[shared] or with --set)",
                                   run.name, key, value, first.name, first.origin, reference[key]));
    }
  }
}


// One key of a row's sweep: "table.key" and the values it takes, in the plan's order.
struct SweepKey {
  std::string key;
  std::vector<train::TomlValue> values;
};

// sweep = { "model.channels" = [256, 512], "train.lr" = [1e-3, 5e-4] }
std::vector<SweepKey> sweep_of(const TomlEntry& e) {
  const char* example = "sweep = { \"model.channels\" = [256, 512], \"train.lr\" = [1e-3, 5e-4] }";
  if (e.value.kind != TomlValue::Kind::Table)
    fail(e.origin, fmt::format("sweep must be an inline table of \"table.key\" = [values], e.g. {}", example));
  if (e.value.table_keys.empty()) fail(e.origin, fmt::format("sweep is empty; e.g. {}", example));
  std::vector<SweepKey> out;
  for (size_t i = 0; i < e.value.table_keys.size(); ++i) {
    const std::string& key = e.value.table_keys[i];
    const TomlValue& values = e.value.array[i];
    const size_t dot = key.find('.');
    if (dot == std::string::npos || dot == 0 || dot + 1 == key.size() || key.find('.', dot + 1) != std::string::npos)
      fail(e.origin, fmt::format("sweep key '{}' is not \"table.key\" (e.g. \"model.channels\")", key));
    if (values.kind != TomlValue::Kind::Array || values.array.empty())
      fail(e.origin, fmt::format("sweep key '{}' must list its values in a non-empty array, e.g. {}", key, example));
    for (size_t a = 0; a < values.array.size(); ++a)
      for (size_t b = 0; b < a; ++b)
        if (train::format_toml_value(values.array[a]) == train::format_toml_value(values.array[b]))
          fail(e.origin, fmt::format("sweep key '{}' lists {} twice", key, train::format_toml_value(values.array[a])));
    out.push_back({key, values.array});
  }
  return out;
}

// A value as a row name shows it: strings without quotes, arrays as 3-3-3, and anything a
// directory name should not hold as '_'.
std::string name_text(const TomlValue& v) {
  const std::string text = v.kind == TomlValue::Kind::String ? v.string : train::format_toml_value(v);
  std::string out;
  for (char c : text) {
    if (c == ' ' || c == '[' || c == ']') continue;
    if (c == ',') out += '-';
    else if ((c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '.' || c == '_' ||
             c == '+' || c == '-')
      out += c;
    else
      out += '_';
  }
  return out.empty() ? "_" : out;
}

// Every combination of the sweep's values: the first key varies slowest.
std::vector<std::vector<std::pair<std::string, const TomlValue*>>> combinations(const std::vector<SweepKey>& sweep) {
  std::vector<std::vector<std::pair<std::string, const TomlValue*>>> out{{}};
  for (const SweepKey& k : sweep) {
    std::vector<std::vector<std::pair<std::string, const TomlValue*>>> next;
    for (const auto& partial : out)
      for (const auto& v : k.values) {
        next.push_back(partial);
        next.back().emplace_back(k.key, &v);
      }
    out = std::move(next);
  }
  return out;
}

}  // namespace

std::vector<std::pair<std::string, std::string>> flatten_config(const train::RunConfig& config) {
  const train::TomlDocument doc = train::parse_toml(train::config_to_toml(config), "resolved config");
  std::vector<std::pair<std::string, std::string>> out;
  for (const auto& t : doc.tables)
    for (const auto& e : t.entries)
      out.emplace_back(t.name.empty() ? e.key : t.name + "." + e.key, train::format_toml_value(e.value));
  return out;
}

namespace {

// seeds = [1, 2, 3]: distinct non-negative integers, at least one.
std::vector<uint64_t> seeds_of(const TomlEntry& e) {
  const auto bad = [&](const std::string& why) {
    fail(e.origin, fmt::format("seeds {}; expected distinct non-negative integers, e.g. seeds = [1, 2, 3]", why));
  };
  if (e.value.kind != TomlValue::Kind::Array) bad("is not an array");
  std::vector<uint64_t> out;
  for (const auto& item : e.value.array) {
    if (item.kind != TomlValue::Kind::Integer || item.integer < 0)
      bad("holds " + train::format_toml_value(item));
    const uint64_t s = static_cast<uint64_t>(item.integer);
    if (std::find(out.begin(), out.end(), s) != out.end()) bad(fmt::format("lists {} twice", s));
    out.push_back(s);
  }
  if (out.empty()) bad("is empty");
  return out;
}

}  // namespace

std::vector<PlanJob> plan_jobs(const Plan& plan) {
  std::vector<PlanJob> jobs;
  for (const PlanRun& row : plan.runs) {
    if (plan.seeds.empty()) {
      jobs.push_back({&row, false, row.config.train.seed, row.name, row.config});
      continue;
    }
    for (uint64_t s : plan.seeds) {
      PlanJob job{&row, true, s, fmt::format("{}/seed_{}", row.name, s), row.config};
      job.config.train.seed = s;
      jobs.push_back(std::move(job));
    }
  }
  return jobs;
}

Plan load_plan(const std::string& path, const PlanOverrides& overrides) {
  const train::TomlDocument doc = train::read_toml_file(path, /*inline_tables=*/true);
  Plan plan;
  plan.path = path;
  const TomlTable& root = doc.tables.at(0);
  check_keys(root, kRootKeys, "the plan's top level");
  if (const TomlEntry* e = root.find("description")) plan.description = text_of(*e);
  const TomlEntry* runs_entry = root.find("runs");
  if (!runs_entry)
    fail(path, "no runs; expected a top-level runs = [\"name\", ...] naming one [name] table per run");
  const std::vector<std::string> names = strings_of(*runs_entry, "runs = [\"vp3d\", \"gcn\"]");
  if (names.empty()) fail(runs_entry->origin, "runs is empty; expected at least one run name");
  for (size_t i = 0; i < names.size(); ++i) {
    if (!is_run_name(names[i]) || names[i] == "shared")
      fail(runs_entry->origin, fmt::format("'{}' is not a valid run name: expected letters, digits, '_' "
                                           "and '-' (and not 'shared')", names[i]));
    const auto previous = names.begin() + static_cast<std::ptrdiff_t>(i);
    if (std::find(names.begin(), previous, names[i]) != previous)
      fail(runs_entry->origin, fmt::format("run '{}' is listed twice", names[i]));
    if (!doc.find(names[i]))
      fail(runs_entry->origin, fmt::format("run '{}' has no [{}] table with its config", names[i], names[i]));
  }
  for (size_t i = 1; i < doc.tables.size(); ++i) {
    const TomlTable& t = doc.tables[i];
    if (t.name != "shared" && std::find(names.begin(), names.end(), t.name) == names.end())
      fail(t.origin, fmt::format("table [{}] is neither [shared] nor a run listed in runs ({}); valid "
                                 "tables: shared, {}", t.name, runs_entry->origin, fmt::join(names, ", ")));
  }

  std::vector<std::string> shared_sets;
  std::string shared_origin;
  if (const TomlTable* shared = doc.find("shared")) {
    check_keys(*shared, kSharedKeys, "[shared]");
    if (const TomlEntry* e = shared->find("set")) {
      shared_sets = strings_of(*e, "set = [\"train.epochs=60\"]");
      shared_origin = e->origin;
    }
  }
  std::string configs_dir = overrides.configs_dir;
  if (configs_dir.empty()) {
    try {
      configs_dir = train::find_configs_dir();
    } catch (const Error&) {
      // No shipped configs: bare names fail with a clear message in resolve_config.
    }
  }
  const std::string plan_dir = fs::path(path).parent_path().string();

  for (const auto& name : names) {
    const TomlTable& t = *doc.find(name);
    check_keys(t, kRunKeys, "[" + name + "]");
    PlanRun run;
    run.name = name;
    run.origin = t.origin;
    run.label = name;
    if (const TomlEntry* e = t.find("label")) run.label = text_of(*e);
    const TomlEntry* config = t.find("config");
    if (!config) fail(t.origin, fmt::format("[{}] has no config; expected config = \"videopose3d_27f\" (a "
                                            "shipped name) or a config file's path", name));
    run.config_path = resolve_config(*config, plan_dir, configs_dir);

    train::TomlDocument config_doc = train::read_toml_file(run.config_path);
    for (const auto& s : shared_sets) apply_plan_override(config_doc, s, shared_origin);
    if (const TomlEntry* e = t.find("set"))
      for (const auto& s : strings_of(*e, "set = [\"model.channels=512\"]"))
        apply_plan_override(config_doc, s, e->origin);
    const TomlEntry* sweep_entry = t.find("sweep");
    const std::vector<SweepKey> sweep = sweep_entry ? sweep_of(*sweep_entry) : std::vector<SweepKey>{};
    // A sweep: one row per combination, after the row's own `set`, before the command line's.
    for (const auto& combination : combinations(sweep)) {
      PlanRun row = run;
      train::TomlDocument row_doc = config_doc;
      std::vector<std::string> names_part, labels_part;
      for (const auto& [key, value] : combination) {
        apply_plan_override(row_doc, key + "=" + train::format_toml_value(*value), sweep_entry->origin);
        row.sweep.emplace_back(key, train::format_toml_value(*value));
        names_part.push_back(key + "=" + name_text(*value));
        labels_part.push_back(key + "=" + train::format_toml_value(*value));
      }
      if (!combination.empty()) {
        row.name = fmt::format("{}@{}", name, fmt::join(names_part, ","));
        row.label = fmt::format("{} ({})", run.label, fmt::join(labels_part, ", "));
        for (const PlanRun& other : plan.runs)
          if (other.name == row.name)
            fail(sweep_entry->origin, fmt::format("two rows of the sweep are both named '{}'", row.name));
      }
      for (const auto& s : overrides.sets) train::apply_toml_override(row_doc, s);
      row.config = train::config_from_toml(row_doc);
      if (!overrides.data_path.empty()) row.config.data.path = overrides.data_path;
      plan.runs.push_back(std::move(row));
    }
  }
  check_runs_agree(plan);
  if (const TomlEntry* e = root.find("seeds")) plan.seeds = seeds_of(*e);
  if (!overrides.seeds.empty()) plan.seeds = overrides.seeds;
  if (const TomlEntry* e = root.find("baseline")) {
    plan.baseline = string_of(*e);
    std::vector<std::string> rows;
    for (const PlanRun& r : plan.runs) rows.push_back(r.name);
    if (std::find(rows.begin(), rows.end(), plan.baseline) == rows.end())
      fail(e->origin, fmt::format("baseline '{}' is not one of the rows ({}){}", plan.baseline, fmt::join(rows, ", "),
                                  std::find(names.begin(), names.end(), plan.baseline) != names.end()
                                      ? "; a swept run's rows are named run@key=value,..."
                                      : ""));
  }
  return plan;
}

}  // namespace liftkit::experiments
