// Run configs are parsed by toml++ and converted into the TomlDocument model (toml.h): tables
// one level deep holding strings, integers, floats, booleans and arrays. Whatever toml++
// accepts beyond that model is a liftkit::Error at the key's file:line.
#include "train/toml.h"

#include <fmt/format.h>

#include <toml++/toml.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>
#include <string_view>

#include "core/error.h"
#include "core/paths.h"
#include "core/utf8.h"

namespace liftkit::train {

namespace {

// Deepest array nesting, and most dotted parts in one key or table name, before toml++ sees
// the text. toml++ 3.3 recurses once per dotted part and overflows an 8 MB stack at ~35,000
// parts; it caps nested arrays itself at 256, but 64 is already far past any config.
constexpr int kMaxNesting = 64;

// Names messages: "file:line" for a document, or one fixed origin ("--set a.b=x") for a value.
struct Where {
  std::string source;
  bool fixed = false;  // true: `source` is the whole origin, lines are not meaningful
  std::string operator()(uint32_t line) const {
    return fixed ? source : source + ":" + std::to_string(line);
  }
};

// Rejects pathological nesting before toml++ parses the text. Tracks strings and comments so
// that only structural '[', '{' and '.' count; the '.' of a float or a date is alone between
// separators, so only a dotted key (which the model rejects anyway) can reach the limit.
void check_nesting(std::string_view text, const Where& where) {
  enum class State { Normal, Comment, Basic, Literal, MultiBasic, MultiLiteral };
  State state = State::Normal;
  uint32_t line = 1;
  int depth = 0;  // open '[' and '{'
  int dots = 0;   // '.' since the last '=', ',', bracket or line end
  auto starts = [&](size_t i, std::string_view s) { return text.substr(i, s.size()) == s; };
  for (size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (c == '\n') ++line;
    switch (state) {
      case State::Normal:
        switch (c) {
          case '#': state = State::Comment; break;
          case '"':
            state = starts(i, "\"\"\"") ? State::MultiBasic : State::Basic;
            if (state == State::MultiBasic) i += 2;
            break;
          case '\'':
            state = starts(i, "'''") ? State::MultiLiteral : State::Literal;
            if (state == State::MultiLiteral) i += 2;
            break;
          case '[':
          case '{':
            if (++depth > kMaxNesting)
              throw Error(fmt::format("{}: arrays and inline tables nested more than {} levels "
                                      "deep", where(line), kMaxNesting));
            dots = 0;
            break;
          case ']':
          case '}':
            depth = std::max(0, depth - 1);
            dots = 0;
            break;
          case '.':
            if (++dots > kMaxNesting)
              throw Error(fmt::format("{}: a key or table name with more than {} dotted parts",
                                      where(line), kMaxNesting));
            break;
          case '=':
          case ',':
          case '\n': dots = 0; break;
          default: break;
        }
        break;
      case State::Comment:
        if (c == '\n') {
          state = State::Normal;
          dots = 0;
        }
        break;
      case State::Basic:
      case State::MultiBasic:
        if (c == '\\' && i + 1 < text.size()) {
          if (text[++i] == '\n') ++line;
        } else if (state == State::Basic && (c == '"' || c == '\n')) {
          state = State::Normal;  // an unterminated string is toml++'s error to report
        } else if (state == State::MultiBasic && starts(i, "\"\"\"")) {
          i += 2;
          while (i + 1 < text.size() && text[i + 1] == '"') ++i;  // """a"""" ends in a quote
          state = State::Normal;
        }
        break;
      case State::Literal:
        if (c == '\'' || c == '\n') state = State::Normal;
        break;
      case State::MultiLiteral:
        if (starts(i, "'''")) {
          i += 2;
          while (i + 1 < text.size() && text[i + 1] == '\'') ++i;
          state = State::Normal;
        }
        break;
    }
  }
}


void check_utf8(std::string_view text, const Where& where) {
  // TOML documents are UTF-8 (the spec's first rule). toml++ 3.3 refuses stray bytes too,
  // but its message quotes the line, bad bytes and all, so the error text itself would not
  // be UTF-8; checked here first, the message names the line and the byte.
  const size_t bad = core::first_invalid_utf8(text);
  if (bad == std::string_view::npos) return;
  const size_t newline = bad == 0 ? std::string_view::npos : text.rfind('\n', bad - 1);
  const size_t line_begin = newline == std::string_view::npos ? 0 : newline + 1;
  const uint32_t line = 1 + static_cast<uint32_t>(std::count(text.begin(), text.begin() + bad, '\n'));
  const size_t column = bad - line_begin + 1;  // in bytes
  throw Error(fmt::format("{}: invalid UTF-8 (byte 0x{:02X} at column {}); TOML text must be UTF-8",
                          where(line), static_cast<unsigned char>(text[bad]), column));
}

// Line `line` (1-based) of `text` and a caret under `column`, for parse errors; nothing for
// a line too long to show.
std::string quoted_line(std::string_view text, uint32_t line, uint32_t column) {
  size_t begin = 0;
  for (uint32_t l = 1; l < line && begin != std::string_view::npos; ++l) {
    begin = text.find('\n', begin);
    if (begin != std::string_view::npos) ++begin;
  }
  if (begin == std::string_view::npos || begin > text.size()) return "";
  std::string_view shown = text.substr(begin, text.find('\n', begin) - begin);
  if (!shown.empty() && shown.back() == '\r') shown.remove_suffix(1);
  constexpr size_t kMaxShown = 160;
  if (shown.size() > kMaxShown) return "";
  // toml++ counts columns in code points; a tab under a tab keeps the caret aligned.
  std::string pad;
  uint32_t code_points = 0;
  for (const char c : shown) {
    if ((static_cast<unsigned char>(c) & 0xC0) == 0x80) continue;  // UTF-8 continuation byte
    if (++code_points >= column) break;
    pad += c == '\t' ? '\t' : ' ';
  }
  return fmt::format("\n  {}\n  {}^", shown, pad);
}

bool is_bare_key(std::string_view s) {
  return !s.empty() && std::all_of(s.begin(), s.end(), [](char c) {
    return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') ||
           c == '_' || c == '-';
  });
}

// toml++'s tree -> our model, rejecting what the model cannot hold.
class Converter {
 public:
  explicit Converter(Where where, bool inline_tables = false)
      : where_(std::move(where)), inline_tables_(inline_tables) {}

