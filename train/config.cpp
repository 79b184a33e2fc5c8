// TOML document -> RunConfig with type and range checks, and RunConfig -> TOML. Each
// table's valid keys are exactly the keys its reader asks for, so the list in an
// "unknown key" message can never drift from the code.
#include "train/config.h"

#include <fmt/format.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <type_traits>
#include <variant>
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

const std::vector<std::string> kTables{"model", "data", "synth", "train", "trajectory"};

// Reads every field of one table's list, then checks each value in list order.
template <class Visit, class T>
void read_table(TableReader& r, Visit visit, T& fields) {
  visit(fields, [&](const char* key, auto& value, const char*, auto) { r.read(key, value); });
  r.finish();
  visit(fields, [&](const char* key, const auto& value, const char*, auto check) {
    const std::string problem = check(value);
    if (!problem.empty()) r.fail(key, problem);
  });
}

std::string subjects_problem(const std::vector<std::string>& subjects, bool allow_empty) {
  if (!allow_empty && subjects.empty()) return "must name at least one subject";
  for (size_t i = 0; i < subjects.size(); ++i) {
    if (subjects[i].empty()) return "has an empty subject name";
    for (size_t j = 0; j < i; ++j)
      if (subjects[i] == subjects[j]) return "lists '" + subjects[i] + "' twice";
  }
  return "";
}

}  // namespace

namespace checks {
std::string subject_list(const std::vector<std::string>& v) { return subjects_problem(v, false); }
std::string optional_subject_list(const std::vector<std::string>& v) { return subjects_problem(v, true); }
std::string synth_subjects(const std::vector<std::string>& v) {
  if (std::string problem = optional_subject_list(v); !problem.empty()) return problem;
  const std::vector<std::string> known = data::h36m_subjects();
  for (const std::string& subject : v)
    if (std::find(known.begin(), known.end(), subject) == known.end())
      return fmt::format("names '{}', which is not a Human3.6M subject (the synthetic subjects are {})",
                         data::escaped(subject), fmt::join(known, ", "));
  return "";
}
std::string at_least_one(const int& v) { return v >= 1 ? "" : "must be >= 1, got " + std::to_string(v); }
std::string unit_fraction(const double& v) { return v > 0.0 && v <= 1.0 ? "" : "must be in (0, 1]"; }
std::string positive_float(const double& v) { return v > 0.0 ? "" : "must be > 0"; }
std::string non_negative_float(const double& v) { return v >= 0.0 ? "" : "must be >= 0"; }
std::string non_negative_i64(const int64_t& v) { return v >= 0 ? "" : "must be >= 0 (0 = never)"; }
std::string at_least_zero(const int64_t& v) { return v >= 0 ? "" : "must be >= 0, got " + std::to_string(v); }
std::string optional_odd_widths(const std::vector<int64_t>& v) {
  return v.empty() ? "" : models::checks::odd_widths(v);
}
std::string precision_name(const std::string& v) {
  return v == "fp32" || v == "bf16" ? "" : "must be \"fp32\" or \"bf16\", got \"" + data::escaped(v) + "\"";
}
}  // namespace checks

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
  read_table(data, [](auto& d, auto&& f) { visit_data_fields(d, f); }, cfg.data);
  for (const auto& subject : cfg.data.subjects_test)
    data.check(std::find(cfg.data.subjects_train.begin(), cfg.data.subjects_train.end(), subject) ==
                   cfg.data.subjects_train.end(),
               "subjects_test", "shares '" + subject + "' with data.subjects_train");
  for (const auto& subject : cfg.data.subjects_unlabeled)
    data.check(std::find(cfg.data.subjects_test.begin(), cfg.data.subjects_test.end(), subject) ==
                   cfg.data.subjects_test.end(),
               "subjects_unlabeled", "shares '" + subject + "' with data.subjects_test (the test subjects' 2D "
               "must not be trained on)");

  TableReader synth(doc, "synth");
  read_table(synth, [](auto& d, auto&& f) { visit_synth_fields(d, f); }, cfg.data.synth);

  TableReader train(doc, "train");
  read_table(train, [](auto& d, auto&& f) { visit_train_fields(d, f); }, cfg.train);

  TableReader trajectory(doc, "trajectory");
  read_table(trajectory, [](auto& d, auto&& f) { visit_trajectory_fields(d, f); }, cfg.trajectory);
  return cfg;
}

RunConfig load_config(const std::string& path, const std::vector<std::string>& overrides) {
  TomlDocument doc = read_toml_file(path);
  for (const auto& o : overrides) apply_toml_override(doc, o);
  return config_from_toml(doc);
}

