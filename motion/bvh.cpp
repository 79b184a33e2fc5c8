// BVH reading and writing (see bvh.h): an iterative parser that reports "SOURCE:LINE: expected
// X, found Y" for every malformed input, a locale-independent writer, and forward kinematics.
#include "motion/bvh.h"

#include <fmt/format.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <iterator>
#include <limits>
#include <memory>
#include <string_view>
#include <unordered_map>
#include <unordered_set>

#include "core/numbers.h"
#include "core/atomic_file.h"
#include "core/error.h"
#include "core/paths.h"
#include "data/text.h"

namespace liftkit::motion {
namespace {

constexpr std::array<std::string_view, 6> kChannelNames = {"Xposition", "Yposition", "Zposition",
                                                           "Xrotation", "Yrotation", "Zrotation"};
constexpr int64_t kInt64Max = std::numeric_limits<int64_t>::max();

bool is_space(char c) { return c == ' ' || (c >= '\t' && c <= '\r'); }  // \t \n \v \f \r
bool is_control(char c) { return (static_cast<unsigned char>(c) < 0x20 && !is_space(c)) || c == 0x7f; }
bool is_brace(char c) { return c == '{' || c == '}'; }
char ascii_lower(char c) { return c >= 'A' && c <= 'Z' ? static_cast<char>(c - 'A' + 'a') : c; }

// Keywords and channel names match case-insensitively (ASCII only), as Blender's importer does.
bool iequals(std::string_view a, std::string_view b) {
  const auto same = [](char x, char y) { return ascii_lower(x) == ascii_lower(y); };
  return a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin(), same);
}

std::optional<BvhChannel> channel_from(std::string_view word) {
  for (size_t i = 0; i < kChannelNames.size(); ++i)
    if (iequals(word, kChannelNames[i])) return static_cast<BvhChannel>(i);
  return std::nullopt;
}

// A whole word as a number in C syntax ("12", "-2e-3", "+4.5"); nan, inf and overflow are refused.
template <typename T>
std::optional<T> to_number(std::string_view s) {
  if (s.size() > 1 && s[0] == '+' && s[1] != '-') s.remove_prefix(1);
  T v{};
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || end != s.data() + s.size() || !std::isfinite(static_cast<double>(v))) return {};
  return v;
}

struct Token {
  std::string_view text;  // empty at the end of the input
  int64_t line = 1;       // 1-based; at the end, the last line that had a token
};

std::string describe(const Token& t) {
  if (t.text.empty()) return "end of file";
  if (t.text.size() > 40) return fmt::format("'{}...'", t.text.substr(0, 40));
  return fmt::format("'{}'", t.text);
}

// Whitespace-separated words and single braces, with line numbers (LF, CRLF or CR endings).
class Lexer {
 public:
  Lexer(std::string_view text, std::string_view source) : text_(text), source_(source) {
    if (text_.substr(0, 3) == "\xEF\xBB\xBF") pos_ = 3;  // UTF-8 byte order mark
  }

  Token next() {
    for (; pos_ < text_.size() && is_space(text_[pos_]); ++pos_) {
      const char c = text_[pos_];
      if (c == '\n' || (c == '\r' && (pos_ + 1 == text_.size() || text_[pos_ + 1] != '\n'))) ++line_;
    }
    if (pos_ == text_.size()) return {{}, last_line_};
    const size_t start = pos_;
    if (is_brace(text_[pos_])) {
      ++pos_;
    } else {
      for (; pos_ < text_.size() && !is_space(text_[pos_]) && !is_brace(text_[pos_]); ++pos_) {
        const unsigned char c = static_cast<unsigned char>(text_[pos_]);
        if (is_control(text_[pos_]))
          fail(line_, "text", fmt::format("byte 0x{:02x} (is this a binary file?)", c));
      }
    }
    last_line_ = line_;
    return {text_.substr(start, pos_ - start), line_};
  }
  Token peek() const { return Lexer(*this).next(); }
  size_t bytes_left() const { return text_.size() - pos_; }

