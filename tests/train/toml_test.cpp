// The TOML subset: every value type, the strictness, line numbers in errors, overrides and
// value formatting that reads back exactly.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "core/error.h"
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

// Syntax errors are toml++'s: "file:line:column: " and its description.
TEST(Toml, SyntaxErrorsNameFileLineAndColumn) {
  struct Case {
    std::string text, where, what;  // `what`: a fragment of toml++'s description
  };
  const std::vector<Case> cases{
      {"a = 1\nb = \n", "x.toml:2:5: ", "expected value"},
      {"a = 1\n\nb = \"open\n", "x.toml:3:10: ", "control characters"},
      {"a = 1 2\n", "x.toml:1:7: ", "saw '2'"},
      {"a = 1\na = 2\n", "x.toml:2:5: ", "cannot redefine existing integer 'a'"},
      {"[t]\n[u]\n[t]\n", "x.toml:3:1: ", "cannot redefine existing table 't'"},
      {"a.b = 1\n[a]\n", "x.toml:2:1: ", "cannot redefine existing table 'a'"},
      {"[t\n", "x.toml:1:3: ", "expected ']'"},
      {"a = 012\n", "x.toml:1:", "leading zero"},
      {"a = 1__0\n", "x.toml:1:", "underscores"},
      {"a = 1.\n", "x.toml:1:", "expected decimal digit"},
      {"a = .5\n", "x.toml:1:", "expected decimal digit"},
      {"a = 1e\n", "x.toml:1:", "expected decimal digit"},
      {"a = 9223372036854775808\n", "x.toml:1:", "not representable in 64 bits"},
      {"a = 1e999\n", "x.toml:1:", "'1e999'"},
      {"a = True\n", "x.toml:1:5: ", "saw 'T'"},
      {"a = \"\\q\"\n", "x.toml:1:", "unknown escape sequence '\\q'"},
      {"a = \"\\u12\"\n", "x.toml:1:", "expected hex digit"},
      {"a = \"\\uD800\"\n", "x.toml:1:", "surrogates"},
      {"a = \"\xff\"\n", "x.toml:1:", "invalid UTF-8 (byte 0xFF at column 6)"},
      {"a = [1, 2\n", "x.toml:1:", "end-of-file"},
      {"a = [1 2]\n", "x.toml:1:8: ", "expected comma or closing ']'"},
      {"a = \"x\ty\x01\"\n", "x.toml:1:", "control characters"},
      {"= 3\n", "x.toml:1:1: ", "saw '='"},
      {"a 3\n", "x.toml:1:3: ", "expected '='"},
      {"\n\n\nzzz\n", "x.toml:4:4: ", "expected '='"},
  };
  for (const auto& c : cases) {
    const std::string message = parse_error(c.text);
    EXPECT_EQ(message.rfind(c.where, 0), 0u)
        << "input: " << c.text << "\nmessage: " << message << "\nexpected to start: " << c.where;
    EXPECT_NE(message.find(c.what), std::string::npos)
        << "input: " << c.text << "\nmessage: " << message << "\nexpected to contain: " << c.what;
  }
  // The line itself follows, with a caret under the column (a tab stays a tab).
  EXPECT_NE(parse_error("a = 1\n[train]\nepochs = 3x\n").find("\n  epochs = 3x\n            ^"),
            std::string::npos);
  EXPECT_NE(parse_error("\tx = tru\n").find("\n  \tx = tru\n  \t       ^"), std::string::npos);
  // ... unless it is too long to read.
  EXPECT_EQ(parse_error("a = [" + std::string(200, ' ') + "1 2]\n").find('\n'), std::string::npos);
}

