// The liftkit-pose HDF5 reader and writer (layout: docs/data-format.md), and the summary
// printed by `liftkit data inspect`.
#include <filesystem>
#include <iomanip>
#include <set>
#include <sstream>

#include "data/dataset.h"
#include "data/hdf5_handles.h"
#include "data/hdf5_read.h"
#include "data/hdf5_write.h"
#include "data/text.h"

namespace liftkit::data {
namespace {

using h5::Where;

Camera read_camera(hid_t g, const std::string& id, const Where& at) {
  Camera cam;
  cam.id = id;
  cam.res_w = h5::read_int(g, "res_w", at);
  cam.res_h = h5::read_int(g, "res_h", at);
  auto fill = [&](auto& dst, const char* name) {
    std::vector<float> v = h5::read_floats(g, name, at, dst.size());
    std::copy(v.begin(), v.end(), dst.begin());
  };
  fill(cam.focal_length, "focal_length");
  fill(cam.center, "center");
  fill(cam.radial_distortion, "radial_distortion");
  fill(cam.tangential_distortion, "tangential_distortion");
  fill(cam.orientation, "orientation");
  fill(cam.translation, "translation");
  return cam;
}

Action read_action(hid_t g, const Where& at) {
  Action action;
  action.cameras = h5::read_strings(g, "cameras", at);
  if (!h5::has_link(g, "keypoints_2d"))
    h5::fail(at.child("keypoints_2d"), "missing dataset; expected float32 [C, T, J, 2] pixels");
  action.keypoints_2d = h5::read_float_dataset(g, "keypoints_2d", at);
  if (h5::has_link(g, "positions_3d"))
    action.positions_3d = h5::read_float_dataset(g, "positions_3d", at);
  if (h5::has_link(g, "confidence_2d"))
    action.confidence_2d = h5::read_float_dataset(g, "confidence_2d", at);
  return action;
}

Subject read_subject(hid_t g, const Where& at) {
  Subject subject;
  h5::Group cams = h5::open_group(g, "cameras", at, "one group per camera id");
  const Where cams_at = at.child("cameras");
  for (const std::string& id : h5::child_names(cams.get(), cams_at)) {
    h5::Group c = h5::open_group(cams.get(), id, cams_at);
    subject.cameras[id] = read_camera(c.get(), id, cams_at.child(id));
  }
  h5::Group acts = h5::open_group(g, "actions", at, "one group per action");
  const Where acts_at = at.child("actions");
  for (const std::string& name : h5::child_names(acts.get(), acts_at)) {
    h5::Group a = h5::open_group(acts.get(), name, acts_at);
    subject.actions[name] = read_action(a.get(), acts_at.child(name));
  }
  return subject;
}

}  // namespace

Dataset read_dataset(const std::string& path) {
  h5::QuietErrors quiet;
  const Where root{path, "/"};
  h5::File file = h5::open_file(path, "a liftkit-pose dataset");
  const hid_t f = file.get();

  if (!h5::has_attribute(f, "format"))
    h5::fail(root, std::string("missing attribute 'format'; expected \"") + kFormatName +
                       "\" (is this a liftkit-pose dataset?)");
  const std::string format = h5::read_string(f, "format", root);
  if (format != kFormatName)
    h5::fail(root, "attribute 'format' is \"" + format + "\"; expected \"" + kFormatName + "\"");
  const int version = h5::read_int(f, "version", root);
  if (version != kFormatVersion)
    h5::fail(root, "attribute 'version' is " + std::to_string(version) + "; expected " +
                       std::to_string(kFormatVersion) + " (the version this liftkit reads)");
  Dataset d;
  d.layout = h5::read_string(f, "layout", root);
  d.fps = h5::read_double(f, "fps", root);

  h5::Group sk = h5::open_group(f, "skeleton", root,
                                "joint_names, parents, joints_left, "
                                "joints_right attributes");
  const Where sk_at = root.child("skeleton");
  d.skeleton.joint_names = h5::read_strings(sk.get(), "joint_names", sk_at);
  d.skeleton.parents = h5::read_ints(sk.get(), "parents", sk_at);
  d.skeleton.joints_left = h5::read_ints(sk.get(), "joints_left", sk_at);
  d.skeleton.joints_right = h5::read_ints(sk.get(), "joints_right", sk_at);

  h5::Group subjects = h5::open_group(f, "subjects", root, "one group per subject");
  const Where subjects_at = root.child("subjects");
  for (const std::string& name : h5::child_names(subjects.get(), subjects_at)) {
    h5::Group s = h5::open_group(subjects.get(), name, subjects_at);
    d.subjects[name] = read_subject(s.get(), subjects_at.child(name));
  }
  validate(d, path);
  return d;
}

void write_dataset(const Dataset& dataset, const std::string& path) {
  // Checked before a temp file exists; lengths within the tolerance are trimmed while
  // writing (kept_frames), so the file never holds what the reader would trim.
  detail::check_dataset(dataset, path);
  h5::write_atomically(path, [&](hid_t file) {
    const Where root{path, "/"};
    h5::write_header(file, kFormatName, kFormatVersion, dataset.layout, dataset.fps,
                     dataset.skeleton, root);
    h5::Group subjects = h5::create_group(file, "subjects", root);
    const Where subjects_at = root.child("subjects");
    for (const auto& [subject_name, subject] : dataset.subjects) {
      h5::Group s = h5::create_group(subjects.get(), subject_name, subjects_at);
      const Where s_at = subjects_at.child(subject_name);
      h5::Group cams = h5::create_group(s.get(), "cameras", s_at);
      for (const auto& [id, cam] : subject.cameras) {
        h5::Group c = h5::create_group(cams.get(), id, s_at.child("cameras"));
        const Where at = s_at.child("cameras").child(id);
        h5::write_int(c.get(), "res_w", cam.res_w, at);
        h5::write_int(c.get(), "res_h", cam.res_h, at);
        h5::write_floats(c.get(), "focal_length", cam.focal_length, at);
        h5::write_floats(c.get(), "center", cam.center, at);
        h5::write_floats(c.get(), "radial_distortion", cam.radial_distortion, at);
        h5::write_floats(c.get(), "tangential_distortion", cam.tangential_distortion, at);
        h5::write_floats(c.get(), "orientation", cam.orientation, at);
        h5::write_floats(c.get(), "translation", cam.translation, at);
      }
      h5::Group acts = h5::create_group(s.get(), "actions", s_at);
      for (const auto& [name, action] : subject.actions) {
        h5::Group a = h5::create_group(acts.get(), name, s_at.child("actions"));
        const Where at = s_at.child("actions").child(name);
        const int64_t kept = detail::kept_frames(action);
        h5::write_strings(a.get(), "cameras", action.cameras, at);
        h5::write_float_dataset(a.get(), "keypoints_2d", action.keypoints_2d, 1, kept, at);
        if (action.positions_3d)
          h5::write_float_dataset(a.get(), "positions_3d", *action.positions_3d, 0, kept, at);
        if (action.confidence_2d)
          h5::write_float_dataset(a.get(), "confidence_2d", *action.confidence_2d, 1, kept, at);
      }
    }
  });
}

namespace {

// 1234567 -> "1,234,567"
std::string grouped(int64_t n) {
  std::string digits = std::to_string(n < 0 ? -n : n), out;
  for (size_t i = 0; i < digits.size(); ++i) {
    if (i > 0 && (digits.size() - i) % 3 == 0) out += ',';
    out += digits[i];
  }
  return (n < 0 ? "-" : "") + out;
}

std::string seconds(int64_t frames, double fps) {
  std::ostringstream os;
  os << std::fixed << std::setprecision(1) << frames / fps << " s";
  return os.str();
}

// Columns two spaces apart, by display width (multi-byte names align); text (`left` columns) left-aligned, numbers right-aligned.
std::string table(const std::vector<std::vector<std::string>>& rows, const std::string& indent,
                  const std::set<size_t>& left = {0}) {
  std::vector<size_t> width;
  for (const auto& row : rows)
    for (size_t i = 0; i < row.size(); ++i) {
      if (width.size() <= i) width.push_back(0);
      width[i] = std::max(width[i], display_width(row[i]));
    }
  std::ostringstream os;
  for (const auto& row : rows) {
    std::string line = indent;
    for (size_t i = 0; i < row.size(); ++i) {
      const std::string pad(width[i] - display_width(row[i]), ' ');
      line += (i == 0 ? "" : "  ") + (left.count(i) ? row[i] + pad : pad + row[i]);
    }
    while (!line.empty() && line.back() == ' ') line.pop_back();
    os << line << "\n";
  }
  return os.str();
}

}  // namespace

std::string summarize(const Dataset& d, const std::string& path) {
  const Skeleton& sk = d.skeleton;
  std::ostringstream os;
  os << "file      " << path << "\n";
  os << "format    " << kFormatName << " v" << kFormatVersion << ", layout " << d.layout << "\n";
  os << "fps       " << d.fps << "\n";
  os << "joints    " << sk.num_joints() << " (" << sk.joints_left.size() << " left/right pairs):";
  for (const std::string& name : sk.joint_names) os << " " << name;
  os << "\n";

  int64_t total_actions = 0, total_sequences = 0, total_frames = 0, total_2d_only = 0;
  std::vector<std::vector<std::string>> subjects{
      {"subject", "actions", "frames", "duration", "cameras"}};
  std::set<std::string> action_names;
  for (const auto& [name, s] : d.subjects) {
    int64_t frames = 0;
    std::string ids;
    for (const auto& [id, cam] : s.cameras) ids += (ids.empty() ? "" : " ") + id;
    for (const auto& [action_name, a] : s.actions) {
      action_names.insert(action_name);
      frames += a.num_frames();
      total_sequences += static_cast<int64_t>(a.cameras.size());
      total_2d_only += !a.positions_3d;
    }
    total_actions += static_cast<int64_t>(s.actions.size());
    total_frames += frames;
    subjects.push_back({name, std::to_string(s.actions.size()), grouped(frames),
                        seconds(frames, d.fps), std::to_string(s.cameras.size()) + ": " + ids});
  }
  os << "\n" << table(subjects, "", {0, 4});

  if (!action_names.empty()) {
    // One row per action name, one column per subject: frames per camera view.
    os << "\nframes per action (per camera; * = 2D only, no positions_3d; - = absent)\n";
    std::vector<std::vector<std::string>> rows{{"action"}};
    for (const auto& [name, s] : d.subjects) rows[0].push_back(name);
    for (const std::string& action_name : action_names) {
      std::vector<std::string> row{action_name};
      for (const auto& [name, s] : d.subjects) {
        auto it = s.actions.find(action_name);
        row.push_back(it == s.actions.end() ? "-"
                                            : grouped(it->second.num_frames()) +
                                                  (it->second.positions_3d ? "" : "*"));
      }
      rows.push_back(std::move(row));
    }
    os << table(rows, "  ");
  }

  os << "\ntotal     " << d.subjects.size() << " subjects, " << total_actions << " actions";
  if (total_2d_only > 0) os << " (" << total_2d_only << " 2D only)";
  os << ", " << total_sequences << " sequences (action x camera)\n"
     << "          " << grouped(total_frames) << " frames = " << seconds(total_frames, d.fps)
     << " per camera\n";
  return os.str();
}

}  // namespace liftkit::data