  [[noreturn]] void fail(int64_t line, std::string_view expected, std::string_view found) const {
    throw Error(fmt::format("{}:{}: expected {}, found {}", source_, line, expected, found));
  }
  [[noreturn]] void fail(std::string_view expected, const Token& found) const {
    fail(found.line, expected, describe(found));
  }

 private:
  std::string_view text_, source_;
  size_t pos_ = 0;
  int64_t line_ = 1, last_line_ = 1;
};

// The joint and channel of column `column` of a motion row, e.g. "'lfemur' Zrotation".
std::string channel_label(const BvhMotion& m, int64_t column) {
  for (const BvhJoint& j : m.joints) {
    if (column < static_cast<int64_t>(j.channels.size()))
      return fmt::format("'{}' {}", j.name, kChannelNames[static_cast<size_t>(j.channels[column])]);
    column -= static_cast<int64_t>(j.channels.size());
  }
  return "?";
}

class Parser {
 public:
  Parser(std::string_view text, std::string_view source) : lex_(text, source) {}

  BvhMotion parse() {
    expect("HIERARCHY", "'HIERARCHY'");
    Token t = lex_.next();
    if (!iequals(t.text, "ROOT")) lex_.fail("'ROOT'", t);
    for (;;) {  // one ROOT after another, then MOTION
      // The joints whose '}' is still to come.
      std::vector<int> open = {joint(-1)};
      while (!open.empty()) {
        t = lex_.next();
        if (iequals(t.text, "JOINT")) {
          if (open.size() == kBvhMaxDepth)
            lex_.fail(t.line, fmt::format("at most {} nested joints", kBvhMaxDepth), "one more 'JOINT'");
          open.push_back(joint(open.back()));
        } else if (iequals(t.text, "End")) {
          expect("Site", "'Site' after 'End'");
          BvhJoint& parent = m_.joints[static_cast<size_t>(open.back())];
          if (parent.end_site)
            lex_.fail(t.line, "one End Site per joint", "a second one in '" + parent.name + "'");
          expect("{", "'{'");
          expect("OFFSET", "'OFFSET'");
          parent.end_site = offset("the End Site of '" + parent.name + "'");
          expect("}", "'}'");
        } else if (t.text == "}") {
          open.pop_back();
        } else {
          lex_.fail("'JOINT', 'End Site' or '}'", t);
        }
      }
      t = lex_.next();
      if (iequals(t.text, "MOTION")) break;
      if (!iequals(t.text, "ROOT")) lex_.fail("'ROOT' or 'MOTION'", t);
    }
    motion();
    return std::move(m_);
  }

 private:
  Token expect(std::string_view keyword, std::string_view shown) {
    const Token t = lex_.next();
    if (!iequals(t.text, keyword)) lex_.fail(shown, t);
    return t;
  }

  Eigen::Vector3d offset(const std::string& owner) {
    Eigen::Vector3d v;
    for (int i = 0; i < 3; ++i) {
      const Token t = lex_.next();
      const std::optional<double> x = to_number<double>(t.text);
      if (!x) lex_.fail(fmt::format("OFFSET {} of {} (a finite number)", "xyz"[i], owner), t);
      v[i] = *x;
    }
    return v;
  }

  // After ROOT or JOINT: "NAME { OFFSET x y z [CHANNELS n ...]"; returns the joint's index.
  int joint(int parent) {
    const Token name = lex_.next();
    if (name.text.empty() || name.text == "{" || name.text == "}") lex_.fail("a joint name", name);
    if (const std::string problem = data::name_text_problem(std::string(name.text)); !problem.empty())
      lex_.fail(name.line, "a joint name in valid UTF-8", fmt::format("'{}': {}", data::escaped(std::string(name.text)), problem));
    const auto [first, fresh] = first_line_.emplace(std::string(name.text), name.line);
    if (!fresh) {
      lex_.fail(name.line, "a unique joint name",
                fmt::format("{} again (first on line {})", describe(name), first->second));
    }
    BvhJoint j;
    j.name = std::string(name.text);
    j.parent = parent;
    expect("{", "'{'");
    expect("OFFSET", "'OFFSET'");
    j.offset = offset("joint '" + j.name + "'");
    if (iequals(lex_.peek().text, "CHANNELS")) channels(j, lex_.next());
    m_.joints.push_back(std::move(j));
    return static_cast<int>(m_.joints.size() - 1);
  }

