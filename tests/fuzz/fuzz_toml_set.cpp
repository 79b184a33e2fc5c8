// `--set table.key=value` overrides (apply_toml_override), applied to a valid config, then
// converted (config_from_toml). The input holds one assignment per NUL-separated part. An
// accepted value must format (format_toml_value) to text that parses back to the same value.
#include <string_view>
#include <vector>

#include "train/config.h"
#include "train/toml.h"
#include "tests/fuzz/fuzz_util.h"

using namespace liftkit;

namespace {

const char* const kBase = R"(description = "fuzz base"
[model]
family = "videopose3d"
channels = 16
[data]
subjects_train = ["S1"]
subjects_test = ["S9"]
[synth]
frames = 10
[train]
epochs = 1
)";

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const train::TomlDocument base = train::parse_toml(kBase, "base.toml");
  train::TomlDocument doc = base;
  const std::string input = fuzz::text_of(data, size);
  std::vector<std::string> assignments;
  for (size_t begin = 0;;) {
    const size_t end = input.find('\0', begin);
    assignments.push_back(input.substr(begin, end == std::string::npos ? std::string::npos : end - begin));
    if (end == std::string::npos || assignments.size() >= 8) break;
    begin = end + 1;
  }
  for (const std::string& a : assignments) {
    const bool ok = fuzz::accepts([&] { train::apply_toml_override(doc, a); });
    if (!ok) continue;
    // The value just applied round-trips through its TOML text; a value TOML refuses was
    // accepted as a bare word, i.e. a string (`--set train.precision=bf16`).
    const size_t eq = a.find('=');
    const std::string value_text = a.substr(eq + 1);
    const size_t b = value_text.find_first_not_of(" \t"), e = value_text.find_last_not_of(" \t");
    const std::string raw = b == std::string::npos ? std::string() : value_text.substr(b, e - b + 1);
    train::TomlValue value;
    if (!fuzz::accepts([&] { value = train::parse_toml_value(value_text, "again"); })) {
      fuzz::check(train::is_bare_word_value(raw), "an accepted --set value is neither TOML nor a bare word", a);
      value = train::TomlValue::of_string(raw);
    }
    const std::string formatted = train::format_toml_value(value);
    train::TomlValue back;
    fuzz::check(fuzz::accepts([&] { back = train::parse_toml_value(formatted, "formatted"); }),
                "format_toml_value gives text parse_toml_value refuses", formatted);
    fuzz::check(train::format_toml_value(back) == formatted, "format_toml_value does not round-trip",
                formatted + " -> " + train::format_toml_value(back));
  }
  fuzz::accepts([&] { train::config_from_toml(doc); });
  return 0;
}
