// The TOML value model, `--set` overrides and value formatting (see toml.h); the parser is
// in toml.cpp.
#include <cctype>
#include <fmt/format.h>

#include <cmath>
#include <cstdio>

#include "core/error.h"
#include "train/toml.h"

namespace liftkit::train {
namespace {

bool is_bare_key(const std::string& s) {
  if (s.empty()) return false;
  for (char c : s) {
    const bool ok = (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') ||
                    c == '_' || c == '-';
    if (!ok) return false;
  }
  return true;
}

// "--set <assignment>" for messages, cut short when the assignment is long: a 60,000-bracket
// value repeated in every message would bury what is wrong with it.
std::string set_origin(const std::string& assignment) {
  constexpr size_t kShown = 60;
  if (assignment.size() <= kShown + 20) return "--set " + assignment;
  size_t cut = kShown;
  while (cut > 0 && (static_cast<unsigned char>(assignment[cut]) & 0xC0) == 0x80) --cut;  // UTF-8
  return fmt::format("--set {}... ({} characters)", assignment.substr(0, cut), assignment.size());
}

}  // namespace

TomlValue TomlValue::of_string(std::string s) {
  TomlValue v;
  v.kind = Kind::String;
  v.string = std::move(s);
  return v;
}
TomlValue TomlValue::of_integer(int64_t i) {
  TomlValue v;
  v.kind = Kind::Integer;
  v.integer = i;
  return v;
}
TomlValue TomlValue::of_float(double d) {
  TomlValue v;
  v.kind = Kind::Float;
  v.floating = d;
  return v;
}
TomlValue TomlValue::of_boolean(bool b) {
  TomlValue v;
  v.kind = Kind::Boolean;
  v.boolean = b;
  return v;
}
TomlValue TomlValue::of_array(std::vector<TomlValue> items) {
  TomlValue v;
  v.kind = Kind::Array;
  v.array = std::move(items);
  return v;
}

TomlValue TomlValue::of_table(std::vector<std::string> keys, std::vector<TomlValue> values) {
  TomlValue v;
  v.kind = Kind::Table;
  v.table_keys = std::move(keys);
  v.array = std::move(values);
  return v;
}

const char* kind_name(TomlValue::Kind kind) {
  switch (kind) {
    case TomlValue::Kind::String: return "string";
    case TomlValue::Kind::Integer: return "integer";
    case TomlValue::Kind::Float: return "float";
    case TomlValue::Kind::Boolean: return "boolean";
    case TomlValue::Kind::Array: return "array";
    case TomlValue::Kind::Table: return "table";
  }
  return "?";
}

const TomlEntry* TomlTable::find(const std::string& key) const {
  for (const auto& e : entries)
    if (e.key == key) return &e;
  return nullptr;
}

const TomlTable* TomlDocument::find(const std::string& name) const {
  for (const auto& t : tables)
    if (t.name == name) return &t;
  return nullptr;
}

TomlTable& TomlDocument::get_or_add(const std::string& name, const std::string& origin) {
  for (auto& t : tables)
    if (t.name == name) return t;
  tables.push_back(TomlTable{name, origin, {}});
  return tables.back();
}

bool is_bare_word_value(const std::string& text) {
  return !text.empty() && std::isalpha(static_cast<unsigned char>(text[0])) &&
         text.find_first_not_of("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-.") ==
             std::string::npos &&
         text != "true" && text != "false" && text != "inf" && text != "nan";
}

void apply_toml_override(TomlDocument& document, const std::string& assignment) {
  const std::string origin = set_origin(assignment);
  const size_t eq = assignment.find('=');
  if (eq == std::string::npos)
    throw UsageError(origin + ": expected table.key=value, e.g. --set train.epochs=5");
  auto trim = [](std::string s) {
    const size_t b = s.find_first_not_of(" \t");
    const size_t e = s.find_last_not_of(" \t");
    return b == std::string::npos ? std::string() : s.substr(b, e - b + 1);
  };
  const std::string path = trim(assignment.substr(0, eq));
  const size_t dot = path.find('.');
  const std::string table = dot == std::string::npos ? "" : path.substr(0, dot);
  const std::string key = dot == std::string::npos ? path : path.substr(dot + 1);
  if (!is_bare_key(key) || (dot != std::string::npos && !is_bare_key(table)))
    throw UsageError(origin + ": expected table.key=value, e.g. --set train.epochs=5");
  TomlValue value;
  const std::string raw = trim(assignment.substr(eq + 1));
  try {
    value = is_bare_word_value(raw) ? TomlValue::of_string(raw) : parse_toml_value(raw, origin);
  } catch (const UsageError&) {
    throw;
  } catch (const Error& e) {
    throw UsageError(e.what());
  }
  TomlTable& t = document.get_or_add(table, origin);
  for (auto& entry : t.entries) {
    if (entry.key == key) {
      entry.value = std::move(value);
      entry.origin = origin;
      return;
    }
  }
  t.entries.push_back(TomlEntry{key, std::move(value), origin});
}

std::string format_toml_value(const TomlValue& value) {
  switch (value.kind) {
    case TomlValue::Kind::String: {
      std::string out = "\"";
      for (char c : value.string) {
        switch (c) {
          case '"': out += "\\\""; break;
          case '\\': out += "\\\\"; break;
          case '\n': out += "\\n"; break;
          case '\t': out += "\\t"; break;
          case '\r': out += "\\r"; break;
          case '\b': out += "\\b"; break;
          case '\f': out += "\\f"; break;
          default:
            if (static_cast<unsigned char>(c) < 0x20 || c == 0x7F) {
              char buf[8];
              std::snprintf(buf, sizeof buf, "\\u%04X", static_cast<unsigned>(c));
              out += buf;
            } else {
              out += c;
            }
        }
      }
      return out + "\"";
    }
    case TomlValue::Kind::Integer: return std::to_string(value.integer);
    case TomlValue::Kind::Float: {
      LIFTKIT_ASSERT(std::isfinite(value.floating), "TOML floats here are finite");
      // fmt's "{}" is the shortest text that reads back to the same double ("0.001",
      // "100", "1e+23"); TOML needs a '.' or an exponent to call it a float.
      std::string out = fmt::format("{}", value.floating);
      if (out.find_first_of(".eE") == std::string::npos) out += ".0";
      return out;
    }
    case TomlValue::Kind::Boolean: return value.boolean ? "true" : "false";
    case TomlValue::Kind::Array: {
      std::string out = "[";
      for (size_t i = 0; i < value.array.size(); ++i) {
        if (i) out += ", ";
        out += format_toml_value(value.array[i]);
      }
      return out + "]";
    }
    case TomlValue::Kind::Table: {
      std::string out = "{";
      for (size_t i = 0; i < value.array.size(); ++i)
        out += (i ? ", " : " ") + format_toml_value(TomlValue::of_string(value.table_keys[i])) + " = " +
               format_toml_value(value.array[i]);
      return out + (value.array.empty() ? "}" : " }");
    }
  }
  return "";
}

}  // namespace liftkit::train
