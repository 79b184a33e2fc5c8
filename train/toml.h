// Run configs in TOML (parsed by toml++), as a document of [tables] one level deep whose
// keys hold strings, integers, finite floats, booleans and arrays of those (arrays nest up
// to 64 deep). TOML beyond that (nested or inline tables, dotted keys, arrays of tables,
// dates and times, inf/nan), text that is not UTF-8 and syntax errors are a liftkit::Error
// naming the file and line. Plans (experiments/plan.h) may also hold inline tables
// (`sweep = { "model.channels" = [256, 512] }`) when the reader is asked to allow them.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace liftkit::train {

struct TomlValue {
  enum class Kind { String, Integer, Float, Boolean, Array, Table };
  Kind kind = Kind::Integer;
  std::string string;
  int64_t integer = 0;
  double floating = 0.0;
  bool boolean = false;
  std::vector<TomlValue> array;         // Array: the items; Table: the values of table_keys
  std::vector<std::string> table_keys;  // Table (an inline table): its keys, in file order

  static TomlValue of_string(std::string s);
  static TomlValue of_integer(int64_t v);
  static TomlValue of_float(double v);
  static TomlValue of_boolean(bool v);
  static TomlValue of_array(std::vector<TomlValue> items);
  static TomlValue of_table(std::vector<std::string> keys, std::vector<TomlValue> values);
};

// "string", "integer", "float", "boolean", "array", "table".
const char* kind_name(TomlValue::Kind kind);

struct TomlEntry {
  std::string key;
  TomlValue value;
  std::string origin;  // where it came from, for messages: "configs/x.toml:12" or "--set a.b=1"
};

struct TomlTable {
  std::string name;     // "" for the root table (keys before any [header])
  std::string origin;   // "file:line" of the header
  std::vector<TomlEntry> entries;  // in file order; keys are unique
  const TomlEntry* find(const std::string& key) const;
};

struct TomlDocument {
  std::string source;             // file name, for messages
  std::vector<TomlTable> tables;  // tables[0] is the root table; names are unique
  const TomlTable* find(const std::string& name) const;
  TomlTable& get_or_add(const std::string& name, const std::string& origin);
};

// Parses `text`; `source` names the file in errors ("source:line: what was expected").
// `inline_tables`: values may be inline tables of the other kinds (not nested), keys in
// file order; otherwise an inline table is an error.
TomlDocument parse_toml(const std::string& text, const std::string& source, bool inline_tables = false);
// Reads and parses a file; throws liftkit::Error when it cannot be read.
TomlDocument read_toml_file(const std::string& path, bool inline_tables = false);

// One value with the same grammar as the right-hand side of `key = value`; `origin` names
// where it came from in errors (e.g. "--set train.epochs=5").
TomlValue parse_toml_value(const std::string& text, const std::string& origin);

// Applies "table.key=value" (or "key=value" for the root table): replaces the entry or
// adds it. Throws liftkit::UsageError for a malformed assignment; messages quote at most the
// first 60 characters of a long one.
// A value text taken as a string: a bare word is a string, so that `--set train.precision=bf16`
// needs no shell-quoted quotes (`"bf16"` works too); true, false, inf and nan keep their
// TOML meaning.
bool is_bare_word_value(const std::string& text);

void apply_toml_override(TomlDocument& document, const std::string& assignment);

// TOML text for a value that parse_toml_value reads back exactly (floats round-trip).
std::string format_toml_value(const TomlValue& value);

}  // namespace liftkit::train
