// UTF-8 decoding, once for every reader of text (data names, TOML documents).
#pragma once

#include <cstddef>
#include <cstdint>
#include <string_view>

namespace liftkit::core {

// Decodes the code point at text[i] into `cp`; returns its length in bytes (1-4), or 0 when
// the bytes there are not well-formed UTF-8: a stray continuation byte, a truncated
// sequence, an overlong form, a UTF-16 surrogate or a value past U+10FFFF.
size_t decode_utf8(std::string_view text, size_t i, uint32_t& cp);

// Offset of the first byte of `text` that does not begin a well-formed UTF-8 sequence, or
// std::string_view::npos when all of it is well-formed.
size_t first_invalid_utf8(std::string_view text);

}  // namespace liftkit::core
