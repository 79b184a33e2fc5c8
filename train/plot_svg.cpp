// SVG line plots written by hand: a plot area with a frame, "nice" ticks with grid lines,
// axis labels, polylines per series and a legend box in the top-right corner.
#include "train/plot_svg.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "core/error.h"
#include "core/markup.h"

namespace liftkit::train {
namespace {

constexpr double kWidth = 640, kHeight = 400;
constexpr double kLeft = 70, kRight = 20, kTop = 40, kBottom = 55;  // margins, px

std::string num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f", v);
  return buf;
}

// Tick label with no more decimals than the step needs.
std::string tick_label(double v, double step) {
  const int decimals = std::max(0, static_cast<int>(std::ceil(-std::log10(step) - 1e-9)));
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, std::abs(v) < step * 1e-6 ? 0.0 : v);
  return buf;
}

}  // namespace

std::vector<double> nice_ticks(double lo, double hi, int target) {
  LIFTKIT_ASSERT(std::isfinite(lo) && std::isfinite(hi) && lo <= hi && target >= 2, "tick range");
  if (hi - lo < 1e-12 * std::max(1.0, std::abs(hi))) {
    lo -= 0.5;
    hi += 0.5;
  }
  const double raw = (hi - lo) / (target - 1);
  const double magnitude = std::pow(10.0, std::floor(std::log10(raw)));
  double step = 10 * magnitude;
  for (double m : {1.0, 2.0, 5.0}) {
    if (m * magnitude >= raw) {
      step = m * magnitude;
      break;
    }
  }
  std::vector<double> ticks;
  const double first = std::floor(lo / step + 1e-9) * step;
  for (double t = first; ; t += step) {
    ticks.push_back(t);
    if (t >= hi - 1e-9 * step) break;
  }
  return ticks;
}

