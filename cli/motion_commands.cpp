// `liftkit bvh`, `liftkit infer` and `liftkit view`: motion out, as BVH files and a viewer.
#include <fmt/format.h>

#include <CLI/CLI.hpp>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "cli/commands.h"
#include "motion/bvh.h"
#include "motion/bvh_solve.h"
#include "motion/ground.h"
#include "motion/infer.h"
#include "motion/motion_files.h"
#include "motion/viewer.h"

namespace liftkit::cli {
namespace {

// --smooth, --interp, --units: shared by bvh and infer.
void add_motion_options(CLI::App* app, double& smooth, int64_t& interp, std::string& units) {
  app->add_option("--smooth", smooth, "First-order filter on positions: p_t = a p_{t-1} + (1 - a) x_t, 0 <= a < 1")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 0.999999));
  app->add_option("--interp", interp, "Frames inserted between each pair (rotations interpolated)")
      ->capture_default_str()
      ->check(CLI::Range(int64_t{0}, motion::kMaxInterp));
  app->add_option("--units", units, "BVH units")->capture_default_str()->check(CLI::IsMember({"cm", "m"}));
}

// --ground on|off: level a motion with a trajectory on the floor its feet touch (motion/ground.h).
void add_ground_option(CLI::App* app, bool& ground) {
  app->add_option_function<std::string>(
         "--ground", [&ground](const std::string& v) { ground = v == "on"; },
         "With a trajectory: on (default) levels the motion on the plane its feet touch, so a walk crosses a level "
         "floor whatever the camera's tilt; off keeps the camera's frame")
      ->check(CLI::IsMember({"on", "off"}));
}

}  // namespace

void register_motion_commands(CLI::App& root, CLI::App& /*bench*/, std::vector<Command>& out) {
  // ---- liftkit bvh ----
  struct BvhArgs {
    std::string positions, subject, action, camera, out;
    motion::BvhSolveOptions options;
    bool ground = true;
  };
  auto ba = std::make_shared<BvhArgs>();
  CLI::App* bvh = root.add_subcommand("bvh", "3D joint positions (liftkit-pose or predictions file) to a BVH animation");
  input_file(bvh->add_option("--positions", ba->positions,
                              "liftkit-pose file (positions_3d) or predictions file (eval --save-predictions, "
                              "infer --save-3d)")
                 ->required());
  bvh->add_option("--subject", ba->subject, "Subject (default: the only one)");
  bvh->add_option("--action", ba->action, "Action (default: the only one)");
  bvh->add_option("--camera", ba->camera, "Camera of a predictions file (default: the only one)");
  output_file(bvh->add_option("--out", ba->out, "BVH file to write")->required());
  add_motion_options(bvh, ba->options.smooth, ba->options.interp, ba->options.units);
  add_ground_option(bvh, ba->ground);
  out.push_back({bvh, [ba] {
                   auto src = motion::load_positions(ba->positions, ba->subject, ba->action, ba->camera);
                   if (src.has_trajectory) {
                     std::cout << motion::describe_ground(
                         ba->ground ? motion::level_on_ground(src.positions) : motion::GroundReport{}, ba->ground)
                               << "\n";
                   }
                   motion::BvhSolveOptions options = ba->options;
                   options.fps = src.fps;
                   motion::BvhSolveReport report;
                   const auto motion = motion::positions_to_bvh(src.positions, src.frame, options, &report);
                   motion::write_bvh(motion, ba->out);
                   std::cout << fmt::format(
                       "wrote {}: {}, {} frames at {:g} fps, units {}; one-rotation fit residual: Hip median "
                       "{:.2f} max {:.2f} deg, Thorax median {:.2f} max {:.2f} deg; {} degenerate frames\n",
                       ba->out, src.description, motion.frames, 1.0 / motion.frame_time_s, options.units,
                       report.hip_residual_median_deg, report.hip_residual_max_deg,
                       report.thorax_residual_median_deg, report.thorax_residual_max_deg, report.degenerate_frames);
                 }});

  // ---- liftkit infer ----
  auto ia = std::make_shared<motion::InferOptions>();
  CLI::App* infer = root.add_subcommand("infer", "2D keypoints of a video (AlphaPose JSON or liftkit-pose) to a BVH");
  input_file(infer->add_option("--checkpoint", ia->checkpoint, "liftkit checkpoint (.pt)")->required());
  input_file(infer->add_option("--keypoints", ia->keypoints, "AlphaPose results JSON, or a liftkit-pose file")
                 ->required());
  output_file(infer->add_option("--out", ia->out, "BVH file to write")->required());
  infer->add_option("--width", ia->width, "Image width, pixels (AlphaPose input)")->check(CLI::Range(1, 1 << 20));
  infer->add_option("--height", ia->height, "Image height, pixels (AlphaPose input)")->check(CLI::Range(1, 1 << 20));
  infer->add_option("--fps", ia->fps, "Frame rate (default: the dataset's, or 50)")->check(CLI::Range(0.001, 10000.0));
  infer->add_option("--person", ia->person, "AlphaPose tracking idx to follow (default: highest score per frame)")
      ->check(CLI::NonNegativeNumber);
  infer->add_option("--min-confidence", ia->min_confidence, "Keypoints scored below this are filled over time")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 1.0));
  infer->add_option("--subject", ia->subject, "liftkit-pose input: subject");
  infer->add_option("--action", ia->action, "liftkit-pose input: action");
  infer->add_option("--camera", ia->camera, "liftkit-pose input: camera");
  output_file(infer->add_option("--save-3d", ia->save_3d, "Also write the 3D predictions (HDF5, camera frame)"));
  output_file(infer->add_option("--view", ia->view, "Also write an HTML viewer of the BVH"));
  infer->add_option("--device", ia->device, "cpu, cuda or cuda:N")->capture_default_str();
  infer->add_option("--precision", ia->precision, "fp32, or bf16: the model's matmuls and convolutions in bfloat16")
      ->check(CLI::IsMember({"fp32", "bf16"}))
      ->capture_default_str();
  infer->add_flag("--no-tta", [ia](int64_t) { ia->tta = false; }, "Disable test-time flip augmentation");
  add_motion_options(infer, ia->smooth, ia->interp, ia->units);
  add_ground_option(infer, ia->ground);
  out.push_back({infer, [ia] { motion::infer(*ia, std::cout); }});

  // ---- liftkit view ----
  struct ViewArgs {
    std::string bvh, out;
  };
  auto va = std::make_shared<ViewArgs>();
  CLI::App* view = root.add_subcommand("view", "A self-contained HTML page that plays a BVH file");
  input_file(view->add_option("bvh", va->bvh, "BVH file")->required());
  output_file(view->add_option("--out", va->out, "HTML file to write")->required());
  out.push_back({view, [va] {
                   motion::write_viewer(va->bvh, va->out);
                   std::cout << "wrote " << va->out << "\n";
                 }});
}

}  // namespace liftkit::cli
