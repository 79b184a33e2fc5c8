// The TOML subset: every value type, the strictness, line numbers in errors, overrides and
// value formatting that reads back exactly.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "data/error.h"
#include "train/toml.h"

namespace liftkit::train {
namespace {

// The message of the liftkit::Error that `f` throws ("" when it throws none).
template <class F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

std::string parse_error(const std::string& text) {
  return error_of([&] { parse_toml(text, "x.toml"); });
}

TEST(Toml, ParsesEveryValueType) {
  const TomlDocument doc = parse_toml(
      "# leading comment\n"
      "title = \"run\"   # trailing comment\n"
      "\n"
      "[a]\n"
      "s = \"tab\\there \\\"q\\\" back\\\\slash \\u00e9 \\U0001F600\"\n"
      "i = -42\n"
      "big = 1_000_000\n"
      "f = 3.25\n"
      "e = 1e-3\n"
      "g = -2.5E+2\n"
      "t = true\n"
      "n = false\n"
      "arr = [1, 2, 3]\n"
      "strs = [\"S1\", \"S5\",]\n"
      "empty = []\n"
      "multi = [\n"
      "  3,  # first\n"
      "  5\n"
      "]\n"
      "nested = [[1, 2], [3]]\n",
      "x.toml");
  ASSERT_EQ(doc.tables.size(), 2u);
  EXPECT_EQ(doc.tables[0].name, "");
  EXPECT_EQ(doc.tables[0].find("title")->value.string, "run");
  const TomlTable& a = *doc.find("a");
  EXPECT_EQ(a.find("s")->value.string, "tab\there \"q\" back\\slash \xC3\xA9 \xF0\x9F\x98\x80");
  EXPECT_EQ(a.find("i")->value.kind, TomlValue::Kind::Integer);
  EXPECT_EQ(a.find("i")->value.integer, -42);
  EXPECT_EQ(a.find("big")->value.integer, 1000000);
  EXPECT_EQ(a.find("f")->value.kind, TomlValue::Kind::Float);
  EXPECT_DOUBLE_EQ(a.find("f")->value.floating, 3.25);
  EXPECT_DOUBLE_EQ(a.find("e")->value.floating, 1e-3);
  EXPECT_DOUBLE_EQ(a.find("g")->value.floating, -250.0);
  EXPECT_TRUE(a.find("t")->value.boolean);
  EXPECT_EQ(a.find("n")->value.kind, TomlValue::Kind::Boolean);
  EXPECT_FALSE(a.find("n")->value.boolean);
  ASSERT_EQ(a.find("arr")->value.array.size(), 3u);
  EXPECT_EQ(a.find("arr")->value.array[2].integer, 3);
  ASSERT_EQ(a.find("strs")->value.array.size(), 2u);
  EXPECT_EQ(a.find("strs")->value.array[1].string, "S5");
  EXPECT_TRUE(a.find("empty")->value.array.empty());
  ASSERT_EQ(a.find("multi")->value.array.size(), 2u);
  EXPECT_EQ(a.find("multi")->value.array[1].integer, 5);
  EXPECT_EQ(a.find("nested")->value.array[0].array[1].integer, 2);
  // Origins carry file and line.
  EXPECT_EQ(a.find("i")->origin, "x.toml:6");
  EXPECT_EQ(a.find("nested")->origin, "x.toml:20");
  EXPECT_EQ(a.origin, "x.toml:4");
}

TEST(Toml, AcceptsCrlfAndIntegerEdgeCases) {
  const TomlDocument doc = parse_toml("a = 0\r\nb = +7\r\nc = 9223372036854775807\r\n", "x.toml");
  EXPECT_EQ(doc.tables[0].find("a")->value.integer, 0);
  EXPECT_EQ(doc.tables[0].find("b")->value.integer, 7);
  EXPECT_EQ(doc.tables[0].find("c")->value.integer, std::numeric_limits<int64_t>::max());
}

TEST(Toml, ErrorsNameFileAndLine) {
  struct Case {
    std::string text, expected;
  };
  const std::vector<Case> cases{
      {"a = 1\nb = \n", "x.toml:2: expected a value"},
      {"a = 1\n\nb = \"open\n", "x.toml:3: unterminated string"},
      {"a = 1 2\n", "x.toml:1: expected the end of the line"},
      {"a = 1\na = 2\n", "x.toml:2: duplicate key 'a' (first defined at x.toml:1)"},
      {"[t]\n[u]\n[t]\n", "x.toml:3: table [t] is defined twice (first at line 1)"},
      {"[t\n", "x.toml:1: expected ']'"},
      {"[[t]]\n", "arrays of tables"},
      {"a.b = 1\n", "x.toml:1: dotted keys are not supported"},
      {"\"a\" = 1\n", "quoted keys are not supported"},
      {"a = 'lit'\n", "literal strings"},
      {"a = {x = 1}\n", "inline tables"},
      {"a = 0x1F\n", "hexadecimal"},
      {"a = 012\n", "leading zeros"},
      {"a = 1__0\n", "got '1__0'"},
      {"a = 1.\n", "got '1.'"},
      {"a = .5\n", "got '.5'"},
      {"a = 1e\n", "got '1e'"},
      {"a = inf\n", "inf and nan"},
      {"a = nan\n", "inf and nan"},
      {"a = 9223372036854775808\n", "64-bit range"},
      {"a = 1e999\n", "float out of range"},
      {"a = True\n", "got 'True'"},
      {"a = \"\\q\"\n", "unknown escape '\\q'"},
      {"a = \"\\u12\"\n", "hex digits"},
      {"a = \"\\uD800\"\n", "Unicode scalar"},
      {"a = [1, 2\n", "unterminated array"},
      {"a = [1 2]\n", "expected ',' or ']'"},
      {"a = \"\"\"x\"\"\"\n", "multi-line strings"},
      {"a = \"x\ty\x01\"\n", "control character"},
      {"= 3\n", "x.toml:1: expected a key"},
      {"a 3\n", "expected '=' after key 'a'"},
      {"\n\n\nzzz\n", "x.toml:4: expected '=' after key 'zzz'"},
  };
  for (const auto& c : cases) {
    const std::string message = parse_error(c.text);
    EXPECT_NE(message.find(c.expected), std::string::npos)
        << "input: " << c.text << "\nmessage: " << message << "\nexpected to contain: " << c.expected;
  }
}

TEST(Toml, MissingFileIsAnError) {
  const std::string message = error_of([] { read_toml_file("/nonexistent/dir/run.toml"); });
  EXPECT_NE(message.find("/nonexistent/dir/run.toml: cannot open"), std::string::npos) << message;
}

TEST(Toml, OverridesReplaceOrAdd) {
  TomlDocument doc = parse_toml("[train]\nepochs = 60\n", "x.toml");
  apply_toml_override(doc, "train.epochs=5");
  apply_toml_override(doc, "train.lr = 2.5e-4");
  apply_toml_override(doc, "data.subjects_train=[\"S1\",\"S5\"]");
  apply_toml_override(doc, "description=\"hi\"");
  const TomlTable& train = *doc.find("train");
  ASSERT_EQ(train.entries.size(), 2u);
  EXPECT_EQ(train.find("epochs")->value.integer, 5);
  EXPECT_EQ(train.find("epochs")->origin, "--set train.epochs=5");
  EXPECT_DOUBLE_EQ(train.find("lr")->value.floating, 2.5e-4);
  EXPECT_EQ(doc.find("data")->find("subjects_train")->value.array[1].string, "S5");
  EXPECT_EQ(doc.tables[0].find("description")->value.string, "hi");
}

TEST(Toml, MalformedOverridesAreUsageErrors) {
  TomlDocument doc = parse_toml("", "x.toml");
  for (const std::string bad : {"train.epochs", "=5", "train.=5", "a.b.c=1", "train.epochs=five",
                                "train.epochs=5 6"}) {
    EXPECT_THROW(apply_toml_override(doc, bad), UsageError) << bad;
  }
  try {
    apply_toml_override(doc, "train.epochs=five");
  } catch (const UsageError& e) {
    EXPECT_NE(std::string(e.what()).find("--set train.epochs=five"), std::string::npos) << e.what();
  }
}

TEST(Toml, FormattedValuesReadBackExactly) {
  const std::vector<double> floats{0.1, 1e-3, 0.95, 1.0 / 3.0, 6.02214076e23, -2.5, 100.0, 5e-324,
                                   std::numeric_limits<double>::max()};
  for (double f : floats) {
    const std::string text = format_toml_value(TomlValue::of_float(f));
    const TomlValue back = parse_toml_value(text, "test");
    ASSERT_EQ(back.kind, TomlValue::Kind::Float) << text;
    EXPECT_EQ(back.floating, f) << text;
  }
  EXPECT_EQ(format_toml_value(TomlValue::of_float(100.0)), "100.0");
  EXPECT_EQ(format_toml_value(TomlValue::of_float(0.1)), "0.1");

  const std::string tricky = "quote \" back \\ newline \n tab \t bell \x07 \xC3\xA9";
  const TomlValue back = parse_toml_value(format_toml_value(TomlValue::of_string(tricky)), "test");
  EXPECT_EQ(back.string, tricky);

  const TomlValue arr = TomlValue::of_array({TomlValue::of_integer(-3), TomlValue::of_boolean(true),
                                             TomlValue::of_string("S11")});
  EXPECT_EQ(format_toml_value(arr), "[-3, true, \"S11\"]");
}

}  // namespace
}  // namespace liftkit::train
