add_executable(liftkit
  main.cpp
  data_commands.cpp
  train_commands.cpp
  eval_commands.cpp
  experiment_commands.cpp
  export_commands.cpp
  motion_commands.cpp
)
target_link_libraries(liftkit PRIVATE liftkit_data liftkit_models CLI11::CLI11 fmt::fmt
                      nlohmann_json::nlohmann_json liftkit_warnings liftkit_include)
if(TARGET liftkit_train)
  target_link_libraries(liftkit PRIVATE liftkit_train)
endif()
if(TARGET liftkit_eval)
  target_link_libraries(liftkit PRIVATE liftkit_eval)
endif()
target_link_libraries(liftkit PRIVATE liftkit_experiments liftkit_export)
liftkit_use_torch(liftkit)