namespace {

TomlValue toml_of(const std::string& v) { return TomlValue::of_string(v); }
TomlValue toml_of(const char* v) { return TomlValue::of_string(v); }  // not the bool overload
TomlValue toml_of(bool v) { return TomlValue::of_boolean(v); }
TomlValue toml_of(int v) { return TomlValue::of_integer(v); }
TomlValue toml_of(int64_t v) { return TomlValue::of_integer(v); }
TomlValue toml_of(uint64_t v) { return TomlValue::of_integer(static_cast<int64_t>(v)); }
TomlValue toml_of(double v) { return TomlValue::of_float(v); }
TomlValue toml_of(const std::vector<int64_t>& items) {
  std::vector<TomlValue> out;
  for (int64_t i : items) out.push_back(TomlValue::of_integer(i));
  return TomlValue::of_array(std::move(out));
}
TomlValue toml_of(const std::vector<std::string>& items) {
  std::vector<TomlValue> out;
  for (const auto& s : items) out.push_back(TomlValue::of_string(s));
  return TomlValue::of_array(std::move(out));
}

// The tables after [model], each with its field list, in config.toml's order.
template <class Config, class G>
void for_each_table(Config& c, G&& g) {
  g("data", [](auto& d, auto&& f) { visit_data_fields(d, f); }, c.data);
  g("synth", [](auto& d, auto&& f) { visit_synth_fields(d, f); }, c.data.synth);
  g("train", [](auto& d, auto&& f) { visit_train_fields(d, f); }, c.train);
  g("trajectory", [](auto& d, auto&& f) { visit_trajectory_fields(d, f); }, c.trajectory);
}

// f(key, a's value, b's value) for every field of one list, a and b of the same type.
template <class Visit, class T, class F>
void zip_fields(Visit visit, const T& a, const T& b, F&& f) {
  size_t i = 0;
  visit(a, [&](const char* key, const auto& va, const char*, auto) {
    size_t j = 0;
    visit(b, [&](const char*, const auto& vb, const char*, auto) {
      if constexpr (std::is_same_v<decltype(va), decltype(vb)>)
        if (i == j) f(key, va, vb);
      ++j;
    });
    ++i;
  });
}

}  // namespace

std::string config_to_toml(const RunConfig& c) {
  std::ostringstream os;
  auto line = [&os](const char* key, const TomlValue& v, const char* comment) {
    os << key << " = " << format_toml_value(v);
    if (comment && *comment) os << "  # " << comment;
    os << "\n";
  };
  os << "# Resolved liftkit run config: every key, defaults included.\n";
  line("description", toml_of(c.description), "");
  os << "\n[model]\n";
  line("family", toml_of(c.model.family()), "see `liftkit models`");
  models::for_each_field(c.model.options, [&](const char* key, const auto& value, const char* comment, auto) {
    line(key, toml_of(value), comment);
  });
  for_each_table(c, [&](const char* table, auto visit, const auto& fields) {
    os << "\n[" << table << "]\n";
    visit(fields, [&](const char* key, const auto& value, const char* comment, auto) {
      line(key, toml_of(value), comment);
    });
  });
  return os.str();
}

std::vector<ConfigDifference> config_differences(const RunConfig& a, const RunConfig& b) {
  std::vector<ConfigDifference> out;
  auto add = [&](const std::string& key, const auto& va, const auto& vb) {
    if (!(va == vb)) out.push_back({key, format_toml_value(toml_of(va)), format_toml_value(toml_of(vb))});
  };
  add("description", a.description, b.description);
  if (a.model.family() != b.model.family()) {
    add("model.family", std::string(a.model.family()), std::string(b.model.family()));
  } else {
    std::visit(
        [&](const auto& oa) {
          using O = std::decay_t<decltype(oa)>;
          const O& ob = std::get<O>(b.model.options);
          zip_fields([](const auto& o, auto&& f) { O::visit_fields(o, f); }, oa, ob,
                     [&](const char* key, const auto& va, const auto& vb) { add(std::string("model.") + key, va, vb); });
        },
        a.model.options);
  }
  for_each_table(a, [&](const char* table, auto visit, const auto& fa) {
    // the same table of b: found by its place in for_each_table's list
    for_each_table(b, [&](const char* other, auto, const auto& fb) {
      if constexpr (std::is_same_v<decltype(fa), decltype(fb)>)
        if (std::string(table) == other)
          zip_fields(visit, fa, fb, [&](const char* key, const auto& va, const auto& vb) {
            add(std::string(table) + "." + key, va, vb);
          });
    });
  });
  return out;
}

}  // namespace liftkit::train