// Valid TOML that the document model (tables one level deep, no dates) cannot hold.
TEST(Toml, WhatTheModelCannotHoldIsAnErrorAtItsLine) {
  struct Case {
    std::string text, expected;
  };
  const std::vector<Case> cases{
      {"[[t]]\n", "x.toml:1: arrays of tables ([[...]]) are not supported"},
      {"a = 1\n[[t]]\nx = 1\n", "x.toml:2: arrays of tables"},
      {"a.b = 1\n", "x.toml:1: dotted keys are not supported; put the key under a [a] header"},
      {"[t]\n\nb.c = 1\n", "x.toml:3: dotted keys are not supported"},
      {"[a.b]\nx = 1\n", "x.toml:1: nested tables ([a.b]) are not supported"},
      {"[a]\nx = 1\n[a.b]\n", "x.toml:3: nested tables ([a.b])"},
      {"a = {x = 1}\n", "x.toml:1: inline tables ({...}) are not supported"},
      {"[t]\na = [1,\n  {x = 1}]\n", "x.toml:3: inline tables"},
      {"a = 1979-05-27\n", "x.toml:1: dates and times are not supported"},
      {"a = 07:32:00\n", "x.toml:1: dates and times"},
      {"a = [\"x\",\n  1979-05-27T07:32:00Z]\n", "x.toml:2: dates and times"},
      {"a = inf\n", "x.toml:1: inf and nan are not allowed"},
      {"a = -inf\n", "inf and nan"},
      {"a = nan\n", "inf and nan"},
      {"\"a b\" = 1\n", "x.toml:1: key 'a b' must be a bare key"},
      {"\n[\"a.b\"]\n", "x.toml:2: table name 'a.b' must be a bare key"},
  };
  for (const auto& c : cases) {
    const std::string message = parse_error(c.text);
    EXPECT_NE(message.find(c.expected), std::string::npos)
        << "input: " << c.text << "\nmessage: " << message
        << "\nexpected to contain: " << c.expected;
  }
}

// Deep nesting is refused before toml++ parses it: toml++ 3.3 itself overflows the stack on
// a key of ~35,000 dotted parts.
TEST(Toml, PathologicalNestingIsRefusedNotACrash) {
  auto nested = [](int n) { return std::string(n, '[') + std::string(n, ']'); };
  auto dotted = [](int n) {
    std::string k = "a";
    for (int i = 1; i < n; ++i) k += ".a";
    return k;
  };
  // 64 levels of arrays are a value; 65 are not.
  const TomlDocument doc = parse_toml("a = " + nested(64) + "\n", "x.toml");
  const TomlValue* v = &doc.tables[0].find("a")->value;
  for (int depth = 1; depth < 64; ++depth) {
    ASSERT_EQ(v->array.size(), 1u) << depth;
    v = &v->array[0];
  }
  EXPECT_EQ(v->kind, TomlValue::Kind::Array);
  EXPECT_TRUE(v->array.empty());
  const std::string too_deep = "arrays and inline tables nested more than 64 levels deep";
  EXPECT_NE(parse_error("a = 1\nb = " + nested(65) + "\n").find("x.toml:2: " + too_deep),
            std::string::npos);
  EXPECT_NE(parse_error("a = " + nested(30000) + "\n").find("x.toml:1: " + too_deep),
            std::string::npos);
  EXPECT_NE(parse_error("a = " + std::string(30000, '{')).find("nested more than 64"),
            std::string::npos);
  const std::string key = dotted(100000);
  for (const std::string& text :
       {key + " = 1\n", "[" + key + "]\n", "[[" + key + "]]\n", "a = {" + key + " = 1}\n"}) {
    EXPECT_NE(parse_error(text).find("x.toml:1: a key or table name with more than 64 dotted "
                                     "parts"),
              std::string::npos)
        << text.substr(0, 20);
  }
  EXPECT_THROW(parse_toml_value(nested(100), "--set a.b=..."), Error);
  // Brackets, dots and quotes inside strings and comments are text, not structure.
  const std::string brackets = std::string(100, '[') + std::string(100, '.');
  const TomlDocument quoted = parse_toml(
      "a = \"" + brackets + "\\\"\"  # " + brackets + "\n" +    // a = "...\""  # ...
      "b = '" + brackets + "'\n" +                            // b = '...'
      "c = \"\"\"\n" + brackets + "\"\"\"\"\"\n" +            // c = """\n...""""" (ends in "")
      "d = '''" + brackets + "''''\n" +                       // d = '''...'''' (ends in ')
      "e = [1.5, 2.5, 3.5]\n",
      "x.toml");
  EXPECT_EQ(quoted.tables[0].find("a")->value.string, brackets + "\"");
  EXPECT_EQ(quoted.tables[0].find("b")->value.string, brackets);
  EXPECT_EQ(quoted.tables[0].find("c")->value.string, brackets + "\"\"");
  EXPECT_EQ(quoted.tables[0].find("d")->value.string, brackets + "'");
  EXPECT_EQ(quoted.tables[0].find("e")->origin, "x.toml:6");
}

