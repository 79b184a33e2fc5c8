# liftkit: 3D human pose lifting on LibTorch. One library per top-level folder,
# dependencies one way: core <- data <- models <- train / eval <- experiments / export / motion,
# the CLI on top (docs/architecture.md).
cmake_minimum_required(VERSION 3.20)
project(liftkit VERSION 0.1 LANGUAGES C CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(LIFTKIT_BUILD_TESTS "Build the GoogleTest suites" ON)
option(LIFTKIT_USE_PCH "Share one precompiled torch header between targets" ON)
option(LIFTKIT_USE_CCACHE "Use ccache when it is installed" ON)
option(LIFTKIT_SANITIZE "Build everything with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
option(LIFTKIT_WERROR "Treat compiler warnings in liftkit's own code as errors" OFF)
option(LIFTKIT_FUZZ "Build the libFuzzer targets in tests/fuzz (needs clang; implies LIFTKIT_SANITIZE)" OFF)

if(LIFTKIT_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "LIFTKIT_FUZZ needs clang's libFuzzer: configure with CC=clang CXX=clang++")
  endif()
  # The fuzz targets link the torch-free libraries of this build, so those carry the
  # sanitizers and libFuzzer's coverage instrumentation too (the sanitizer runtime serves
  # the coverage hooks in the test binaries); line tables make reports name source lines.
  set(LIFTKIT_SANITIZE ON)
  add_compile_options(-fsanitize=fuzzer-no-link -gline-tables-only)
endif()
if(LIFTKIT_SANITIZE)
  # Every target, so that inlined code from our headers is instrumented wherever it lands.
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

if(LIFTKIT_USE_CCACHE)
  find_program(LIFTKIT_CCACHE ccache)
  if(LIFTKIT_CCACHE)
    # pch_defines/time_macros let ccache cache translation units that use the PCH; BASEDIR
    # makes paths relative, so build directories side by side share the cache.
    set(CMAKE_CXX_COMPILER_LAUNCHER ${CMAKE_COMMAND} -E env
        CCACHE_SLOPPINESS=pch_defines,time_macros,include_file_mtime,include_file_ctime
        CCACHE_BASEDIR=${CMAKE_SOURCE_DIR}
        ${LIFTKIT_CCACHE})
    set(CMAKE_C_COMPILER_LAUNCHER ${LIFTKIT_CCACHE})
  endif()
endif()

find_package(Torch REQUIRED)
find_package(HDF5 REQUIRED COMPONENTS C)   # the C API only (data/hdf5_handles.h wraps it)
find_package(Eigen3 REQUIRED NO_MODULE)
find_package(CLI11 REQUIRED)
find_package(fmt REQUIRED)
find_package(tomlplusplus 3 REQUIRED)     # compiled mode: tomlplusplus::tomlplusplus
find_package(nlohmann_json 3 REQUIRED)
find_package(ZLIB REQUIRED)                # CRC-32 of checkpoint archives (core/zip_check.h)
# Python runs the VideoPose3D checkpoint reader (python3-torch) and the test helpers
# (python3-numpy/h5py/onnx). Debian's own interpreter is preferred over whatever python3 comes
# first on PATH (a pyenv or venv shim lacks those packages); -DPython3_EXECUTABLE overrides it.
if(NOT DEFINED Python3_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python3_EXECUTABLE /usr/bin/python3 CACHE FILEPATH "Python 3 with numpy, h5py, torch, onnx")
endif()
find_package(Python3 REQUIRED COMPONENTS Interpreter)

# Warnings for our own code; third-party headers come in as system includes.
add_library(liftkit_warnings INTERFACE)
target_compile_options(liftkit_warnings INTERFACE -Wall -Wextra $<$<BOOL:${LIFTKIT_WERROR}>:-Werror>)

# The repository root is the include root: #include "data/dataset.h".
add_library(liftkit_include INTERFACE)
target_include_directories(liftkit_include INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})

# ATen's at::parallel_for is a header template: compiled without OpenMP, it runs every
# liftkit kernel that uses it (fused BN, the graph mixing, dropout, Adam) on one thread
# whatever --threads says. So torch targets compile with -fopenmp and share libtorch's
# libgomp thread pool (the one OpenBLAS uses). GCC only: clang's OpenMP is libomp, a second
# runtime in a process whose libtorch runs on libgomp; clang builds (the sanitizer and fuzz
# build) keep the kernels serial, with the same chunking and so the same results.
add_library(liftkit_openmp INTERFACE)
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  find_package(OpenMP REQUIRED COMPONENTS CXX)
  target_link_libraries(liftkit_openmp INTERFACE OpenMP::OpenMP_CXX)
endif()

# One precompiled <torch/torch.h>, built once and reused by every torch target.
add_library(liftkit_torch_pch OBJECT cli/pch.cpp)
target_link_libraries(liftkit_torch_pch PUBLIC torch liftkit_openmp fmt::fmt liftkit_include liftkit_warnings)
if(LIFTKIT_USE_PCH)
  target_precompile_headers(liftkit_torch_pch PRIVATE <torch/torch.h>)
endif()
function(liftkit_use_torch target)
  target_link_libraries(${target} PUBLIC torch liftkit_openmp)
  if(LIFTKIT_USE_PCH)
    target_precompile_headers(${target} REUSE_FROM liftkit_torch_pch)
  endif()
endfunction()

# A page that travels inside the binary: `source` (a file of the calling directory) as
# `inline constexpr const char* name` in namespace `ns` of the generated header `header`
# (under build/generated, on target's include path); CMake reconfigures when it changes.
function(liftkit_embed_text target source header ns name)
  set(generated ${CMAKE_BINARY_DIR}/generated)
  target_include_directories(${target} PRIVATE ${generated})
  file(RELATIVE_PATH shown ${PROJECT_SOURCE_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/${source})
  file(READ ${CMAKE_CURRENT_SOURCE_DIR}/${source} LIFTKIT_EMBEDDED_TEXT)
  file(CONFIGURE OUTPUT ${generated}/${header}
       CONTENT "// Generated from ${shown} by liftkit_embed_text (CMakeLists.txt).\n#pragma once\nnamespace ${ns} {\ninline constexpr const char* ${name} = R\"LIFTKITHTML(@LIFTKIT_EMBEDDED_TEXT@)LIFTKITHTML\";\n}\n"
       @ONLY)
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${source})
endfunction()

add_subdirectory(core)
add_subdirectory(data)
add_subdirectory(models)
add_subdirectory(train)
add_subdirectory(eval)
add_subdirectory(experiments)
add_subdirectory(export)
add_subdirectory(motion)
add_subdirectory(cli)

if(LIFTKIT_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(LIFTKIT_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