  void channels(BvhJoint& j, const Token& keyword) {
    const Token n = lex_.next();
    const std::optional<int64_t> count = to_number<int64_t>(n.text);
    if (!count || *count < 0 || *count > 6) lex_.fail("a channel count from 0 to 6", n);
    const std::string declared = fmt::format("{} channel names after CHANNELS {}", *count, *count);
    for (int64_t i = 0; i < *count; ++i) {
      const Token t = lex_.next();
      const std::optional<BvhChannel> c = channel_from(t.text);
      if (!c && t.line != keyword.line) lex_.fail(keyword.line, declared, std::to_string(i));
      if (!c)
        lex_.fail("a channel name (Xposition, Yposition, Zposition, Xrotation, Yrotation or Zrotation)", t);
      if (std::find(j.channels.begin(), j.channels.end(), *c) != j.channels.end())
        lex_.fail(t.line, "each channel once in joint '" + j.name + "'", "a second " + std::string(t.text));
      j.channels.push_back(*c);
    }
    const Token extra = lex_.peek();
    if (extra.line == keyword.line && channel_from(extra.text))
      lex_.fail(extra.line, declared, "more: " + describe(extra));
  }

  // "Frames: N", "Frame Time: t", then exactly N x channel_count() numbers, however wrapped.
  void motion() {
    expect("Frames:", "'Frames:'");
    const Token f = lex_.next();
    const std::optional<int64_t> frames = to_number<int64_t>(f.text);
    if (!frames || *frames < 0) lex_.fail("a frame count (an integer >= 0)", f);
    expect("Frame", "'Frame Time:'");
    expect("Time:", "'Frame Time:'");
    const Token ft = lex_.next();
    const std::optional<double> frame_time = to_number<double>(ft.text);
    if (!frame_time || !(*frame_time >= kMinFrameTimeS))
      lex_.fail("a frame time in seconds (a finite number >= 1e-6)", ft);
    m_.frames = *frames;
    m_.frame_time_s = *frame_time;

    const int64_t k = m_.channel_count();
    if (k > 0 && *frames > kInt64Max / k)
      lex_.fail(f.line, fmt::format("at most {} frames of {} channels", kInt64Max / k, k), describe(f));
    const int64_t needed = *frames * k;
    const auto counts = [&] {
      return fmt::format("{} values for {} frames of {} channels", needed, *frames, k);
    };
    // A value takes at least two bytes: never reserve more than the rest of the text could hold.
    const int64_t room = static_cast<int64_t>(lex_.bytes_left() / 2 + 1);
    m_.values.reserve(static_cast<size_t>(std::min(needed, room)));
    int64_t last_line = ft.line;
    for (Token t = lex_.next(); !t.text.empty(); t = lex_.next()) {
      const int64_t i = static_cast<int64_t>(m_.values.size());
      if (i == needed) lex_.fail(t.line, counts(), "more: " + describe(t));
      const std::optional<double> v = to_number<double>(t.text);
      if (!v) {
        lex_.fail(
            fmt::format("frame {} channel {} ({}, a finite number)", i / k, i % k, channel_label(m_, i % k)),
            t);
      }
      m_.values.push_back(*v);
      last_line = t.line;
    }
    if (static_cast<int64_t>(m_.values.size()) < needed)
      lex_.fail(last_line, counts(), std::to_string(m_.values.size()));
  }

  Lexer lex_;
  BvhMotion m_;
  std::unordered_map<std::string, int64_t> first_line_;  // joint name -> line of its ROOT/JOINT
};

