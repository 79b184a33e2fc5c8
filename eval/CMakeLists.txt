# liftkit_eval: metrics (MPJPE, P-MPJPE, N-MPJPE, MPJVE), whole-sequence evaluation, reports.
file(GLOB LIFTKIT_EVAL_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
if(LIFTKIT_EVAL_SOURCES)
  add_library(liftkit_eval ${LIFTKIT_EVAL_SOURCES})
  target_link_libraries(liftkit_eval PUBLIC liftkit_models liftkit_data liftkit_include
                        PRIVATE liftkit_warnings fmt::fmt nlohmann_json::nlohmann_json)
  liftkit_use_torch(liftkit_eval)
endif()
