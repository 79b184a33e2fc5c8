# liftkit_experiments: ablation plans (TOML) run end to end: train and evaluate every run,
# then the published-layout tables. Needs both train and eval, which do not know each other.
add_library(liftkit_experiments compare.cpp plan.cpp report.cpp results.cpp runner.cpp stats.cpp)
target_link_libraries(liftkit_experiments PUBLIC liftkit_train liftkit_eval liftkit_include nlohmann_json::nlohmann_json
                      PRIVATE liftkit_warnings fmt::fmt)
liftkit_use_torch(liftkit_experiments)

# The report page (experiments/report/report.html) travels inside the binary.
set(generated ${CMAKE_BINARY_DIR}/generated)
target_include_directories(liftkit_experiments PRIVATE ${generated})
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/report/report.html LIFTKIT_REPORT_TEMPLATE)
file(CONFIGURE OUTPUT ${generated}/experiments/report_template.h
     CONTENT "// Generated from experiments/report/report.html by experiments/CMakeLists.txt.\n#pragma once\nnamespace liftkit::experiments {\ninline constexpr const char* kReportTemplate = R\"LIFTKITHTML(@LIFTKIT_REPORT_TEMPLATE@)LIFTKITHTML\";\n}\n"
     @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/report/report.html)
