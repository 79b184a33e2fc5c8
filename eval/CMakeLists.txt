# liftkit_eval: metrics (MPJPE, P-MPJPE, N-MPJPE, MPJVE), whole-sequence evaluation, reports.
add_library(liftkit_eval
  metrics.cpp
  accumulator.cpp
  predict.cpp
  evaluate.cpp
  report.cpp
  bench_eval.cpp
  eval_job.cpp
)
target_link_libraries(liftkit_eval PUBLIC liftkit_models liftkit_data liftkit_core liftkit_include
                      PRIVATE liftkit_warnings fmt::fmt nlohmann_json::nlohmann_json)
liftkit_use_torch(liftkit_eval)
