// GoogleTest entry point for the export suite. Like the CLI, it keeps freed activation
// buffers in the heap instead of returning them to the OS, so that large tensors do not
// page-fault afresh on every allocation, and gives large tensors huge pages (models/memory.h).
#include <gtest/gtest.h>

#include "models/memory.h"

int main(int argc, char** argv) {
  liftkit::models::configure_cpu_memory();  // as cli/main.cpp
  ::testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
