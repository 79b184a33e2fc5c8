// The AlphaPose results reader (data/keypoints_2d.h parse_alphapose). The first byte picks
// the options (followed person, confidence threshold); the rest is the JSON text.
#include <cmath>

#include "data/keypoints_2d.h"
#include "tests/fuzz/fuzz_util.h"

using namespace liftkit;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  data::AlphaPoseOptions options;
  options.person = (data[0] & 0x80) ? (data[0] & 0x07) : -1;
  options.min_confidence = ((data[0] >> 3) & 0x0F) / 15.0;
  const std::string text = fuzz::text_of(data + 1, size - 1);
  data::Keypoints2D k;
  if (!fuzz::accepts([&] { k = data::parse_alphapose(text, "fuzz.json", options); })) return 0;
  fuzz::check(k.pixels.rank() == 3 && k.pixels.dim(1) == 17 && k.pixels.dim(2) == 2, "pixels is [T, 17, 2]");
  fuzz::check(static_cast<int64_t>(k.pixels.values.size()) == k.pixels.numel(), "pixels storage");
  for (float v : k.pixels.values) fuzz::check(std::isfinite(v), "non-finite pixel after gap filling");
  fuzz::check(k.frames_missing >= 0 && k.frames_missing < k.pixels.dim(0), "frames_missing in [0, T)");
  return 0;
}
