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

# The viewer page travels inside the binary.
liftkit_embed_text(liftkit_motion viewer/viewer.html motion/viewer_template.h liftkit::motion kViewerTemplate)