// TOML that the hand-written subset refused and toml++ reads; each means what TOML says.
TEST(Toml, AcceptsTheRestOfTomlsScalars) {
  const TomlDocument doc = parse_toml(
      "\"quoted\" = 1\n"
      "lit = 'C:\\no\\escapes'\n"
      "multi = \"\"\"\nline 1\nline 2\"\"\"\n"
      "hex = 0x1F\n"
      "oct = 0o17\n"
      "bin = 0b101\n"
      "neg_zero = -0.0\n"
      "mixed = [1, \"x\", [true]]\n",
      "x.toml");
  const TomlTable& root = doc.tables[0];
  EXPECT_EQ(root.find("quoted")->value.integer, 1);
  EXPECT_EQ(root.find("lit")->value.string, "C:\\no\\escapes");
  EXPECT_EQ(root.find("multi")->value.string, "line 1\nline 2");
  EXPECT_EQ(root.find("hex")->value.integer, 31);
  EXPECT_EQ(root.find("oct")->value.integer, 15);
  EXPECT_EQ(root.find("bin")->value.integer, 5);
  EXPECT_EQ(root.find("neg_zero")->value.kind, TomlValue::Kind::Float);
  EXPECT_TRUE(root.find("mixed")->value.array[2].array[0].boolean);
  // The line of the key, also after a multi-line value.
  EXPECT_EQ(root.find("hex")->origin, "x.toml:6");
}

// toml++ keeps keys sorted; the document keeps the file's order.
TEST(Toml, TablesAndKeysKeepFileOrder) {
  const TomlDocument doc =
      parse_toml("z = 1\nb = 2\n[train]\nlr = 1.0\nepochs = 3\n[data]\nx = 1\n", "x.toml");
  ASSERT_EQ(doc.tables.size(), 3u);
  EXPECT_EQ(doc.tables[0].origin, "x.toml:1");
  EXPECT_EQ(doc.tables[1].name, "train");
  EXPECT_EQ(doc.tables[1].origin, "x.toml:3");
  EXPECT_EQ(doc.tables[2].name, "data");
  EXPECT_EQ(doc.tables[0].entries[0].key, "z");
  EXPECT_EQ(doc.tables[0].entries[1].key, "b");
  EXPECT_EQ(doc.tables[1].entries[0].key, "lr");
  EXPECT_EQ(doc.tables[1].entries[1].key, "epochs");
}

TEST(Toml, MissingFileIsAnError) {
  const std::string message = error_of([] { read_toml_file("/nonexistent/dir/run.toml"); });
  EXPECT_NE(message.find("/nonexistent/dir/run.toml: no such file; expected a TOML config file"), std::string::npos)
      << message;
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
  for (const std::string bad : {"train.epochs", "=5", "train.=5", "a.b.c=1", "train.epochs=fi ve",
                                "train.epochs=5 6", "train.epochs=5\nx = 6", "train.epochs=5\n[t]",
                                "train.epochs={a = 1}", "train.epochs=1979-05-27", "train.epochs=5five"}) {
    EXPECT_THROW(apply_toml_override(doc, bad), UsageError) << bad;
  }
  try {
    apply_toml_override(doc, "train.epochs=fi ve");
  } catch (const UsageError& e) {
    EXPECT_NE(std::string(e.what()).find("--set train.epochs=fi ve"), std::string::npos) << e.what();
  }
}

