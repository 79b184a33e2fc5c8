// The path-role tags of cli/commands.h: a table from option to role, read after parsing.
#include <CLI/CLI.hpp>
#include <map>

#include "cli/commands.h"

namespace liftkit::cli {
namespace {

std::map<const CLI::Option*, core::PathRole>& roles() {
  static std::map<const CLI::Option*, core::PathRole> table;
  return table;
}

CLI::Option* tag(CLI::Option* option, core::PathRole role) {
  roles()[option] = role;
  return option;
}

}  // namespace

CLI::Option* input_file(CLI::Option* option) { return tag(option, core::PathRole::InputFile); }
CLI::Option* output_file(CLI::Option* option) { return tag(option, core::PathRole::OutputFile); }
CLI::Option* output_dir(CLI::Option* option) { return tag(option, core::PathRole::OutputDir); }

std::vector<core::PathUse> given_paths(const CLI::App& leaf) {
  std::vector<core::PathUse> uses;
  for (const CLI::Option* option : leaf.get_options()) {
    const auto it = roles().find(option);
    if (it == roles().end() || option->count() == 0) continue;
    for (const std::string& path : option->results()) uses.push_back({option->get_name(), path, it->second});
  }
  return uses;
}

}  // namespace liftkit::cli
