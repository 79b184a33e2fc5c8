// Recursive-descent parser for the TOML subset described in toml.h; values, overrides and
// formatting are in toml_values.cpp. Strict on purpose: a config that parses here means
// what it says, and anything unusual is an error with a line.
#include "train/toml.h"

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "data/error.h"

namespace liftkit::train {

namespace {

bool is_bare_key_char(char c) {
  return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' ||
         c == '-';
}

void append_utf8(std::string& out, uint32_t cp) {
  if (cp < 0x80) {
    out += static_cast<char>(cp);
  } else if (cp < 0x800) {
    out += static_cast<char>(0xC0 | (cp >> 6));
    out += static_cast<char>(0x80 | (cp & 0x3F));
  } else if (cp < 0x10000) {
    out += static_cast<char>(0xE0 | (cp >> 12));
    out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
    out += static_cast<char>(0x80 | (cp & 0x3F));
  } else {
    out += static_cast<char>(0xF0 | (cp >> 18));
    out += static_cast<char>(0x80 | ((cp >> 12) & 0x3F));
    out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
    out += static_cast<char>(0x80 | (cp & 0x3F));
  }
}

// Digits with single underscores between them ("1_000"); returns false otherwise.
bool valid_digit_run(const std::string& s) {
  if (s.empty() || s.front() == '_' || s.back() == '_') return false;
  for (size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '_') {
      if (s[i + 1] == '_') return false;
    } else if (s[i] < '0' || s[i] > '9') {
      return false;
    }
  }
  return true;
}

std::string without_underscores(const std::string& s) {
  std::string out;
  for (char c : s)
    if (c != '_') out += c;
  return out;
}

class Parser {
 public:
  // `origin` replaces "source:line" in messages when set (for --set values).
  Parser(const std::string& text, std::string source, std::string origin = "")
      : text_(text), source_(std::move(source)), fixed_origin_(std::move(origin)) {}

  TomlDocument document() {
    TomlDocument doc;
    doc.source = source_;
    doc.tables.push_back(TomlTable{"", where(), {}});
    TomlTable* table = &doc.tables.front();
    std::vector<int> table_lines{1};  // header line of each table, for duplicate messages
    while (true) {
      skip_spaces();
      if (at_end()) break;
      if (at_line_end()) {
        consume_line_end();
        continue;
      }
      if (peek() == '[') {
        const int header_line = line_;
        ++pos_;
        if (peek() == '[') fail("arrays of tables ([[...]]) are not supported");
        skip_spaces();
        const std::string name = key("table name");
        skip_spaces();
        if (peek() == '.') fail("dotted table names are not supported; use a plain [name]");
        if (peek() != ']') fail("expected ']' to close the table header [" + name);
        ++pos_;
        for (size_t i = 0; i < doc.tables.size(); ++i) {
          if (doc.tables[i].name == name) {
            fail("table [" + name + "] is defined twice (first at line " +
                 std::to_string(table_lines[i]) + ")");
          }
        }
        expect_line_end("after the table header");
        doc.tables.push_back(TomlTable{name, where(header_line), {}});
        table_lines.push_back(header_line);
        table = &doc.tables.back();
        continue;
      }
      const int key_line = line_;
      const std::string k = key("key");
      skip_spaces();
      if (peek() == '.') fail("dotted keys are not supported; put '" + k + "' under a [table]");
      if (peek() != '=') fail("expected '=' after key '" + k + "'");
      ++pos_;
      skip_spaces();
      TomlValue v = value();
      expect_line_end("after the value of '" + k + "'");
      if (const TomlEntry* previous = table->find(k)) {
        fail_at(key_line, "duplicate key '" + k + "' (first defined at " + previous->origin + ")");
      }
      table->entries.push_back(TomlEntry{k, std::move(v), where(key_line)});
    }
    return doc;
  }

  TomlValue single_value() {
    skip_spaces();
    TomlValue v = value();
    skip_spaces();
    skip_comment();
    if (!at_end()) fail("unexpected text after the value");
    return v;
  }

 private:
  const std::string& text_;
  std::string source_;
  std::string fixed_origin_;
  size_t pos_ = 0;
  int line_ = 1;