// What format_bvh refuses besides a hierarchy that is not depth-first or too deep.
void validate(const BvhMotion& m) {
  const auto bad = [](const std::string& what) { throw Error("BVH motion: " + what); };
  if (m.joints.empty()) bad("expected at least one joint, found none");
  if (!std::isfinite(m.frame_time_s) || m.frame_time_s < kMinFrameTimeS)
    bad(fmt::format("expected a frame time of at least 1e-6 s, found {}", m.frame_time_s));
  const int64_t k = m.channel_count();
  if (m.frames < 0 || (k > 0 && m.frames > kInt64Max / k) ||
      static_cast<int64_t>(m.values.size()) != m.frames * k)
    bad(fmt::format("expected frames x channels values ({} x {}), found {}", m.frames, k, m.values.size()));
  for (size_t i = 0; i < m.values.size(); ++i)
    if (!std::isfinite(m.values[i]))
      bad(fmt::format("expected finite values, found {} at index {}", m.values[i], i));
  const auto word_char = [](char c) { return !is_space(c) && !is_control(c) && !is_brace(c); };
  std::unordered_set<std::string> names;
  for (size_t j = 0; j < m.joints.size(); ++j) {
    const BvhJoint& joint = m.joints[j];
    const std::string which = fmt::format("joint {} '{}'", j, joint.name);
    if (joint.name.empty() || !std::all_of(joint.name.begin(), joint.name.end(), word_char))
      bad(which + ": expected a name without whitespace or braces");
    if (const std::string problem = data::name_text_problem(joint.name); !problem.empty())
      bad(fmt::format("joint {} '{}': {}", j, data::escaped(joint.name), problem));
    if (!names.insert(joint.name).second) bad(which + ": expected a unique name");
    if (joint.parent < -1 || joint.parent >= static_cast<int>(j)) {
      bad(fmt::format("{}: expected a parent from -1 to {} (parents precede children), found {}", which,
                      static_cast<int64_t>(j) - 1, joint.parent));
    }
    if (!joint.offset.allFinite() || (joint.end_site && !joint.end_site->allFinite()))
      bad(which + ": expected finite offsets");
    for (size_t c = 0; c < joint.channels.size(); ++c)
      if (std::count(joint.channels.begin(), joint.channels.end(), joint.channels[c]) != 1)
        bad(which + ": expected each channel once");
  }
}

}  // namespace

int64_t BvhMotion::channel_count() const { return first_channel(joints.size()); }

int64_t BvhMotion::first_channel(size_t joint) const {
  LIFTKIT_ASSERT(joint <= joints.size(), fmt::format("joint {} of {}", joint, joints.size()));
  int64_t n = 0;
  for (size_t j = 0; j < joint; ++j) n += static_cast<int64_t>(joints[j].channels.size());
  return n;
}

std::string_view bvh_channel_name(BvhChannel channel) { return kChannelNames[static_cast<size_t>(channel)]; }

std::string format_bvh(const BvhMotion& motion) {
  validate(motion);
  fmt::memory_buffer out;
  const std::string tabs(kBvhMaxDepth + 2, '\t');
  const auto put = [&](size_t depth, std::string_view line) {
    out.append(tabs.data(), tabs.data() + depth);
    out.append(line);
    out.push_back('\n');
  };
  const auto xyz = [](const Eigen::Vector3d& v) {
    return fmt::format("OFFSET {:.6f} {:.6f} {:.6f}", v.x(), v.y(), v.z());
  };
  std::vector<size_t> open;  // the current joint's ancestors and itself
  const auto close = [&] {
    const BvhJoint& j = motion.joints[open.back()];
    const size_t depth = open.size() - 1;
    if (j.end_site) {
      put(depth + 1, "End Site");
      put(depth + 1, "{");
      put(depth + 2, xyz(*j.end_site));
      put(depth + 1, "}");
    }
    put(depth, "}");
    open.pop_back();
  };
  put(0, "HIERARCHY");
  for (size_t j = 0; j < motion.joints.size(); ++j) {
    const BvhJoint& joint = motion.joints[j];
    while (!open.empty() && static_cast<int>(open.back()) != joint.parent) close();
    if (joint.parent >= 0 && open.empty()) {
      throw Error(
          fmt::format("BVH motion: joint {} '{}': expected depth-first order (it follows a joint outside "
                      "the subtree of its parent '{}')",
                      j, joint.name, motion.joints[static_cast<size_t>(joint.parent)].name));
    }
    if (open.size() == kBvhMaxDepth)
      throw Error(fmt::format("BVH motion: expected at most {} nested joints", kBvhMaxDepth));
    const size_t depth = open.size();
    put(depth, (joint.parent < 0 ? "ROOT " : "JOINT ") + joint.name);
    put(depth, "{");
    put(depth + 1, xyz(joint.offset));
    std::string channels = fmt::format("CHANNELS {}", joint.channels.size());
    for (BvhChannel c : joint.channels) (channels += ' ') += bvh_channel_name(c);
    put(depth + 1, channels);
    open.push_back(j);
  }
  while (!open.empty()) close();

  std::string frame_time = fmt::format("{:.9f}", motion.frame_time_s);  // trimmed, keeping 6 decimals
  while (frame_time.size() > frame_time.find('.') + 7 && frame_time.back() == '0') frame_time.pop_back();
  fmt::format_to(std::back_inserter(out), "MOTION\nFrames: {}\nFrame Time: {}\n", motion.frames, frame_time);
  const size_t k = static_cast<size_t>(motion.channel_count());
  for (size_t i = 0; i < motion.values.size(); ++i) {
    fmt::format_to(std::back_inserter(out), "{:.6f}", motion.values[i]);
    out.push_back((i + 1) % k == 0 ? '\n' : ' ');
  }
  return fmt::to_string(out);
}

