# liftkit_motion: motion output and input, torch-free. The BVH reader and writer
# (motion/bvh.h), the positions -> joint rotations solver (motion/bvh_solve.h), motion
# files (positions from a dataset or predictions file) and the self-contained viewer page.
add_library(liftkit_motion
  bvh.cpp
  bvh_solve.cpp
  ground.cpp
  motion_files.cpp
  viewer.cpp
)
target_link_libraries(liftkit_motion
  PUBLIC liftkit_data liftkit_core liftkit_include Eigen3::Eigen
  PRIVATE liftkit_warnings fmt::fmt)

# liftkit_infer: `liftkit infer`, 2D keypoints -> a checkpoint's model -> 3D -> BVH.
add_library(liftkit_infer infer.cpp)
target_link_libraries(liftkit_infer
  PUBLIC liftkit_motion liftkit_eval liftkit_models liftkit_data liftkit_core liftkit_include
  PRIVATE liftkit_warnings fmt::fmt)
liftkit_use_torch(liftkit_infer)

set(generated ${CMAKE_BINARY_DIR}/generated)
target_include_directories(liftkit_motion PRIVATE ${generated})

# The viewer page (motion/viewer/viewer.html) travels inside the binary.
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/viewer/viewer.html LIFTKIT_VIEWER_TEMPLATE)
file(CONFIGURE OUTPUT ${generated}/motion/viewer_template.h
     CONTENT "// Generated from motion/viewer/viewer.html by motion/CMakeLists.txt.\n#pragma once\nnamespace liftkit::motion {\ninline constexpr const char* kViewerTemplate = R\"LIFTKITHTML(@LIFTKIT_VIEWER_TEMPLATE@)LIFTKITHTML\";\n}\n"
     @ONLY)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/viewer/viewer.html)