  std::string where(int line = -1) const {
    if (!fixed_origin_.empty()) return fixed_origin_;
    return source_ + ":" + std::to_string(line < 0 ? line_ : line);
  }
  [[noreturn]] void fail_at(int line, const std::string& what) const {
    throw Error(where(line) + ": " + what);
  }
  [[noreturn]] void fail(const std::string& what) const { fail_at(line_, what); }

  bool at_end() const { return pos_ >= text_.size(); }
  char peek() const { return at_end() ? '\0' : text_[pos_]; }
  void skip_spaces() {
    while (!at_end() && (text_[pos_] == ' ' || text_[pos_] == '\t')) ++pos_;
  }
  void skip_comment() {
    if (peek() != '#') return;
    while (!at_end() && text_[pos_] != '\n') {
      const auto c = static_cast<unsigned char>(text_[pos_]);
      if (c < 0x20 && c != '\t' && !(c == '\r' && pos_ + 1 < text_.size() && text_[pos_ + 1] == '\n'))
        fail("control character in a comment");
      ++pos_;
    }
  }
  bool at_line_end() const {
    return at_end() || peek() == '\n' || peek() == '#' ||
           (peek() == '\r' && pos_ + 1 < text_.size() && text_[pos_ + 1] == '\n');
  }
  void consume_line_end() {
    skip_comment();
    if (peek() == '\r') ++pos_;
    if (peek() == '\n') {
      ++pos_;
      ++line_;
    }
  }
  void expect_line_end(const std::string& context) {
    skip_spaces();
    if (!at_line_end()) fail("expected the end of the line " + context);
    consume_line_end();
  }
  // Spaces, comments and newlines, as allowed inside arrays.
  void skip_whitespace_and_newlines() {
    while (true) {
      skip_spaces();
      if (!at_end() && at_line_end()) {
        consume_line_end();
        continue;
      }
      return;
    }
  }

  std::string key(const char* what) {
    if (peek() == '"' || peek() == '\'') fail(std::string("quoted ") + what + "s are not supported");
    const size_t start = pos_;
    while (!at_end() && is_bare_key_char(text_[pos_])) ++pos_;
    if (pos_ == start) {
      fail(std::string("expected a ") + what + " (letters, digits, '_' or '-')" +
           (at_end() ? "" : std::string(", got '") + peek() + "'"));
    }
    return text_.substr(start, pos_ - start);
  }

  TomlValue value() {
    const char c = peek();
    if (c == '"') return string_value();
    if (c == '\'') fail("literal strings ('...') are not supported; use \"...\"");
    if (c == '[') return array_value();
    if (c == '{') fail("inline tables ({...}) are not supported");
    return scalar_value();
  }

  TomlValue string_value() {
    if (text_.compare(pos_, 3, "\"\"\"") == 0) fail("multi-line strings (\"\"\") are not supported");
    ++pos_;  // opening quote
    std::string out;
    while (true) {
      if (at_end() || peek() == '\n') fail("unterminated string (missing closing '\"')");
      const char c = text_[pos_++];
      if (c == '"') break;
      if (c == '\\') {
        if (at_end()) fail("unterminated string (missing closing '\"')");
        const char e = text_[pos_++];
        switch (e) {
          case 'b': out += '\b'; break;
          case 't': out += '\t'; break;
          case 'n': out += '\n'; break;
          case 'f': out += '\f'; break;
          case 'r': out += '\r'; break;
          case '"': out += '"'; break;
          case '\\': out += '\\'; break;
          case 'u':
          case 'U': {
            const size_t n = e == 'u' ? 4 : 8;
            if (pos_ + n > text_.size()) fail("truncated \\" + std::string(1, e) + " escape");
            uint32_t cp = 0;
            for (size_t i = 0; i < n; ++i) {
              const char h = text_[pos_ + i];
              cp <<= 4;
              if (h >= '0' && h <= '9') cp |= h - '0';
              else if (h >= 'a' && h <= 'f') cp |= h - 'a' + 10;
              else if (h >= 'A' && h <= 'F') cp |= h - 'A' + 10;
              else fail(std::string("expected ") + std::to_string(n) + " hex digits after \\" + e);
            }
            if (cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF))
              fail("\\" + std::string(1, e) + " escape is not a Unicode scalar value");
            pos_ += n;
            append_utf8(out, cp);
            break;
          }
          default:
            fail(std::string("unknown escape '\\") + e +
                 "' in a string (known: \\b \\t \\n \\f \\r \\\" \\\\ \\uXXXX \\UXXXXXXXX)");
        }
        continue;
      }
      const auto u = static_cast<unsigned char>(c);
      if ((u < 0x20 && c != '\t') || u == 0x7F) fail("control character in a string; use an escape");
      out += c;
    }
    return TomlValue::of_string(std::move(out));
  }

