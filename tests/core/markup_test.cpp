// Markup escaping shared by the SVG plot and the HTML viewer.
#include <gtest/gtest.h>

#include "core/markup.h"

namespace {

using liftkit::core::markup_escaped;

TEST(Markup, EscapesTheFiveSpecialCharacters) {
  EXPECT_EQ(markup_escaped(R"(<a href="x">Tom & 'Jerry'</a>)"),
            "&lt;a href=&quot;x&quot;&gt;Tom &amp; &#39;Jerry&#39;&lt;/a&gt;");
  EXPECT_EQ(markup_escaped("&amp;"), "&amp;amp;");  // escaping is not idempotent, by design
}

TEST(Markup, KeepsOtherBytesIncludingUtf8) {
  EXPECT_EQ(markup_escaped("Walking 1 \xc3\xa9t\xc3\xa9 / 50%"), "Walking 1 \xc3\xa9t\xc3\xa9 / 50%");
  EXPECT_EQ(markup_escaped(""), "");
}

}  // namespace
