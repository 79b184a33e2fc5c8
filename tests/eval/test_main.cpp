// GoogleTest entry point for the evaluation suite; one intra-op thread keeps the tiny
// models' results independent of the machine.
#include <gtest/gtest.h>
#include <torch/torch.h>

int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);
  at::set_num_threads(1);
  return RUN_ALL_TESTS();
}
