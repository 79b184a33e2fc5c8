// UTF-8 decoding for name checks and table alignment (see text.h).
#include "data/text.h"

#include <algorithm>
#include <cstdint>
#include <cstdio>

#include "core/utf8.h"

namespace liftkit::data {
namespace {

bool is_wide(uint32_t cp) {
  return (cp >= 0x1100 && cp <= 0x115F) || (cp >= 0x2E80 && cp <= 0x303E) ||
         (cp >= 0x3041 && cp <= 0x33FF) || (cp >= 0x3400 && cp <= 0x4DBF) ||
         (cp >= 0x4E00 && cp <= 0x9FFF) || (cp >= 0xA000 && cp <= 0xA4CF) ||
         (cp >= 0xAC00 && cp <= 0xD7A3) || (cp >= 0xF900 && cp <= 0xFAFF) ||
         (cp >= 0xFE30 && cp <= 0xFE4F) || (cp >= 0xFF00 && cp <= 0xFF60) ||
         (cp >= 0xFFE0 && cp <= 0xFFE6) || (cp >= 0x1F300 && cp <= 0x1F64F) ||
         (cp >= 0x1F900 && cp <= 0x1F9FF) || (cp >= 0x20000 && cp <= 0x3FFFD);
}

bool is_combining(uint32_t cp) {
  return (cp >= 0x0300 && cp <= 0x036F) || (cp >= 0x1AB0 && cp <= 0x1AFF) ||
         (cp >= 0x1DC0 && cp <= 0x1DFF) || (cp >= 0x20D0 && cp <= 0x20FF) ||
         (cp >= 0xFE20 && cp <= 0xFE2F) || cp == 0x200B || cp == 0x200D ||
         (cp >= 0xFE00 && cp <= 0xFE0F);
}

std::string hex_byte(unsigned char b) {
  char buf[8];
  std::snprintf(buf, sizeof buf, "0x%02x", static_cast<unsigned>(b));
  return buf;
}

std::string control_name(uint32_t cp) {
  switch (cp) {
    case '\t':
      return "a tab";
    case '\n':
      return "a newline";
    case '\r':
      return "a carriage return";
    case 0:
      return "a NUL byte";
    default: {
      char buf[16];
      std::snprintf(buf, sizeof buf, "U+%04X", static_cast<unsigned>(cp));
      return std::string("control character ") + buf;
    }
  }
}

}  // namespace

std::string name_text_problem(const std::string& text) {
  for (size_t i = 0; i < text.size();) {
    uint32_t cp = 0;
    const size_t len = core::decode_utf8(text, i, cp);
    if (len == 0)
      return "byte " + std::to_string(i) + " (" + hex_byte(static_cast<unsigned char>(text[i])) +
             ") is not valid UTF-8";
    if (cp < 0x20 || cp == 0x7F || (cp >= 0x80 && cp <= 0x9F))
      return "contains " + control_name(cp) + " (byte " + std::to_string(i) + ")";
    i += len;
  }
  if (!text.empty() && (text.front() == ' ' || text.back() == ' '))
    return text.front() == ' ' ? "starts with a space" : "ends with a space";
  return "";
}

std::string valid_utf8(const std::string& text) {
  std::string out;
  out.reserve(text.size());
  for (size_t i = 0; i < text.size();) {
    uint32_t cp = 0;
    const size_t len = core::decode_utf8(text, i, cp);
    if (len == 0) {
      out += "\xEF\xBF\xBD";  // U+FFFD
      ++i;
    } else {
      out.append(text, i, len);
      i += len;
    }
  }
  return out;
}

std::string escaped(const std::string& text) {
  std::string out;
  for (size_t i = 0; i < text.size();) {
    uint32_t cp = 0;
    const size_t len = core::decode_utf8(text, i, cp);
    const bool control = len != 0 && (cp < 0x20 || cp == 0x7F || (cp >= 0x80 && cp <= 0x9F));
    if (len != 0 && !control) {
      out.append(text, i, len);
      i += len;
      continue;
    }
    if (cp == '\t' && len) out += "\\t";
    else if (cp == '\n' && len) out += "\\n";
    else if (cp == '\r' && len) out += "\\r";
    else
      for (size_t k = 0; k < std::max<size_t>(len, 1); ++k) {
        char buf[8];
        std::snprintf(buf, sizeof buf, "\\x%02x", static_cast<unsigned>(static_cast<unsigned char>(text[i + k])));
        out += buf;
      }
    i += std::max<size_t>(len, 1);
  }
  return out;
}

size_t display_width(const std::string& text) {
  size_t width = 0;
  for (size_t i = 0; i < text.size();) {
    uint32_t cp = 0;
    const size_t len = core::decode_utf8(text, i, cp);
    if (len == 0) {
      ++width, ++i;
      continue;
    }
    width += is_combining(cp) ? 0 : is_wide(cp) ? 2 : 1;
    i += len;
  }
  return width;
}

std::string json_error_text(const std::string& what) {
  if (what.rfind("[json.exception.", 0) == 0) {
    const size_t end = what.find("] ");
    if (end != std::string::npos) return what.substr(end + 2);
  }
  return what;
}

}  // namespace liftkit::data