  TomlValue array_value() {
    ++pos_;  // '['
    std::vector<TomlValue> items;
    while (true) {
      skip_whitespace_and_newlines();
      if (at_end()) fail("unterminated array (missing ']')");
      if (peek() == ']') {
        ++pos_;
        break;
      }
      items.push_back(value());
      skip_whitespace_and_newlines();
      if (at_end()) fail("unterminated array (missing ']')");
      if (peek() == ',') {
        ++pos_;
        continue;
      }
      if (peek() == ']') {
        ++pos_;
        break;
      }
      fail("expected ',' or ']' in an array");
    }
    return TomlValue::of_array(std::move(items));
  }

  TomlValue scalar_value() {
    const size_t start = pos_;
    while (!at_end()) {
      const char c = text_[pos_];
      if (is_bare_key_char(c) || c == '+' || c == '.') ++pos_;
      else break;
    }
    const std::string token = text_.substr(start, pos_ - start);
    if (token.empty()) {
      fail("expected a value (\"string\", integer, float, true/false or [array])" +
           (at_end() || peek() == '\n' ? std::string() : std::string(", got '") + peek() + "'"));
    }
    if (token == "true") return TomlValue::of_boolean(true);
    if (token == "false") return TomlValue::of_boolean(false);
    return number(token);
  }

  TomlValue number(const std::string& token) {
    std::string body = token;
    std::string sign;
    if (body[0] == '+' || body[0] == '-') {
      sign = body.substr(0, 1);
      body = body.substr(1);
    }
    if (body == "inf" || body == "nan") fail("inf and nan are not allowed in configs");
    if (body.size() > 1 && body[0] == '0' && (body[1] == 'x' || body[1] == 'o' || body[1] == 'b'))
      fail("hexadecimal, octal and binary integers are not supported: '" + token + "'");
    const std::string bad = "expected a value (\"string\", integer, float, true/false or [array]), got '" +
                            token + "'";
    // Split into integer part, optional fraction, optional exponent.
    const size_t e_pos = body.find_first_of("eE");
    const std::string mantissa = body.substr(0, e_pos);
    const size_t dot = mantissa.find('.');
    const std::string int_part = mantissa.substr(0, dot);
    if (!valid_digit_run(int_part)) fail(bad);
    if (int_part.size() > 1 && int_part[0] == '0') fail("leading zeros are not allowed: '" + token + "'");
    bool is_float = false;
    if (dot != std::string::npos) {
      if (!valid_digit_run(mantissa.substr(dot + 1))) fail(bad);
      is_float = true;
    }
    if (e_pos != std::string::npos) {
      std::string exponent = body.substr(e_pos + 1);
      if (!exponent.empty() && (exponent[0] == '+' || exponent[0] == '-')) exponent = exponent.substr(1);
      if (!valid_digit_run(exponent)) fail(bad);
      is_float = true;
    }
    const std::string clean = sign + without_underscores(body);
    errno = 0;
    char* end = nullptr;
    if (is_float) {
      const double d = std::strtod(clean.c_str(), &end);
      if (errno == ERANGE && std::isinf(d)) fail("float out of range: '" + token + "'");
      return TomlValue::of_float(d);
    }
    const long long i = std::strtoll(clean.c_str(), &end, 10);
    if (errno == ERANGE) fail("integer out of the 64-bit range: '" + token + "'");
    return TomlValue::of_integer(static_cast<int64_t>(i));
  }
};

}  // namespace

TomlDocument parse_toml(const std::string& text, const std::string& source) {
  return Parser(text, source).document();
}

TomlDocument read_toml_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(path + ": cannot open the config file");
  std::ostringstream buffer;
  buffer << in.rdbuf();
  if (in.bad()) throw Error(path + ": cannot read the config file");
  return parse_toml(buffer.str(), path);
}

TomlValue parse_toml_value(const std::string& text, const std::string& origin) {
  return Parser(text, origin, origin).single_value();
}

}  // namespace liftkit::train
