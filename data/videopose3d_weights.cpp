#include "data/videopose3d_weights.h"

#include <filesystem>

#include "data/hdf5_handles.h"
#include "data/hdf5_read.h"

namespace liftkit::data {
namespace {
constexpr const char* kFormat = "liftkit-videopose3d-weights";
constexpr int kVersion = 1;
}  // namespace

VideoPose3DWeights read_videopose3d_weights(const std::string& path) {
  h5::QuietErrors quiet;
  const h5::Where root{path, "/"};
  h5::File file = h5::open_file(path, kFormat);
  const hid_t f = file.get();
  const std::string format = h5::read_string(f, "format", root);
  if (format != kFormat) h5::fail(root, "attribute 'format' is \"" + format + "\"; expected \"" + kFormat + "\"");
  if (const int v = h5::read_int(f, "version", root); v != kVersion)
    h5::fail(root, "attribute 'version' is " + std::to_string(v) + "; expected " + std::to_string(kVersion));
  VideoPose3DWeights out;
  for (int w : h5::read_ints(f, "filter_widths", root)) out.filter_widths.push_back(w);
  out.channels = h5::read_int(f, "channels", root);
  out.joints_in = h5::read_int(f, "joints_in", root);
  out.joints_out = h5::read_int(f, "joints_out", root);
  if (h5::has_attribute(f, "epoch")) out.epoch = h5::read_int(f, "epoch", root);
  if (h5::has_attribute(f, "source")) out.source = h5::read_string(f, "source", root);
  if (h5::has_attribute(f, "serialisation")) out.serialisation = h5::read_string(f, "serialisation", root);
  const h5::Where at = root.child("weights");
  h5::Group weights = h5::open_group(f, "weights", root, "a group of the state dict's tensors");
  for (const std::string& name : h5::child_names(weights.get(), at))
    out.weights[name] = h5::read_float_dataset(weights.get(), name, at);
  if (h5::has_link(f, "trajectory")) {
    const h5::Where tat = root.child("trajectory");
    h5::Group t = h5::open_group(f, "trajectory", root, "the trajectory model's group");
    for (int w : h5::read_ints(t.get(), "filter_widths", tat)) out.trajectory.filter_widths.push_back(w);
    out.trajectory.channels = h5::read_int(t.get(), "channels", tat);
    out.trajectory.joints_in = h5::read_int(t.get(), "joints_in", tat);
    out.trajectory.joints_out = h5::read_int(t.get(), "joints_out", tat);
    const h5::Where twat = tat.child("weights");
    h5::Group tw = h5::open_group(t.get(), "weights", tat, "a group of the state dict's tensors");
    for (const std::string& name : h5::child_names(tw.get(), twat))
      out.trajectory.weights[name] = h5::read_float_dataset(tw.get(), name, twat);
  }
  return out;
}

}  // namespace liftkit::data
