// Escaping text for the markup liftkit writes: the SVG loss plot and the HTML viewer page.
#pragma once

#include <string>

namespace liftkit::core {

// `s` safe inside an HTML/XML/SVG element or a quoted attribute value: & < > " ' become
// character references; every other byte (UTF-8 included) is kept as it is.
std::string markup_escaped(const std::string& s);

}  // namespace liftkit::core
