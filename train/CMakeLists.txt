# liftkit_train: typed run configs (TOML), the trainer, crash-safe checkpoints.
file(GLOB LIFTKIT_TRAIN_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
if(LIFTKIT_TRAIN_SOURCES)
  add_library(liftkit_train ${LIFTKIT_TRAIN_SOURCES})
  target_link_libraries(liftkit_train PUBLIC liftkit_models liftkit_data liftkit_include
                        PRIVATE liftkit_warnings fmt::fmt tomlplusplus::tomlplusplus)
  liftkit_use_torch(liftkit_train)
  # `liftkit models` falls back to the source tree's configs/ when the binary has moved.
  set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/model_table.cpp PROPERTIES
                              COMPILE_DEFINITIONS LIFTKIT_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
