# liftkit_experiments: ablation plans (TOML) run end to end: train and evaluate every run,
# then the published-layout tables. Needs both train and eval, which do not know each other.
add_library(liftkit_experiments compare.cpp plan.cpp report.cpp results.cpp runner.cpp stats.cpp)
target_link_libraries(liftkit_experiments PUBLIC liftkit_train liftkit_eval liftkit_include nlohmann_json::nlohmann_json
                      PRIVATE liftkit_warnings fmt::fmt)
liftkit_use_torch(liftkit_experiments)

# The report page travels inside the binary.
liftkit_embed_text(liftkit_experiments report/report.html experiments/report_template.h liftkit::experiments
                   kReportTemplate)
