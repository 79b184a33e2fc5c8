// TOML document -> RunConfig with type and range checks, and RunConfig -> TOML. Each
// table's valid keys are exactly the keys its reader asks for, so the list in an
// "unknown key" message can never drift from the code.
#include "train/config.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <map>
#include <sstream>

#include "core/error.h"
#include "data/h36m.h"
#include "data/text.h"

namespace liftkit::train {
namespace {

// A bad value typed on the command line is a usage error (exit 2); one in a file is not.
[[noreturn]] void raise(const std::string& origin, const std::string& message) {
  if (origin.rfind("--set ", 0) == 0) throw UsageError(origin + ": " + message);
  throw Error(origin + ": " + message);
}

// Reads typed keys of one table and remembers which keys exist, for finish().
class TableReader {
 public:
  TableReader(const TomlDocument& doc, std::string name)
      : doc_(doc), table_(doc.find(name)), name_(std::move(name)) {}

  void read(const char* key, std::string& out) {
    if (const TomlEntry* e = entry(key)) out = expect(*e, e->value, TomlValue::Kind::String).string;
  }
  void read(const char* key, bool& out) {
    if (const TomlEntry* e = entry(key)) out = expect(*e, e->value, TomlValue::Kind::Boolean).boolean;
  }
  void read(const char* key, int64_t& out) {
    if (const TomlEntry* e = entry(key)) out = expect(*e, e->value, TomlValue::Kind::Integer).integer;
  }
  void read(const char* key, int& out) {
    int64_t v = out;
    read(key, v);
    if (v < INT32_MIN || v > INT32_MAX) fail(key, "is out of range: " + std::to_string(v));
    out = static_cast<int>(v);
  }
  void read(const char* key, uint64_t& out) {
    int64_t v = static_cast<int64_t>(out);
    read(key, v);
    if (v < 0) fail(key, "must be >= 0, got " + std::to_string(v));
    out = static_cast<uint64_t>(v);
  }
  // Integers are accepted where a float is expected ("lr = 1" means 1.0).
  void read(const char* key, double& out) {
    if (const TomlEntry* e = entry(key)) out = as_float(*e, e->value);
  }
  void read(const char* key, std::vector<std::string>& out) {
    if (const TomlEntry* e = entry(key)) {
      out.clear();
      for (const auto& item : expect(*e, e->value, TomlValue::Kind::Array).array)
        out.push_back(expect(*e, item, TomlValue::Kind::String).string);
    }
  }
  void read(const char* key, std::vector<int64_t>& out) {
    if (const TomlEntry* e = entry(key)) {
      out.clear();
      for (const auto& item : expect(*e, e->value, TomlValue::Kind::Array).array)
        out.push_back(expect(*e, item, TomlValue::Kind::Integer).integer);
    }
  }

  // Throws for a value out of range: "<origin>: [train] epochs must be >= 1, got 0".
  [[noreturn]] void fail(const char* key, const std::string& what) const {
    const TomlEntry* e = table_ ? table_->find(key) : nullptr;
    const std::string where = e ? e->origin : doc_.source;
    raise(where, qualified(key) + " " + what);
  }
  void check(bool ok, const char* key, const std::string& what) const {
    if (!ok) fail(key, what);
  }

  // Every key in the table must have been read.
  void finish() const {
    if (!table_) return;
    for (const auto& e : table_->entries) {
      if (std::find(known_.begin(), known_.end(), e.key) == known_.end()) {
        raise(e.origin, "unknown key '" + e.key + "' in " + table_label() + "; valid keys: " + fmt::format("{}", fmt::join(known_, ", ")));
      }
    }
  }

 private:
  const TomlDocument& doc_;
  const TomlTable* table_;
  std::string name_;
  std::vector<std::string> known_;

  std::string table_label() const { return name_.empty() ? "the top level" : "[" + name_ + "]"; }
  std::string qualified(const char* key) const { return name_.empty() ? key : name_ + "." + key; }