std::string line_plot_svg(const LinePlot& plot) {
  LIFTKIT_ASSERT(!plot.x.empty(), "a plot needs at least one x value");
  for (const auto& s : plot.series) {
    LIFTKIT_ASSERT(s.y.size() == plot.x.size(), "series length");
    LIFTKIT_ASSERT(s.lo.size() == s.hi.size() && (s.lo.empty() || s.lo.size() == plot.x.size()), "band length");
  }

  double y_lo = INFINITY, y_hi = -INFINITY;
  for (const auto& s : plot.series)
    for (const auto* values : {&s.y, &s.lo, &s.hi})
      for (double v : *values)
        if (std::isfinite(v)) y_lo = std::min(y_lo, v), y_hi = std::max(y_hi, v);
  if (!std::isfinite(y_lo)) y_lo = 0, y_hi = 1;  // nothing to draw: an empty frame
  const double x_lo = plot.x.front(), x_hi = plot.x.back();
  std::vector<double> xt = nice_ticks(x_lo, x_hi, 8);
  // Epochs are integers: never tick between them.
  if (xt.size() > 1 && xt[1] - xt[0] < 1) {
    xt.clear();
    for (double t = std::floor(x_lo); t <= std::ceil(x_hi); t += 1) xt.push_back(t);
    if (xt.size() == 1) xt = {xt[0] - 1, xt[0], xt[0] + 1};
  }
  const std::vector<double> yt = nice_ticks(y_lo, y_hi, 6);
  const double x0 = xt.front(), x1 = xt.back(), y0 = yt.front(), y1 = yt.back();
  const double pw = kWidth - kLeft - kRight, ph = kHeight - kTop - kBottom;
  auto px = [&](double x) { return kLeft + (x - x0) / (x1 - x0) * pw; };
  auto py = [&](double y) { return kTop + ph - (y - y0) / (y1 - y0) * ph; };

  std::ostringstream os;
  os << "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" << kWidth << "\" height=\"" << kHeight
     << "\" viewBox=\"0 0 " << kWidth << " " << kHeight
     << "\" font-family=\"sans-serif\" font-size=\"12\">\n";
  os << "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n";
  os << "<text x=\"" << kWidth / 2 << "\" y=\"22\" text-anchor=\"middle\" font-size=\"15\">"
     << core::markup_escaped(plot.title) << "</text>\n";
  // Grid and ticks.
  const double step_x = xt.size() > 1 ? xt[1] - xt[0] : 1, step_y = yt.size() > 1 ? yt[1] - yt[0] : 1;
  for (double t : yt) {
    os << "<line x1=\"" << num(kLeft) << "\" y1=\"" << num(py(t)) << "\" x2=\"" << num(kLeft + pw)
       << "\" y2=\"" << num(py(t)) << "\" stroke=\"#e0e0e0\"/>\n";
    os << "<text x=\"" << num(kLeft - 6) << "\" y=\"" << num(py(t) + 4)
       << "\" text-anchor=\"end\">" << tick_label(t, step_y) << "</text>\n";
  }
  for (double t : xt) {
    os << "<line x1=\"" << num(px(t)) << "\" y1=\"" << num(kTop + ph) << "\" x2=\"" << num(px(t))
       << "\" y2=\"" << num(kTop + ph + 5) << "\" stroke=\"black\"/>\n";
    os << "<text x=\"" << num(px(t)) << "\" y=\"" << num(kTop + ph + 18)
       << "\" text-anchor=\"middle\">" << tick_label(t, step_x) << "</text>\n";
  }
  os << "<rect x=\"" << num(kLeft) << "\" y=\"" << num(kTop) << "\" width=\"" << num(pw)
     << "\" height=\"" << num(ph) << "\" fill=\"none\" stroke=\"black\"/>\n";
  // Axis labels.
  os << "<text x=\"" << num(kLeft + pw / 2) << "\" y=\"" << num(kHeight - 12)
     << "\" text-anchor=\"middle\">" << core::markup_escaped(plot.x_label) << "</text>\n";
  os << "<text transform=\"translate(18 " << num(kTop + ph / 2)
     << ") rotate(-90)\" text-anchor=\"middle\">" << core::markup_escaped(plot.y_label) << "</text>\n";
  // Bands first, under every line: one polygon per run of finite lo and hi.
  for (const auto& s : plot.series) {
    size_t i = 0;
    while (i < s.lo.size()) {
      if (!std::isfinite(s.lo[i]) || !std::isfinite(s.hi[i])) {
        ++i;
        continue;
      }
      size_t end = i;
      while (end < s.lo.size() && std::isfinite(s.lo[end]) && std::isfinite(s.hi[end])) ++end;
      std::string points;
      for (size_t k = i; k < end; ++k) points += num(px(plot.x[k])) + "," + num(py(s.hi[k])) + " ";
      for (size_t k = end; k-- > i;) points += num(px(plot.x[k])) + "," + num(py(s.lo[k])) + " ";
      points.pop_back();
      os << "<polygon class=\"band\" fill=\"" << core::markup_escaped(s.color) << "\" fill-opacity=\"0.15\" "
         << "stroke=\"none\" points=\"" << points << "\"/>\n";
      i = end;
    }
  }
  // Series: polylines broken at non-finite values, plus a dot per point.
  for (const auto& s : plot.series) {
    const std::string style = "fill=\"none\" stroke=\"" + core::markup_escaped(s.color) + "\" stroke-width=\"2\"" +
                              (s.dashed ? " stroke-dasharray=\"6 4\"" : "");
    std::string points;
    auto flush = [&]() {
      if (!points.empty()) os << "<polyline " << style << " points=\"" << points << "\"/>\n";
      points.clear();
    };
    for (size_t i = 0; i < plot.x.size(); ++i) {
      if (!std::isfinite(s.y[i])) {
        flush();
        continue;
      }
      points += (points.empty() ? "" : " ") + num(px(plot.x[i])) + "," + num(py(s.y[i]));
      os << "<circle cx=\"" << num(px(plot.x[i])) << "\" cy=\"" << num(py(s.y[i]))
         << "\" r=\"2.5\" fill=\"" << core::markup_escaped(s.color) << "\"/>\n";
    }
    flush();
  }
  // Legend, top right inside the plot area.
  const double lx = kLeft + pw - plot.legend_width - 10, ly = kTop + 10;
  os << "<rect x=\"" << num(lx) << "\" y=\"" << num(ly) << "\" width=\"" << plot.legend_width
     << "\" height=\"" << num(8 + 18.0 * plot.series.size()) << "\" fill=\"white\" stroke=\"#999999\"/>\n";
  for (size_t i = 0; i < plot.series.size(); ++i) {
    const auto& s = plot.series[i];
    const double y = ly + 16 + 18.0 * i;
    os << "<line x1=\"" << num(lx + 8) << "\" y1=\"" << num(y - 4) << "\" x2=\"" << num(lx + 36)
       << "\" y2=\"" << num(y - 4) << "\" stroke=\"" << core::markup_escaped(s.color) << "\" stroke-width=\"2\""
       << (s.dashed ? " stroke-dasharray=\"6 4\"" : "") << "/>\n";
    os << "<text x=\"" << num(lx + 44) << "\" y=\"" << num(y) << "\">" << core::markup_escaped(s.label)
       << "</text>\n";
  }
  os << "</svg>\n";
  return os.str();
}