void write_bvh(const BvhMotion& motion, const std::string& path) {
  std::string text;
  try {
    text = format_bvh(motion);
  } catch (const Error& e) {
    throw Error(path + ": " + e.what());
  }
  core::write_text_atomically(path, text);
}

BvhMotion parse_bvh(const std::string& text, const std::string& source) {
  return Parser(text, source).parse();
}

BvhMotion read_bvh(const std::string& path) {
  core::require_regular_file(path, "a BVH file");
  struct Closer {
    void operator()(std::FILE* f) const { std::fclose(f); }
  };
  const std::unique_ptr<std::FILE, Closer> file(std::fopen(path.c_str(), "rb"));
  if (!file) throw Error(path + ": cannot open: " + std::strerror(errno));
  std::string text;
  std::array<char, 1 << 16> buffer;
  for (size_t n; (n = std::fread(buffer.data(), 1, buffer.size(), file.get())) > 0;)
    text.append(buffer.data(), n);
  if (std::ferror(file.get())) throw Error(path + ": cannot read: " + std::strerror(errno));
  return parse_bvh(text, path);
}

BvhPose pose_at(const BvhMotion& motion, int64_t frame) {
  const int64_t k = motion.channel_count();
  LIFTKIT_ASSERT(frame >= 0 && frame < motion.frames, fmt::format("frame {} of {}", frame, motion.frames));
  LIFTKIT_ASSERT(static_cast<int64_t>(motion.values.size()) == motion.frames * k,
                 "values: frames x channel_count()");
  const double* value = motion.values.data() + frame * k;
  BvhPose pose;
  pose.position.resize(motion.joints.size());
  pose.rotation.resize(motion.joints.size());
  for (size_t j = 0; j < motion.joints.size(); ++j) {
    const BvhJoint& joint = motion.joints[j];
    LIFTKIT_ASSERT(joint.parent >= -1 && joint.parent < static_cast<int>(j),
                   "a parent precedes its children");
    Eigen::Matrix3d local = Eigen::Matrix3d::Identity();
    Eigen::Vector3d t = Eigen::Vector3d::Zero();
    for (BvhChannel c : joint.channels) {
      const double v = *value++;
      const int axis = static_cast<int>(c) % 3;  // X, Y, Z
      if (c <= BvhChannel::Zposition) {
        t[axis] = v;
      } else {  // intrinsic: each rotation in file order multiplies on the right
        local = local * Eigen::AngleAxisd(v * kDegToRad, Eigen::Vector3d::Unit(axis)).toRotationMatrix();
      }
    }
    if (joint.parent < 0) {
      pose.position[j] = joint.offset + t;
      pose.rotation[j] = local;
    } else {
      const size_t p = static_cast<size_t>(joint.parent);
      pose.position[j] = pose.position[p] + pose.rotation[p] * (joint.offset + t);
      pose.rotation[j] = pose.rotation[p] * local;
    }
  }
  return pose;
}

}  // namespace liftkit::motion
