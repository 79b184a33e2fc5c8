# Model families, their layers and checkpoints; small channel counts keep it to seconds.
add_executable(liftkit_models_tests
  test_main.cpp
  layers_test.cpp
  temporal_model_test.cpp
  equivalence_test.cpp
  registry_test.cpp
  checkpoint_test.cpp
  overfit_test.cpp
  family_contract_test.cpp
  bf16_test.cpp
  memory_test.cpp
)
target_link_libraries(liftkit_models_tests PRIVATE liftkit_models GTest::gtest liftkit_warnings
                      fmt::fmt)
liftkit_use_torch(liftkit_models_tests)
add_test(NAME models COMMAND liftkit_models_tests)