std::string loss_curve_svg(const std::vector<double>& train_mm, const std::vector<double>& val_mm,
                           std::vector<PlotSeries> extra) {
  LIFTKIT_ASSERT(train_mm.size() == val_mm.size() && !train_mm.empty(), "one value per epoch");
  LinePlot plot;
  plot.title = "Loss curve";
  plot.x_label = "epoch";
  plot.y_label = "MPJPE (mm)";
  for (size_t i = 0; i < train_mm.size(); ++i) plot.x.push_back(static_cast<double>(i + 1));
  plot.series.push_back(PlotSeries{"train (MPJPE loss)", train_mm, "#1f77b4", true, {}, {}});
  plot.series.push_back(PlotSeries{"validation MPJPE", val_mm, "#ff7f0e", false, {}, {}});
  static const char* const kExtraColors[] = {"#2ca02c", "#d62728", "#9467bd", "#8c564b"};
  for (size_t i = 0; i < extra.size(); ++i) {
    LIFTKIT_ASSERT(extra[i].y.size() == train_mm.size(), "one value per epoch: " + extra[i].label);
    extra[i].color = kExtraColors[i % 4];
    plot.series.push_back(std::move(extra[i]));
  }
  if (!extra.empty()) plot.legend_width = 230;
  return line_plot_svg(plot);
}

std::string loss_curves_svg(const std::vector<LossCurve>& runs, const std::string& title) {
  // Matplotlib's "tab10" colours: distinct, and readable on white.
  static const char* const kColors[] = {"#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd",
                                        "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"};
  size_t epochs = 0, longest_label = 0;
  for (const auto& r : runs) {
    LIFTKIT_ASSERT(r.train_mm.size() == r.val_mm.size(), "one value per epoch: " + r.label);
    epochs = std::max(epochs, r.train_mm.size());
    longest_label = std::max(longest_label, r.label.size());
  }
  LIFTKIT_ASSERT(epochs > 0, "loss curves need at least one epoch");
  LinePlot plot;
  plot.title = title;
  plot.x_label = "epoch";
  plot.y_label = "MPJPE (mm)";
  // About 7 px per character at 12 px sans-serif, after the 44 px of line sample.
  plot.legend_width = std::max(160.0, 52 + 7.0 * static_cast<double>(longest_label + 6));
  for (size_t i = 0; i < epochs; ++i) plot.x.push_back(static_cast<double>(i + 1));
  for (size_t i = 0; i < runs.size(); ++i) {
    const std::string color = kColors[i % (sizeof kColors / sizeof kColors[0])];
    auto padded = [&](std::vector<double> y) {  // shorter runs leave a gap at the end
      y.resize(epochs, NAN);
      return y;
    };
    auto band = [&](const std::vector<double>& y) { return y.empty() ? y : padded(y); };
    plot.series.push_back(PlotSeries{runs[i].label + " train", padded(runs[i].train_mm), color, true,
                                     band(runs[i].train_lo), band(runs[i].train_hi)});
    plot.series.push_back(PlotSeries{runs[i].label + " val", padded(runs[i].val_mm), color, false,
                                     band(runs[i].val_lo), band(runs[i].val_hi)});
  }
  return line_plot_svg(plot);
}

}  // namespace liftkit::train
