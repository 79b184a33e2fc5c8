# libFuzzer targets (-DLIFTKIT_FUZZ=ON, clang only; the top-level CMakeLists turns on the
# sanitizers and coverage instrumentation for the whole build). Each target links only
# torch-free libraries as built: liftkit_config, liftkit_motion, liftkit_data, liftkit_core.
# .ci/fuzz builds and runs them; corpus/<target>/ holds the seeds (make_seeds.py writes them), *.dict dictionaries.
set(LIFTKIT_FUZZ_TARGETS "")
function(liftkit_fuzzer name)
  add_executable(${name} ${name}.cpp)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  target_link_libraries(${name} PRIVATE ${ARGN} liftkit_core liftkit_include liftkit_warnings)
  set(LIFTKIT_FUZZ_TARGETS ${LIFTKIT_FUZZ_TARGETS} ${name} PARENT_SCOPE)
endfunction()

liftkit_fuzzer(fuzz_toml_config liftkit_config)  # torch-free: train/config.h and the TOML layer
liftkit_fuzzer(fuzz_toml_set liftkit_config)
liftkit_fuzzer(fuzz_dataset liftkit_data HDF5::HDF5)  # builds its inputs with HDF5's C API
liftkit_fuzzer(fuzz_dataset_raw liftkit_data)
liftkit_fuzzer(fuzz_alphapose liftkit_data)
liftkit_fuzzer(fuzz_bvh liftkit_motion)
liftkit_fuzzer(fuzz_zip)  # core/zip_check.cpp is in liftkit_core
# `cmake --build DIR --target liftkit_fuzzers` builds them all.
add_custom_target(liftkit_fuzzers DEPENDS ${LIFTKIT_FUZZ_TARGETS})
