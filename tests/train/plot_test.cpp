// Loss-curve SVG: nice ticks cover the data, and the document has the parts a reader needs.
#include <gtest/gtest.h>

#include <cmath>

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
  const std::string svg = loss_curves_svg({{"VideoPose3D", {100, 80, 60}, {110, 90, 70}},
                                           {"+ graph attention", {90, 70}, {95, 75}}});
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
}

}  // namespace
}  // namespace liftkit::train
