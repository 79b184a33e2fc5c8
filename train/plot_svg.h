// Hand-written SVG line plots (axes, ticks, labels, legend), for the loss curve of a run.
#pragma once

#include <string>
#include <vector>

namespace liftkit::train {

struct PlotSeries {
  std::string label;       // legend text
  std::vector<double> y;   // one value per x; non-finite values leave a gap
  std::string color;       // any SVG colour, e.g. "#1f77b4"
  bool dashed = false;
};

struct LinePlot {
  std::string title;
  std::string x_label, y_label;
  std::vector<double> x;           // shared by every series, increasing
  std::vector<PlotSeries> series;  // each with x.size() values
};

// "Nice" tick positions (steps of 1, 2 or 5 x 10^k) covering [lo, hi], about `target` of
// them; the first tick is <= lo and the last >= hi.
std::vector<double> nice_ticks(double lo, double hi, int target);

// A self-contained SVG document (640 x 400 px).
std::string line_plot_svg(const LinePlot& plot);

// The run's loss curve: training MPJPE and validation MPJPE per epoch, mm.
std::string loss_curve_svg(const std::vector<double>& train_mm, const std::vector<double>& val_mm);

}  // namespace liftkit::train
