// Hand-written SVG line plots (axes, ticks, labels, legend), for the loss curve of a run
// and the overlaid curves of an experiment's runs.
#pragma once

#include <string>
#include <vector>

namespace liftkit::train {

struct PlotSeries {
  std::string label;       // legend text
  std::vector<double> y;   // one value per x; non-finite values leave a gap
  std::string color;       // any SVG colour, e.g. "#1f77b4"
  bool dashed = false;
  // Optional band around the line (e.g. min..max over seeds): empty, or x.size() values
  // each; drawn filled in the line's colour, faint, where both ends are finite.
  std::vector<double> lo, hi;
};

struct LinePlot {
  std::string title;
  std::string x_label, y_label;
  std::vector<double> x;           // shared by every series, increasing
  std::vector<PlotSeries> series;  // each with x.size() values
  double legend_width = 160;       // px; wide enough for ~18 characters
};

// "Nice" tick positions (steps of 1, 2 or 5 x 10^k) covering [lo, hi], about `target` of
// them; the first tick is <= lo and the last >= hi.
std::vector<double> nice_ticks(double lo, double hi, int target);

// A self-contained SVG document (640 x 400 px).
std::string line_plot_svg(const LinePlot& plot);

// The run's loss curve: training MPJPE and validation MPJPE per epoch, mm.
// `extra`: more series on the same axes (a trajectory model's curves), coloured here.
std::string loss_curve_svg(const std::vector<double>& train_mm, const std::vector<double>& val_mm,
                           std::vector<PlotSeries> extra = {});

// One run's curves, per epoch from epoch 1, mm.
struct LossCurve {
  std::string label;              // the run, e.g. "VideoPose3D"
  std::vector<double> train_mm;   // training MPJPE (the loss)
  std::vector<double> val_mm;     // validation MPJPE, as many values as train_mm
  // Optional bands (several seeds: the mean curves above, min..max here): empty, or as many
  // values as train_mm.
  std::vector<double> train_lo, train_hi, val_lo, val_hi;
};

// Several runs' curves overlaid: one colour per run, training dashed and validation solid,
// legend entries "<label> train" and "<label> val". Runs may differ in length (x runs to
// the longest). Needs at least one run with at least one epoch. `title` heads the plot.
std::string loss_curves_svg(const std::vector<LossCurve>& runs, const std::string& title = "Loss curves");

}  // namespace liftkit::train