  TomlDocument document(const toml::table& root) {
    TomlDocument doc;
    doc.source = where_.source;
    doc.tables.push_back(TomlTable{"", where_(1), {}});
    std::vector<std::pair<toml::source_position, TomlTable>> tables;
    for (const auto& [key, node] : root) {
      if (const toml::table* t = node.as_table(); t && !t->is_inline()) {
        check_header_table(key, *t);
        TomlTable table{std::string(key.str()), where_(t->source().begin.line),
                        entries(*t, key.str())};
        tables.emplace_back(t->source().begin, std::move(table));
      } else {
        doc.tables.front().entries.push_back(entry(key, node, ""));
      }
    }
    sort_by_position(doc.tables.front().entries, root);
    // toml++ keeps keys sorted; the model keeps file order.
    std::stable_sort(tables.begin(), tables.end(),
                     [](const auto& a, const auto& b) { return a.first < b.first; });
    for (auto& [position, table] : tables) doc.tables.push_back(std::move(table));
    return doc;
  }

  TomlValue value(const toml::node& node, int depth = 0) {
    LIFTKIT_ASSERT(depth <= kMaxNesting, "check_nesting bounds the array depth");
    const uint32_t line = node.source().begin.line;
    switch (node.type()) {
      case toml::node_type::string: return TomlValue::of_string(node.as_string()->get());
      case toml::node_type::integer: return TomlValue::of_integer(node.as_integer()->get());
      case toml::node_type::floating_point: {
        const double d = node.as_floating_point()->get();
        if (!std::isfinite(d)) fail(line, "inf and nan are not allowed in configs");
        return TomlValue::of_float(d);
      }
      case toml::node_type::boolean: return TomlValue::of_boolean(node.as_boolean()->get());
      case toml::node_type::array: {
        std::vector<TomlValue> items;
        for (const toml::node& item : *node.as_array()) items.push_back(value(item, depth + 1));
        return TomlValue::of_array(std::move(items));
      }
      case toml::node_type::table:
        if (node.as_table()->is_inline()) {
          if (!inline_tables_ || depth > 0)
            fail(line, inline_tables_ ? "inline tables hold strings, numbers, booleans and arrays, not tables"
                                      : "inline tables ({...}) are not supported; use a [table] header");
          return inline_table(*node.as_table());
        }
        fail(line, "arrays of tables ([[...]]) are not supported");
      case toml::node_type::date:
      case toml::node_type::time:
      case toml::node_type::date_time:
        fail(line, "dates and times are not supported; write them as a \"string\"");
      case toml::node_type::none: break;
    }
    LIFTKIT_ASSERT(false, "toml++ gave a node of no type");
    return {};
  }

 private:
  Where where_;
  bool inline_tables_;