// `--set train.precision=bf16`: a bare word is a string (quotes optional); true, false,
// inf and nan keep their TOML meaning.
TEST(Toml, BareWordOverridesAreStrings) {
  TomlDocument doc = parse_toml("", "x.toml");
  apply_toml_override(doc, "train.precision=bf16");
  apply_toml_override(doc, "model.family=\"gcn_attention\"");
  apply_toml_override(doc, "model.causal=true");
  EXPECT_THROW(apply_toml_override(doc, "train.lr=inf"), UsageError);  // TOML's inf, refused as before
  const TomlTable* train = doc.find("train");
  ASSERT_NE(train, nullptr);
  EXPECT_EQ(train->find("precision")->value.kind, TomlValue::Kind::String);
  EXPECT_EQ(train->find("precision")->value.string, "bf16");
  EXPECT_EQ(doc.find("model")->find("family")->value.string, "gcn_attention");
  EXPECT_EQ(doc.find("model")->find("causal")->value.kind, TomlValue::Kind::Boolean);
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

// Issue 9 D1: a 30,000-level array through --set is refused (not a stack overflow) with a
// message that says what is wrong, instead of echoing 60,000 brackets back.
TEST(Toml, DeeplyNestedSetValueIsRefusedWithAShortMessage) {
  const int n = 30000;
  const std::string assignment =
      "model.filter_widths=" + std::string(n, '[') + "3" + std::string(n, ']');
  TomlDocument doc = parse_toml("[model]\nchannels = 8\n", "x.toml");
  std::string message;
  try {
    apply_toml_override(doc, assignment);
  } catch (const UsageError& e) {
    message = e.what();
  }
  EXPECT_NE(message.find("--set model.filter_widths=[[["), std::string::npos) << message.substr(0, 200);
  EXPECT_NE(message.find("nested more than 64 levels deep"), std::string::npos) << message.substr(0, 200);
  EXPECT_NE(message.find("(60021 characters)"), std::string::npos) << message.substr(0, 200);
  EXPECT_LT(message.size(), 200u) << message.substr(0, 200);
  // A short assignment is quoted whole.
  message.clear();
  try {
    apply_toml_override(doc, "model.channels=[1,");
  } catch (const UsageError& e) {
    message = e.what();
  }
  EXPECT_EQ(message.rfind("--set model.channels=[1,: ", 0), 0u) << message;
}

// Issue 9 D17: TOML text must be UTF-8; a stray byte in a string or a comment is refused at
// its file:line, in a file and through --set, before it can reach a run name or a report.
TEST(Toml, InvalidUtf8IsRefusedAtItsLine) {
  for (const std::string bad : {"\xFF", "\xC3", "\xC0\xAF", "\xED\xA0\x80", "\xF4\x90\x80\x80",
                                "\xE2\x82", "\x80"}) {
    const std::string in_string = parse_error("a = 1\ndescription = \"caf" + bad + "\"\n");
    EXPECT_NE(in_string.find("x.toml:2: invalid UTF-8 (byte 0x"), std::string::npos) << in_string;
    const std::string in_comment = parse_error("a = 1\n\nb = 2  # " + bad + "\n");
    EXPECT_NE(in_comment.find("x.toml:3: invalid UTF-8"), std::string::npos) << in_comment;
  }
  EXPECT_NE(parse_error("a = \"x\xFFy\"\n").find("(byte 0xFF at column 7)"), std::string::npos);
  TomlDocument doc = parse_toml("", "x.toml");
  EXPECT_THROW(apply_toml_override(doc, "description=\"\xFF\""), UsageError);
  // Well-formed multi-byte text of every length is fine.
  const std::string good = "caf\xC3\xA9 \xE2\x82\xAC \xF0\x9F\x98\x80 \xEF\xBF\xBD";
  EXPECT_EQ(parse_toml("a = \"" + good + "\"\n", "x.toml").tables[0].find("a")->value.string, good);
}

// Plans may hold inline tables (experiments/plan.h sweeps): keys in file order, values of the
// other kinds; a table inside one is still refused at its line, and format_toml_value reads back.
TEST(Toml, InlineTablesOnlyWhenAsked) {
  const std::string text = "[x]\nsweep = { \"model.channels\" = [256, 128], \"a.b\" = \"s\", \"train.lr\" = [1e-3] }\n";
  EXPECT_THROW(parse_toml(text, "x.toml"), Error);
  const TomlDocument doc = parse_toml(text, "x.toml", /*inline_tables=*/true);
  const TomlValue& v = doc.find("x")->find("sweep")->value;
  ASSERT_EQ(v.kind, TomlValue::Kind::Table);
  EXPECT_EQ(v.table_keys, (std::vector<std::string>{"model.channels", "a.b", "train.lr"}));  // file order
  ASSERT_EQ(v.array.size(), 3u);
  EXPECT_EQ(v.array[0].array[1].integer, 128);
  EXPECT_EQ(std::string(kind_name(v.kind)), "table");
  const std::string formatted = format_toml_value(v);
  EXPECT_EQ(formatted, "{ \"model.channels\" = [256, 128], \"a.b\" = \"s\", \"train.lr\" = [0.001] }");
  const TomlDocument again = parse_toml("[x]\nsweep = " + formatted + "\n", "y.toml", true);
  EXPECT_EQ(format_toml_value(again.find("x")->find("sweep")->value), formatted);
  for (const auto& [bad, expected] : std::vector<std::pair<std::string, std::string>>{
           {"a = { b = { c = 1 } }\n", "x.toml:1: 'b' holds a table"},
           {"a = { b.c = 1 }\n", "x.toml:1: 'b' holds a table"},
           {"a = { b = [ { c = 1 } ] }\n", "x.toml:1: inline tables hold strings, numbers, booleans and arrays"},
           {"a = [ { c = 1 } ]\n", "x.toml:1: inline tables hold"}}) {
    std::string message;
    try {
      parse_toml(bad, "x.toml", true);
    } catch (const Error& e) {
      message = e.what();
    }
    EXPECT_NE(message.find(expected), std::string::npos) << bad << message;
  }
}

}  // namespace
}  // namespace liftkit::train
