// The BVH viewer page: the embedded template filled with one file's name and text (viewer.h).
#include "motion/viewer.h"

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/paths.h"
#include "core/markup.h"
#include "motion/bvh.h"
#include "motion/viewer_template.h"  // generated from motion/viewer/viewer.html: kViewerTemplate

namespace liftkit::motion {
namespace {

constexpr const char* kNamePlaceholder = "__LIFTKIT_NAME__";
constexpr const char* kBvhPlaceholder = "__LIFTKIT_BVH__";

// Raw text of a <script> block contains no "<" at all, so neither "</script" nor "<!--"
// (which would make the parser skip the block's end tag); readBvhText() in the page undoes it.
std::string script_escaped(const std::string& s) {
  std::string out;
  out.reserve(s.size() + s.size() / 64);
  for (char c : s) {
    if (c == '\\')
      out += "\\\\";
    else if (c == '<')
      out += "\\x3C";
    else
      out += c;
  }
  return out;
}

// One pass over the template, so that a placeholder inside a value is never replaced.
std::string fill(const std::string& tmpl, const std::string& name, const std::string& bvh) {
  std::string out;
  out.reserve(tmpl.size() + name.size() * 2 + bvh.size());
  int names = 0, bvhs = 0;
  size_t pos = 0;
  for (;;) {
    const size_t at = tmpl.find("__LIFTKIT_", pos);
    if (at == std::string::npos) break;
    out.append(tmpl, pos, at - pos);
    if (tmpl.compare(at, std::strlen(kNamePlaceholder), kNamePlaceholder) == 0) {
      out += name;
      pos = at + std::strlen(kNamePlaceholder);
      ++names;
    } else if (tmpl.compare(at, std::strlen(kBvhPlaceholder), kBvhPlaceholder) == 0) {
      out += bvh;
      pos = at + std::strlen(kBvhPlaceholder);
      ++bvhs;
    } else {
      out += '_';
      pos = at + 1;
    }
  }
  out.append(tmpl, pos, std::string::npos);
  LIFTKIT_ASSERT(names >= 1 && bvhs == 1, "motion/viewer/viewer.html lost a placeholder");
  return out;
}

std::string read_text(const std::string& path) {
  core::require_regular_file(path, "a BVH file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(path + ": cannot open for reading: " + std::strerror(errno));
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw Error(path + ": cannot read");
  return text.str();
}

}  // namespace

std::string viewer_html(const std::string& bvh_text, const std::string& file_name) {
  return fill(kViewerTemplate, core::markup_escaped(file_name), script_escaped(bvh_text));
}

void write_viewer(const std::string& bvh_path, const std::string& html_path) {
  const std::string text = read_text(bvh_path);
  // What read_bvh(bvh_path) does, on the text already read: a malformed file fails here with
  // "PATH:LINE: expected ..., found ..." instead of in the page.
  parse_bvh(text, bvh_path);
  const std::string name = std::filesystem::path(bvh_path).filename().string();
  core::write_text_atomically(html_path, viewer_html(text, name));
}

}  // namespace liftkit::motion
