// UTF-8 checks for names that come from data files (subjects, actions, cameras), and the
// display width that aligns them in tables. Locale-independent.
#pragma once

#include <cstddef>
#include <string>

namespace liftkit::data {

// What is wrong with `text` as a name shown in tables and written to JSON, or "" when
// nothing is: invalid UTF-8 ("byte 3 (0xff) is not valid UTF-8"), a control character
// (tab, newline, DEL, U+0080-U+009F: "contains a tab (byte 5)"), or a leading or trailing
// space. Names that pass print on one line and align by display_width().
std::string name_text_problem(const std::string& text);

// `text` with every byte that is not part of valid UTF-8 replaced by U+FFFD, so that any
// JSON or terminal output built from it is valid UTF-8.
std::string valid_utf8(const std::string& text);

// nlohmann::json's exception text in liftkit's words: without its "[json.exception.
// parse_error.101] " tag, e.g. "parse error at line 1, column 5: syntax error while parsing
// value - invalid literal; last read: 'x'".
std::string json_error_text(const std::string& what);

// `text` for an error message: valid UTF-8 as is, tab/newline/CR as \t \n \r, other
// control characters and invalid bytes as \xNN, so the message stays one readable line.
std::string escaped(const std::string& text);

// Terminal columns `text` takes: 1 per code point, 2 for East Asian wide and fullwidth
// characters (CJK, Hangul, most emoji), 0 for combining marks. Invalid bytes count 1.
size_t display_width(const std::string& text);

}  // namespace liftkit::data
