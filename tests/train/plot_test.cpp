// Loss-curve SVG: nice ticks cover the data, and the document has the parts a reader needs.
#include <gtest/gtest.h>

#include <fmt/format.h>

#include <cmath>
#include <sstream>

#include "train/plot_svg.h"

namespace liftkit::train {
namespace {

int count(const std::string& haystack, const std::string& needle) {
  int n = 0;
  for (size_t pos = haystack.find(needle); pos != std::string::npos; pos = haystack.find(needle, pos + 1)) ++n;
  return n;
}

TEST(Plot, NiceTicksCoverTheRange) {
  EXPECT_EQ(nice_ticks(0, 10, 6), (std::vector<double>{0, 2, 4, 6, 8, 10}));
  EXPECT_EQ(nice_ticks(1, 60, 8), (std::vector<double>{0, 10, 20, 30, 40, 50, 60}));
  const auto t = nice_ticks(43.7, 97.2, 6);  // step 20: 40 .. 100
  EXPECT_EQ(t, (std::vector<double>{40, 60, 80, 100}));
  const auto small = nice_ticks(0.0012, 0.0049, 5);
  EXPECT_LE(small.front(), 0.0012);
  EXPECT_GE(small.back(), 0.0049);
  EXPECT_NEAR(small[1] - small[0], 0.001, 1e-12);
  const auto flat = nice_ticks(5, 5, 6);  // degenerate range still gives an axis
  EXPECT_LT(flat.front(), 5);
  EXPECT_GT(flat.back(), 5);
}

TEST(Plot, LossCurveHasAxesTicksLabelsAndLegend) {
  const std::vector<double> train{120.5, 80.25, 60.0, 52.0};
  const std::vector<double> val{130.0, 90.0, NAN, 58.5};
  const std::string svg = loss_curve_svg(train, val);
  EXPECT_EQ(svg.rfind("<svg xmlns=\"http://www.w3.org/2000/svg\"", 0), 0u);
  EXPECT_NE(svg.find("</svg>"), std::string::npos);
  EXPECT_NE(svg.find(">epoch</text>"), std::string::npos);
  EXPECT_NE(svg.find(">MPJPE (mm)</text>"), std::string::npos);
  EXPECT_NE(svg.find(">train (MPJPE loss)</text>"), std::string::npos);
  EXPECT_NE(svg.find(">validation MPJPE</text>"), std::string::npos);
  // Integer epoch ticks 1..4 (no fractional epochs), y ticks 40..140 in steps of 20.
  for (const char* tick : {">1</text>", ">2</text>", ">3</text>", ">4</text>", ">40</text>", ">140</text>"})
    EXPECT_NE(svg.find(tick), std::string::npos) << tick;
  EXPECT_EQ(svg.find(">1.5</text>"), std::string::npos);
  // The NaN splits the validation line in two; the train line is one polyline.
  EXPECT_EQ(count(svg, "<polyline"), 3);
  EXPECT_EQ(count(svg, "<circle"), 7);
  EXPECT_EQ(svg.find("nan"), std::string::npos);
}

TEST(Plot, OneEpochStillDraws) {
  const std::string svg = loss_curve_svg({50.0}, {60.0});
  EXPECT_EQ(count(svg, "<circle"), 2);
  EXPECT_EQ(svg.find("nan"), std::string::npos);
  EXPECT_EQ(svg.find("inf"), std::string::npos);
}

TEST(Plot, LossCurvesOverlayOneColourPerRun) {
  const std::string svg = loss_curves_svg({{"VideoPose3D", {100, 80, 60}, {110, 90, 70}, {}, {}, {}, {}},
                                           {"+ graph attention", {90, 70}, {95, 75}, {}, {}, {}, {}}});
  for (const char* label : {">VideoPose3D train</text>", ">VideoPose3D val</text>",
                            ">+ graph attention train</text>", ">+ graph attention val</text>"})
    EXPECT_NE(svg.find(label), std::string::npos) << label;
  // Train dashed and validation solid per run; the shorter run just ends early.
  EXPECT_EQ(count(svg, "<polyline"), 4);
  EXPECT_EQ(count(svg, "<circle"), 10);
  EXPECT_EQ(count(svg, "stroke-dasharray"), 4);  // two polylines, two legend samples
  EXPECT_EQ(count(svg, "fill=\"#1f77b4\""), 6);  // run 1's dots
  EXPECT_EQ(count(svg, "fill=\"#ff7f0e\""), 4);  // run 2's dots
  EXPECT_NE(svg.find(">3</text>"), std::string::npos);
  EXPECT_EQ(svg.find("nan"), std::string::npos);
  EXPECT_EQ(count(svg, "<polygon"), 0);  // no bands without them
}

// The points="..." of every element named `tag`, in order.
std::vector<std::string> points_of(const std::string& svg, const std::string& tag) {
  std::vector<std::string> out;
  for (size_t at = svg.find("<" + tag); at != std::string::npos; at = svg.find("<" + tag, at + 1)) {
    const size_t b = svg.find("points=\"", at) + 8;
    out.push_back(svg.substr(b, svg.find('"', b) - b));
  }
  return out;
}

TEST(Plot, BandsSpanLowToHighUnderTheLines) {
  // A band whose ends equal the line: its upper edge is the line's points, its lower edge the
  // same points backwards.
  LossCurve flat{"run", {100, 80, 60}, {110, 90, 70}, {100, 80, 60}, {100, 80, 60}, {}, {}};
  const std::string svg = loss_curves_svg({flat}, "Loss curves: mean over seeds");
  EXPECT_NE(svg.find(">Loss curves: mean over seeds</text>"), std::string::npos);
  const auto bands = points_of(svg, "polygon"), lines = points_of(svg, "polyline");
  ASSERT_EQ(bands.size(), 1u);
  ASSERT_EQ(lines.size(), 2u);
  std::istringstream line_points(lines[0]);
  std::vector<std::string> p;
  for (std::string pt; line_points >> pt;) p.push_back(pt);
  ASSERT_EQ(p.size(), 3u);
  EXPECT_EQ(bands[0], fmt::format("{0} {1} {2} {2} {1} {0}", p[0], p[1], p[2]));
  EXPECT_LT(svg.find("<polygon"), svg.find("<polyline"));  // drawn underneath
  // A wider band widens the axes: 40..130 must fit (ticks 40 to 140 by 20; 60 to 110 without).
  LossCurve wide{"run", {100, 80, 60}, {110, 90, 70}, {}, {}, {95, 75, 40}, {130, 95, 75}};
  const std::string w = loss_curves_svg({wide});
  EXPECT_NE(w.find(">40</text>"), std::string::npos);
  EXPECT_NE(w.find(">140</text>"), std::string::npos);
  const std::string narrow = loss_curves_svg({{"run", {100, 80, 60}, {110, 90, 70}, {}, {}, {}, {}}});
  EXPECT_EQ(narrow.find(">40</text>"), std::string::npos);
  EXPECT_EQ(narrow.find(">140</text>"), std::string::npos);
  // A gap (non-finite end) splits the band.
  LossCurve gap{"run", {100, 80, 60, 50}, {110, 90, 70, 60}, {}, {}, {100, NAN, 60, 50}, {120, 100, 80, 70}};
  EXPECT_EQ(points_of(loss_curves_svg({gap}), "polygon").size(), 2u);
}

}  // namespace
}  // namespace liftkit::train
