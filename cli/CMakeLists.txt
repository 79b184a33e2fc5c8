add_executable(liftkit
  main.cpp
  data_commands.cpp
  train_commands.cpp
  eval_commands.cpp
  experiment_commands.cpp
  export_commands.cpp
  motion_commands.cpp
  paths.cpp
)
target_link_libraries(liftkit PRIVATE liftkit_core liftkit_data liftkit_models liftkit_train liftkit_eval
                      liftkit_experiments liftkit_export liftkit_motion liftkit_infer CLI11::CLI11 fmt::fmt
                      nlohmann_json::nlohmann_json liftkit_warnings liftkit_include)
liftkit_use_torch(liftkit)
