add_executable(liftkit
  main.cpp
  data_commands.cpp
)
target_link_libraries(liftkit PRIVATE liftkit_data CLI11::CLI11 fmt::fmt liftkit_warnings liftkit_include)
liftkit_use_torch(liftkit)
