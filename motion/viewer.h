// `liftkit view`: one self-contained HTML page (data, code and styles inside it, nothing
// fetched) that plays a BVH file's skeleton: play/pause, frame slider, speed, orbit camera,
// "#frame=N" to open paused at frame N. The page is motion/viewer/viewer.html. Torch-free.
#pragma once

#include <string>

namespace liftkit::motion {

// The page for `bvh_text`, labelled `file_name` (e.g. "walk.bvh"): the template with
// __LIFTKIT_NAME__ replaced by the HTML-escaped name (& < > " ') and __LIFTKIT_BVH__ by the
// text with "\" written as "\\" and "<" as "\x3C", so that no "</script" or "<!--" can end or
// re-open the page's <script type="text/plain"> block; the page reverses both. The text is
// not parsed here: a malformed file gives a page that shows the parse error.
std::string viewer_html(const std::string& bvh_text, const std::string& file_name);

// Reads `bvh_path`, checks it with read_bvh (a malformed file throws naming PATH:LINE), and
// writes the page, labelled with the file's name without directories, to `html_path`
// atomically. Throws liftkit::Error naming the path.
void write_viewer(const std::string& bvh_path, const std::string& html_path);

}  // namespace liftkit::motion
