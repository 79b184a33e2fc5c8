// The TOML config loader: text -> parse_toml -> config_from_toml (train/config.h). Accepted
// configs must survive config_to_toml and read back to the same resolved text.
#include "train/config.h"
#include "tests/fuzz/fuzz_util.h"

using namespace liftkit;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text = fuzz::text_of(data, size);
  std::string resolved;
  fuzz::accepts([&] {
    const train::TomlDocument doc = train::parse_toml(text, "fuzz.toml");
    resolved = train::config_to_toml(train::config_from_toml(doc));
  });
  if (resolved.empty()) return 0;
  // What liftkit writes as a run's config.toml must read back, unchanged.
  std::string again;
  try {
    again = train::config_to_toml(train::config_from_toml(train::parse_toml(resolved, "resolved.toml")));
  } catch (const Error& e) {
    fuzz::check(false, "config_to_toml output is refused when read back", e.what() + std::string("\n") + resolved);
  }
  fuzz::check(again == resolved, "config_to_toml -> config_from_toml is not a fixed point", resolved + "\n---\n" + again);
  return 0;
}