  const TomlEntry* entry(const char* key) {
    known_.push_back(key);
    return table_ ? table_->find(key) : nullptr;
  }
  const TomlValue& expect(const TomlEntry& e, const TomlValue& v, TomlValue::Kind kind) const {
    if (v.kind != kind) {
      const bool vowel = kind == TomlValue::Kind::Array || kind == TomlValue::Kind::Integer;
      raise(e.origin, qualified(e.key.c_str()) + " must be " + (vowel ? "an " : "a ") + kind_name(kind) +
                          (&v == &e.value ? "" : " in each item") + ", got " + kind_name(v.kind) + " " +
                          format_toml_value(v));
    }
    return v;
  }
  double as_float(const TomlEntry& e, const TomlValue& v) const {
    if (v.kind == TomlValue::Kind::Integer) return static_cast<double>(v.integer);
    return expect(e, v, TomlValue::Kind::Float).floating;
  }
};

const std::vector<std::string> kTables{"model", "data", "synth", "train"};

void check_subjects(const TableReader& r, const char* key, const std::vector<std::string>& subjects,
                    bool allow_empty) {
  r.check(allow_empty || !subjects.empty(), key, "must name at least one subject");
  for (size_t i = 0; i < subjects.size(); ++i) {
    r.check(!subjects[i].empty(), key, "has an empty subject name");
    for (size_t j = 0; j < i; ++j)
      r.check(subjects[i] != subjects[j], key, "lists '" + subjects[i] + "' twice");
  }
}

}  // namespace

RunConfig config_from_toml(const TomlDocument& doc) {
  for (const auto& t : doc.tables) {
    if (!t.name.empty() && std::find(kTables.begin(), kTables.end(), t.name) == kTables.end())
      raise(t.origin, "unknown table [" + t.name + "]; valid tables: " + fmt::format("{}", fmt::join(kTables, ", ")));
  }
  RunConfig cfg;

  TableReader root(doc, "");
  root.read("description", cfg.description);
  root.finish();

  // [model]: the family first, then exactly that family's fields (models/options.h).
  TableReader model(doc, "model");
  models::ModelConfig& m = cfg.model;
  std::string family = m.family();
  model.read("family", family);
  try {
    m.options = models::default_options(family);
  } catch (const UsageError& e) {
    model.fail("family", fmt::format("'{}' is not a known family; known families: {}", family,
                                     fmt::join(models::model_families(), ", ")));
  }
  models::for_each_field(m.options, [&](const char* key, auto& value, const char*, auto) {
    model.read(key, value);
  });
  model.finish();
  // The model library owns what a valid config is; here it gets the key's file:line.
  if (auto problem = models::find_options_problem(m.options)) model.fail(problem->key.c_str(), problem->message);

  TableReader data(doc, "data");
  DataConfig& d = cfg.data;
  data.read("path", d.path);
  data.read("subjects_train", d.subjects_train);
  data.read("subjects_test", d.subjects_test);
  data.read("actions", d.actions);
  data.read("downsample", d.downsample);
  data.read("subset", d.subset);
  data.finish();
  check_subjects(data, "subjects_train", d.subjects_train, false);
  check_subjects(data, "subjects_test", d.subjects_test, false);
  for (const auto& s : d.subjects_test)
    data.check(std::find(d.subjects_train.begin(), d.subjects_train.end(), s) == d.subjects_train.end(),
               "subjects_test", "shares '" + s + "' with data.subjects_train");
  data.check(d.downsample >= 1, "downsample", "must be >= 1, got " + std::to_string(d.downsample));
  data.check(d.subset > 0.0 && d.subset <= 1.0, "subset", "must be in (0, 1]");

  TableReader synth(doc, "synth");
  data::SynthOptions& s = d.synth;
  synth.read("subjects", s.subjects);
  synth.read("frames", s.frames);
  synth.read("seed", s.seed);
  synth.read("noise_px", s.noise_px);
  synth.read("fps", s.fps);
  synth.finish();
  check_subjects(synth, "subjects", s.subjects, true);
  const std::vector<std::string> known = data::h36m_subjects();
  for (const std::string& subject : s.subjects)
    synth.check(std::find(known.begin(), known.end(), subject) != known.end(), "subjects",
                fmt::format("names '{}', which is not a Human3.6M subject (the synthetic subjects are {})",
                            data::escaped(subject), fmt::join(known, ", ")));
  synth.check(s.frames >= 1, "frames", "must be >= 1, got " + std::to_string(s.frames));
  synth.check(s.noise_px >= 0.0, "noise_px", "must be >= 0");
  synth.check(s.fps > 0.0, "fps", "must be > 0");

  TableReader train(doc, "train");
  TrainConfig& t = cfg.train;
  train.read("epochs", t.epochs);
  train.read("batch_size", t.batch_size);
  train.read("lr", t.lr);
  train.read("lr_decay", t.lr_decay);
  train.read("amsgrad", t.amsgrad);
  train.read("bn_momentum_start", t.bn_momentum_start);
  train.read("bn_momentum_end", t.bn_momentum_end);
  train.read("augment_flip", t.augment_flip);
  train.read("seed", t.seed);
  train.read("checkpoint_every", t.checkpoint_every);
  train.read("sync_bn", t.sync_bn);
  train.read("precision", t.precision);
  train.finish();
  train.check(t.epochs >= 1, "epochs", "must be >= 1, got " + std::to_string(t.epochs));
  train.check(t.batch_size >= 1, "batch_size", "must be >= 1, got " + std::to_string(t.batch_size));
  train.check(t.lr > 0.0, "lr", "must be > 0");
  train.check(t.lr_decay > 0.0 && t.lr_decay <= 1.0, "lr_decay", "must be in (0, 1]");
  train.check(t.bn_momentum_start > 0.0 && t.bn_momentum_start <= 1.0, "bn_momentum_start",
              "must be in (0, 1]");
  train.check(t.bn_momentum_end > 0.0 && t.bn_momentum_end <= 1.0, "bn_momentum_end",
              "must be in (0, 1]");
  train.check(t.checkpoint_every >= 0, "checkpoint_every", "must be >= 0 (0 = never)");
  train.check(t.precision == "fp32" || t.precision == "bf16", "precision",
              "must be \"fp32\" or \"bf16\", got \"" + data::escaped(t.precision) + "\"");
  return cfg;
}

RunConfig load_config(const std::string& path, const std::vector<std::string>& overrides) {
  TomlDocument doc = read_toml_file(path);
  for (const auto& o : overrides) apply_toml_override(doc, o);
  return config_from_toml(doc);
}

namespace {

TomlValue strings(const std::vector<std::string>& items) {
  std::vector<TomlValue> out;
  for (const auto& s : items) out.push_back(TomlValue::of_string(s));
  return TomlValue::of_array(std::move(out));
}
TomlValue integers(const std::vector<int64_t>& items) {
  std::vector<TomlValue> out;
  for (int64_t i : items) out.push_back(TomlValue::of_integer(i));
  return TomlValue::of_array(std::move(out));
}

TomlValue toml_of(bool v) { return TomlValue::of_boolean(v); }
TomlValue toml_of(int64_t v) { return TomlValue::of_integer(v); }
TomlValue toml_of(double v) { return TomlValue::of_float(v); }
TomlValue toml_of(const std::vector<int64_t>& v) { return integers(v); }

}  // namespace

std::string config_to_toml(const RunConfig& c) {
  std::ostringstream os;
  auto line = [&os](const char* key, const TomlValue& v, const char* comment) {
    os << key << " = " << format_toml_value(v);
    if (comment && *comment) os << "  # " << comment;
    os << "\n";
  };
  auto i64 = [](int64_t v) { return TomlValue::of_integer(v); };
  auto f64 = [](double v) { return TomlValue::of_float(v); };
  auto boolean = [](bool v) { return TomlValue::of_boolean(v); };
  auto str = [](const std::string& v) { return TomlValue::of_string(v); };

  os << "# Resolved liftkit run config: every key, defaults included.\n";
  line("description", str(c.description), "");
  os << "\n[model]\n";
  line("family", str(c.model.family()), "see `liftkit models`");
  models::for_each_field(c.model.options, [&](const char* key, const auto& value, const char* comment, auto) {
    line(key, toml_of(value), comment);
  });
  os << "\n[data]\n";
  line("path", str(c.data.path), "\"\" = synthesize from [synth]");
  line("subjects_train", strings(c.data.subjects_train), "");
  line("subjects_test", strings(c.data.subjects_test), "");
  line("actions", strings(c.data.actions), "prefixes; [] = all");
  line("downsample", i64(c.data.downsample), "");
  line("subset", f64(c.data.subset), "");
  os << "\n[synth]\n";
  line("subjects", strings(c.data.synth.subjects), "[] = all 7");
  line("frames", i64(c.data.synth.frames), "per action");
  line("seed", i64(static_cast<int64_t>(c.data.synth.seed)), "");
  line("noise_px", f64(c.data.synth.noise_px), "");
  line("fps", f64(c.data.synth.fps), "");
  os << "\n[train]\n";
  line("epochs", i64(c.train.epochs), "");
  line("batch_size", i64(c.train.batch_size), "output frames per step");
  line("lr", f64(c.train.lr), "");
  line("lr_decay", f64(c.train.lr_decay), "per epoch");
  line("amsgrad", boolean(c.train.amsgrad), "");
  line("bn_momentum_start", f64(c.train.bn_momentum_start), "");
  line("bn_momentum_end", f64(c.train.bn_momentum_end), "");
  line("augment_flip", boolean(c.train.augment_flip), "");
  line("seed", i64(static_cast<int64_t>(c.train.seed)), "");
  line("checkpoint_every", i64(c.train.checkpoint_every), "0 = never");
  line("sync_bn", boolean(c.train.sync_bn), "data-parallel runs: BatchNorm statistics over the global batch");
  line("precision", str(c.train.precision), "fp32 or bf16 (matmuls and convolutions)");
  return os.str();
}

}  // namespace liftkit::train
