# libFuzzer targets (-DLIFTKIT_FUZZ=ON, clang only; the top-level CMakeLists turns on the
# sanitizers and coverage instrumentation for the whole build). Each target links only
# torch-free code: liftkit_data and liftkit_core as built, and the few sources of the
# torch libraries (train/, models/, export/) that it exercises. .ci/fuzz builds and runs
# them; corpus/<target>/ holds the seeds (make_seeds.py writes them), *.dict dictionaries.
set(src ${PROJECT_SOURCE_DIR})

# Torch-free sources of the torch libraries, one object library per reader family.
add_library(liftkit_fuzz_toml OBJECT
  ${src}/train/toml.cpp ${src}/train/toml_values.cpp ${src}/train/config.cpp ${src}/models/options.cpp)
target_link_libraries(liftkit_fuzz_toml PUBLIC liftkit_data fmt::fmt tomlplusplus::tomlplusplus)  # h36m subjects, name checks
add_library(liftkit_fuzz_bvh OBJECT ${src}/export/bvh.cpp)
target_link_libraries(liftkit_fuzz_bvh PUBLIC liftkit_data Eigen3::Eigen fmt::fmt)  # joint-name checks (data/text.h)
foreach(lib liftkit_fuzz_toml liftkit_fuzz_bvh)
  target_link_libraries(${lib} PUBLIC liftkit_include)
endforeach()

set(LIFTKIT_FUZZ_TARGETS "")
function(liftkit_fuzzer name)
  add_executable(${name} ${name}.cpp)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  target_link_libraries(${name} PRIVATE ${ARGN} liftkit_core liftkit_include liftkit_warnings)
  set(LIFTKIT_FUZZ_TARGETS ${LIFTKIT_FUZZ_TARGETS} ${name} PARENT_SCOPE)
endfunction()

liftkit_fuzzer(fuzz_toml_config liftkit_fuzz_toml)
liftkit_fuzzer(fuzz_toml_set liftkit_fuzz_toml)
liftkit_fuzzer(fuzz_dataset liftkit_data HDF5::HDF5)  # builds its inputs with HDF5's C API
liftkit_fuzzer(fuzz_dataset_raw liftkit_data)
liftkit_fuzzer(fuzz_alphapose liftkit_data)
liftkit_fuzzer(fuzz_bvh liftkit_fuzz_bvh)
liftkit_fuzzer(fuzz_zip)  # core/zip_check.cpp is in liftkit_core
# `cmake --build DIR --target liftkit_fuzzers` builds them all.
add_custom_target(liftkit_fuzzers DEPENDS ${LIFTKIT_FUZZ_TARGETS})