  // An inline table's keys in file order (toml++ keeps them sorted) and their values.
  TomlValue inline_table(const toml::table& table) {
    std::vector<std::pair<toml::source_position, std::string>> keys;
    for (const auto& [key, node] : table) keys.emplace_back(key.source().begin, std::string(key.str()));
    std::stable_sort(keys.begin(), keys.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
    std::vector<std::string> names;
    std::vector<TomlValue> values;
    for (const auto& [position, key] : keys) {
      const toml::node& item = *table.get(key);
      if (item.is_table())
        fail(position.line, fmt::format("'{}' holds a table; an inline table holds strings, numbers, booleans and "
                                        "arrays (a dotted key needs quotes: \"model.channels\" = [...])",
                                        key));
      names.push_back(key);
      values.push_back(value(item, 1));
    }
    return TomlValue::of_table(std::move(names), std::move(values));
  }

  [[noreturn]] void fail(uint32_t line, const std::string& what) const {
    throw Error(where_(line) + ": " + what);
  }

  void check_key(const toml::key& key, const char* what) const {
    if (!is_bare_key(key.str())) {
      fail(key.source().begin.line, fmt::format("{} '{}' must be a bare key (letters, digits, '_' "
                                                "or '-')", what, key.str()));
    }
  }

  // A sub-table that toml++ built from a dotted key starts where its key does; one from a
  // [header] starts at the '['.
  static bool from_dotted_key(const toml::key& key, const toml::table& table) {
    return table.source().begin == key.source().begin;
  }

  void check_header_table(const toml::key& key, const toml::table& table) const {
    check_key(key, "table name");
    if (from_dotted_key(key, table)) {
      fail(key.source().begin.line,
           fmt::format("dotted keys are not supported; put the key under a [{}] header",
                       key.str()));
    }
  }

  // One `key = value` of the table named `table_name` ("" for the root).
  TomlEntry entry(const toml::key& key, const toml::node& node, std::string_view table_name) {
    check_key(key, "key");
    if (const toml::table* t = node.as_table(); t && !t->is_inline()) {
      LIFTKIT_ASSERT(!table_name.empty(), "the root's sub-tables are [tables]");
      fail(key.source().begin.line,
           from_dotted_key(key, *t)
               ? std::string("dotted keys are not supported; tables are one level deep")
               : fmt::format("nested tables ([{}.{}]) are not supported; tables are one level deep",
                             table_name, key.str()));
    }
    return TomlEntry{std::string(key.str()), value(node), where_(key.source().begin.line)};
  }

  std::vector<TomlEntry> entries(const toml::table& table, std::string_view table_name) {
    std::vector<TomlEntry> out;
    for (const auto& [key, node] : table) out.push_back(entry(key, node, table_name));
    sort_by_position(out, table);
    return out;
  }

  // Orders entries as their keys appear in the file.
  static void sort_by_position(std::vector<TomlEntry>& entries, const toml::table& table) {
    auto position = [&](const TomlEntry& e) { return table.find(e.key)->first.source().begin; };
    std::stable_sort(entries.begin(), entries.end(), [&](const TomlEntry& a, const TomlEntry& b) {
      return position(a) < position(b);
    });
  }
};

}  // namespace

TomlDocument parse_toml(const std::string& text, const std::string& source, bool inline_tables) {
  const Where where{source};
  check_utf8(text, where);
  check_nesting(text, where);
  toml::table root;
  try {
    root = toml::parse(std::string_view(text));
  } catch (const toml::parse_error& e) {
    const toml::source_position& p = e.source().begin;
    throw Error(fmt::format("{}:{}: {}{}", where(p.line), p.column, e.description(),
                            quoted_line(text, p.line, p.column)));
  }
  return Converter(where, inline_tables).document(root);
}

TomlDocument read_toml_file(const std::string& path, bool inline_tables) {
  core::require_regular_file(path, "a TOML config file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(path + ": cannot open the config file");
  std::ostringstream buffer;
  buffer << in.rdbuf();
  if (in.bad()) throw Error(path + ": cannot read the config file");
  return parse_toml(buffer.str(), path, inline_tables);
}

TomlValue parse_toml_value(const std::string& text, const std::string& origin) {
  const Where where{origin, /*fixed=*/true};
  const std::string document = "v = " + text;
  check_utf8(text, where);
  check_nesting(document, where);
  toml::table root;
  try {
    root = toml::parse(std::string_view(document));
  } catch (const toml::parse_error& e) {
    throw Error(origin + ": " + std::string(e.description()));
  }
  // More lines of text could have added keys or tables beside `v`.
  if (root.size() != 1 || !root.contains("v"))
    throw Error(origin + ": unexpected text after the value");
  return Converter(where).value(*root.get("v"));
}

}  // namespace liftkit::train
