// placeholder: being written
#include "cli/commands.h"
namespace liftkit::cli {
void register_data_commands(CLI::App&, CLI::App&, std::vector<Command>&) {}
}
