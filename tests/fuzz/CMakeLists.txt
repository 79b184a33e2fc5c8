# libFuzzer targets (-DLIFTKIT_FUZZ=ON, clang only): each compiles just the torch-free
# sources it exercises, with coverage, AddressSanitizer and UndefinedBehaviorSanitizer.
# .ci/fuzz builds and runs them; corpus/<target>/ holds the seeds (make_seeds.py writes
# them), <target>.dict a dictionary where one helps.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "LIFTKIT_FUZZ needs clang's libFuzzer: configure with CC=clang CXX=clang++")
endif()

set(liftkit_fuzz_flags -fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined
                       -fno-omit-frame-pointer -g)
set(src ${PROJECT_SOURCE_DIR})

# The code under test, instrumented for coverage (one object library per reader family);
# liftkit_core (atomic writes, torch-free) is linked as it is.
add_library(liftkit_fuzz_toml OBJECT
  ${src}/train/toml.cpp ${src}/train/toml_values.cpp ${src}/train/config.cpp ${src}/models/options.cpp)
target_link_libraries(liftkit_fuzz_toml PUBLIC fmt::fmt tomlplusplus::tomlplusplus)
add_library(liftkit_fuzz_data OBJECT
  ${src}/data/dataset_io.cpp ${src}/data/validate.cpp ${src}/data/array.cpp
  ${src}/data/natural_order.cpp ${src}/data/text.cpp ${src}/data/keypoints_2d.cpp)
target_link_libraries(liftkit_fuzz_data PUBLIC HDF5::HDF5 fmt::fmt nlohmann_json::nlohmann_json)
add_library(liftkit_fuzz_bvh OBJECT ${src}/export/bvh.cpp)
target_link_libraries(liftkit_fuzz_bvh PUBLIC Eigen3::Eigen fmt::fmt)
foreach(lib liftkit_fuzz_toml liftkit_fuzz_data liftkit_fuzz_bvh)
  target_compile_options(${lib} PRIVATE ${liftkit_fuzz_flags})
  target_link_libraries(${lib} PUBLIC liftkit_include)
endforeach()

set(LIFTKIT_FUZZ_TARGETS "")
function(liftkit_fuzzer name)
  add_executable(${name} ${name}.cpp)
  target_compile_options(${name} PRIVATE ${liftkit_fuzz_flags})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_libraries(${name} PRIVATE ${ARGN} liftkit_core liftkit_include liftkit_warnings)
  set(LIFTKIT_FUZZ_TARGETS ${LIFTKIT_FUZZ_TARGETS} ${name} PARENT_SCOPE)
endfunction()

liftkit_fuzzer(fuzz_toml_config liftkit_fuzz_toml)
liftkit_fuzzer(fuzz_toml_set liftkit_fuzz_toml)
liftkit_fuzzer(fuzz_dataset liftkit_fuzz_data)
liftkit_fuzzer(fuzz_dataset_raw liftkit_fuzz_data)
liftkit_fuzzer(fuzz_alphapose liftkit_fuzz_data)
liftkit_fuzzer(fuzz_bvh liftkit_fuzz_bvh)
# `cmake --build DIR --target liftkit_fuzzers` builds them all.
add_custom_target(liftkit_fuzzers DEPENDS ${LIFTKIT_FUZZ_TARGETS})
