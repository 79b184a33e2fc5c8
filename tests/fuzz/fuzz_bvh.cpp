// The BVH reader (motion/bvh.h parse_bvh). Accepted motions must run forward kinematics
// (first and last frame), format (format_bvh) and read back with the same structure.
#include "motion/bvh.h"
#include "tests/fuzz/fuzz_util.h"

using namespace liftkit;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text = fuzz::text_of(data, size);
  motion::BvhMotion motion;
  if (!fuzz::accepts([&] { motion = motion::parse_bvh(text, "fuzz.bvh"); })) return 0;
  fuzz::check(static_cast<int64_t>(motion.values.size()) == motion.frames * motion.channel_count(),
              "values.size() != frames x channels");
  if (motion.frames > 0) {
    motion::pose_at(motion, 0);
    motion::pose_at(motion, motion.frames - 1);
  }
  std::string written;
  try {
    written = motion::format_bvh(motion);
  } catch (const Error& e) {
    fuzz::check(false, "format_bvh refuses a motion parse_bvh accepted", e.what());
  }
  motion::BvhMotion back;
  try {
    back = motion::parse_bvh(written, "written.bvh");
  } catch (const Error& e) {
    fuzz::check(false, "parse_bvh refuses format_bvh's text", e.what());
  }
  fuzz::check(back.joints.size() == motion.joints.size() && back.frames == motion.frames &&
                  back.channel_count() == motion.channel_count(),
              "format_bvh -> parse_bvh changes the structure");
  for (size_t j = 0; j < back.joints.size(); ++j)
    fuzz::check(back.joints[j].name == motion.joints[j].name && back.joints[j].parent == motion.joints[j].parent,
                "format_bvh -> parse_bvh changes a joint", motion.joints[j].name);
  return 0;
}
