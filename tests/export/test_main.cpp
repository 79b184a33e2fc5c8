// GoogleTest entry point for the export suite. Like the CLI, it keeps freed activation
// buffers in the heap instead of returning them to the OS, so that large tensors do not
// page-fault afresh on every allocation.
#include <gtest/gtest.h>
#include <malloc.h>

int main(int argc, char** argv) {
  mallopt(M_MMAP_MAX, 0);  // as cli/main.cpp: glibc refuses a threshold above 32 MiB
  mallopt(M_TRIM_THRESHOLD, -1);
  ::testing::InitGoogleTest(&argc, argv);
  return RUN_ALL_TESTS();
}
