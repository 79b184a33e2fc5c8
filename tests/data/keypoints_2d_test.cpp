// AlphaPose results -> Human3.6M keypoints: the joint mapping by hand, person selection,
// frame numbers from image_id, gap filling known answers, and bad files named.
#include "data/keypoints_2d.h"

#include <gtest/gtest.h>

#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include "core/error.h"

namespace liftkit::data {
namespace {

// COCO keypoint i at (10 i + dx, 100 + i + dy) with score s.
std::vector<float> coco_pose(float dx, float dy, float s = 0.9f) {
  std::vector<float> k;
  for (int i = 0; i < 17; ++i) k.insert(k.end(), {10.0f * i + dx, 100.0f + i + dy, s});
  return k;
}

std::string detection(const std::string& image_id, const std::vector<float>& k, double score, int idx = -1) {
  std::string ks;
  for (size_t i = 0; i < k.size(); ++i) ks += (i ? "," : "") + std::to_string(k[i]);
  std::string out = "{\"image_id\": \"" + image_id + "\", \"category_id\": 1, \"keypoints\": [" + ks +
                    "], \"score\": " + std::to_string(score);
  if (idx >= 0) out += ", \"idx\": " + std::to_string(idx);
  return out + "}";
}

class AlphaPose : public ::testing::Test {
 protected:
  std::string write(const std::string& text) {
    path_ = (std::filesystem::temp_directory_path() /
             ("liftkit-alphapose-" + std::to_string(::getpid()) + "-" + std::to_string(n_++) + ".json"))
                .string();
    std::ofstream(path_) << text;
    return path_;
  }
  void TearDown() override { std::remove(path_.c_str()); }
  std::string path_;
  int n_ = 0;
};

float px(const Keypoints2D& k, int64_t t, int j, int d) {
  return k.pixels.values[static_cast<size_t>((t * 17 + j) * 2 + d)];
}

TEST(CocoToH36m, MapsEveryJointAsDocumented) {
  const std::vector<float> k = coco_pose(0, 0);
  const std::vector<float> h = coco_to_h36m(k.data());
  auto x = [&](int j) { return h[static_cast<size_t>(3 * j)]; };
  // COCO x = 10 i: hips 11/12 -> pelvis 115, shoulders 5/6 -> thorax 55, spine their mean 85.
  EXPECT_FLOAT_EQ(x(0), 115.0f);
  EXPECT_FLOAT_EQ(x(1), 120.0f);  // RHip = COCO 12
  EXPECT_FLOAT_EQ(x(2), 140.0f);  // RKnee = 14
  EXPECT_FLOAT_EQ(x(3), 160.0f);  // RFoot = 16
  EXPECT_FLOAT_EQ(x(4), 110.0f);  // LHip = 11
  EXPECT_FLOAT_EQ(x(5), 130.0f);
  EXPECT_FLOAT_EQ(x(6), 150.0f);
  EXPECT_FLOAT_EQ(x(7), 85.0f);
  EXPECT_FLOAT_EQ(x(8), 55.0f);
  EXPECT_FLOAT_EQ(x(9), 0.0f);    // nose
  // Head = ears' midpoint (35) + eyes' midpoint (15) - nose (0) = 50.
  EXPECT_FLOAT_EQ(x(10), 50.0f);
  EXPECT_FLOAT_EQ(x(11), 50.0f);  // LShoulder = 5
  EXPECT_FLOAT_EQ(x(12), 70.0f);  // LElbow = 7
  EXPECT_FLOAT_EQ(x(13), 90.0f);  // LWrist = 9
  EXPECT_FLOAT_EQ(x(14), 60.0f);
  EXPECT_FLOAT_EQ(x(15), 80.0f);
  EXPECT_FLOAT_EQ(x(16), 100.0f);
  // Derived joints take their weakest source's score.
  std::vector<float> weak = k;
  weak[3 * 12 + 2] = 0.1f;
  EXPECT_FLOAT_EQ(coco_to_h36m(weak.data())[3 * 0 + 2], 0.1f);
  EXPECT_FLOAT_EQ(coco_to_h36m(weak.data())[3 * 7 + 2], 0.1f);
}

TEST(FillGaps, InterpolatesLinearlyAndHoldsTheEnds) {
  FloatArray xy({5, 1, 2});
  for (int t = 0; t < 5; ++t) xy.values[static_cast<size_t>(2 * t)] = 100.0f * t;
  const std::vector<uint8_t> observed{0, 1, 0, 0, 1};
  EXPECT_EQ(fill_gaps(xy, observed, "x"), 3);
  EXPECT_FLOAT_EQ(xy.values[0], 100.0f);  // held from frame 1
  EXPECT_FLOAT_EQ(xy.values[4], 200.0f);  // 1/3 of the way from 100 to 400
  EXPECT_FLOAT_EQ(xy.values[6], 300.0f);
  EXPECT_FLOAT_EQ(xy.values[8], 400.0f);
  FloatArray never({2, 1, 2});
  EXPECT_THROW(fill_gaps(never, {0, 0}, "x"), Error);
}

TEST_F(AlphaPose, PicksTheBestScoreOrTheTrackedPersonAndFillsMissingFrames) {
  const std::string file = write("[" + detection("000010.jpg", coco_pose(0, 0), 0.9, 1) + "," +
                                 detection("000010.jpg", coco_pose(1000, 0), 0.5, 2) + "," +
                                 detection("000013.jpg", coco_pose(30, 0), 0.4, 1) + "," +
                                 detection("000013.jpg", coco_pose(1030, 0), 0.8, 2) + "]");
  const Keypoints2D best = read_alphapose(file, {});
  EXPECT_EQ(best.first_frame, 10);
  ASSERT_EQ(best.pixels.dim(0), 4);  // frames 10..13
  EXPECT_EQ(best.frames_missing, 2);
  EXPECT_EQ(best.joints_filled, 2 * 17);
  EXPECT_FLOAT_EQ(px(best, 0, 4, 0), 110.0f);         // person 1 (0.9) at frame 10
  EXPECT_FLOAT_EQ(px(best, 3, 4, 0), 1140.0f);        // person 2 (0.8) at frame 13
  EXPECT_FLOAT_EQ(px(best, 1, 4, 0), 110.0f + 1030.0f / 3);  // interpolated
  const Keypoints2D one = read_alphapose(file, {1, 0.3});
  EXPECT_FLOAT_EQ(px(one, 3, 4, 0), 140.0f);
  EXPECT_FLOAT_EQ(px(one, 2, 4, 0), 130.0f);
  EXPECT_THROW(read_alphapose(file, {7, 0.3}), Error);
}

TEST_F(AlphaPose, LowConfidenceJointsAreFilledFromNeighbours) {
  std::vector<float> mid = coco_pose(10, 0);
  mid[3 * 9 + 2] = 0.05f;  // left wrist (H36M 13) unsure in the middle frame
  mid[3 * 9] = 9999.0f;
  const std::string file = write("[" + detection("f_0.png", coco_pose(0, 0), 0.9) + "," +
                                 detection("f_1.png", mid, 0.9) + "," + detection("f_2.png", coco_pose(20, 0), 0.9) +
                                 "]");
  const Keypoints2D k = read_alphapose(file, {});
  EXPECT_EQ(k.frames_missing, 0);
  EXPECT_EQ(k.joints_filled, 1);
  EXPECT_FLOAT_EQ(px(k, 1, 13, 0), 100.0f);  // between 90 and 110, not 9999
}

TEST_F(AlphaPose, BadFilesAreNamedWithTheEntry) {
  for (const std::string& text :
       {std::string("{\"not\": \"a list\"}"), std::string("[{\"image_id\": \"1.jpg\", \"keypoints\": [1, 2]}]"),
        std::string("[{\"image_id\": \"nodigits.jpg\", \"keypoints\": []}]"), std::string("[1, 2"),
        std::string("[]")}) {
    const std::string file = write(text);
    try {
      read_alphapose(file, {});
      ADD_FAILURE() << "accepted " << text;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(file), std::string::npos) << e.what();
    }
  }
  const std::string file = write("[" + detection("1.jpg", coco_pose(0, 0), 0.9) + "]");
  EXPECT_THROW(read_alphapose(file, {3, 0.3}), Error);  // --person without idx
}


// Found by fuzz_alphapose (tests/fuzz/corpus/fuzz_alphapose/crash-*): each was a crash or
// undefined behaviour in the reader, and is now an Error naming the file, or a clean answer.
TEST(AlphaPoseText, NumbersBeyondDoubleAreAnErrorNotAnUncaughtException) {
  // nlohmann throws out_of_range (not parse_error) for 7.97e310.
  const std::string text = "[" + detection("1.jpg", coco_pose(0, 0), 0.9) + "]";
  std::string huge = text;
  huge.replace(huge.find("\"score\": ") + 9, 8, "797.14e308");
  EXPECT_THROW(
      {
        try {
          parse_alphapose(huge, "big.json", {});
        } catch (const Error& e) {
          EXPECT_NE(std::string(e.what()).find("big.json: not valid JSON"), std::string::npos) << e.what();
          throw;
        }
      },
      Error);
}

TEST(AlphaPoseText, CoordinatesBeyondFloatOrAnyImageAreRefused) {
  for (const float bad : {3e38f, -2e7f}) {
    std::vector<float> k = coco_pose(0, 0);
    k[3 * 11] = k[3 * 12] = bad;  // both hips' x: 3e38 + 3e38 overflowed the pelvis midpoint to inf
    const std::string text = "[" + detection("1.jpg", k, 0.9) + "]";
    try {
      parse_alphapose(text, "far.json", {});
      ADD_FAILURE() << "accepted x = " << bad;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("far.json: detection 0: 'keypoints' holds"), std::string::npos) << e.what();
    }
  }
  // 1e39 does not fit a float at all (the conversion was undefined behaviour).
  std::string text = "[" + detection("1.jpg", coco_pose(0, 0), 0.9) + "]";
  text.replace(text.find("[0.000000") + 1, 8, "1e39");
  EXPECT_THROW(parse_alphapose(text, "far.json", {}), Error);
}

// The message parse_alphapose throws for `text`, or "" when it accepts it.
std::string alphapose_error(const std::string& text, const AlphaPoseOptions& options) {
  try {
    parse_alphapose(text, "ids.json", options);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

TEST(AlphaPoseText, TrackingIdsAreOneIntegerAndScoresNumbers) {
  const std::string text = "[" + detection("1.jpg", coco_pose(0, 0), 0.9, 7) + "," + detection("2.jpg", coco_pose(0, 0), 0.9, 8) + "]";
  auto with = [&](const std::string& from, const std::string& to) {
    std::string t = text;
    t.replace(t.find(from), from.size(), to);
    return t;
  };
  // A list of one id is AlphaPose's own form: person 2 is the second detection.
  const Keypoints2D two = parse_alphapose(with("\"idx\": 8", "\"idx\": [2]"), "ids.json", {2, 0.3});
  EXPECT_EQ(two.first_frame, 2);
  EXPECT_EQ(two.pixels.dim(0), 1);
  // Refused, naming the detection and the field (issue 17: these were accepted or misread).
  // 1.5 is no integer (get<int64_t> truncated it to 1); [1, 2] names two tracks.
  for (const auto& [idx, why] : std::vector<std::pair<std::string, std::string>>{
           {"1.5", "'idx' is 1.5"}, {"[1, 2]", "'idx' is a list of 2 values"}, {"\"1\"", "'idx' is a string"},
           {"null", "'idx' is null"}}) {
    const std::string message = alphapose_error(with("\"idx\": 7", "\"idx\": " + idx), {1, 0.3});
    EXPECT_NE(message.find("ids.json: detection 0: " + why), std::string::npos) << idx << ": " << message;
  }
  const std::string score = alphapose_error(with("\"score\": 0.900000", "\"score\": \"high\""), {});
  EXPECT_NE(score.find("ids.json: detection 0: 'score' is a string (\"high\"); expected a finite number"),
            std::string::npos)
      << score;
  // JSON syntax errors in liftkit's words, without the library's "[json.exception...]" tag.
  const std::string syntax = alphapose_error("[{\"image_id\" 1}]", {});
  EXPECT_NE(syntax.find("ids.json: not valid JSON (byte"), std::string::npos) << syntax;
  EXPECT_EQ(syntax.find("json.exception"), std::string::npos) << syntax;
}

TEST(AlphaPoseText, AFrameSpanBeyondTheLimitIsRefusedBeforeAllocating) {
  const std::string far = std::to_string(kMaxAlphaPoseFrames) + ".jpg";  // frames 0 .. limit: one too many
  const std::string text = "[" + detection("0.jpg", coco_pose(0, 0), 0.9) + "," + detection(far, coco_pose(0, 0), 0.9) + "]";
  try {
    parse_alphapose(text, "span.json", {});
    ADD_FAILURE() << "accepted a span of " << kMaxAlphaPoseFrames + 1 << " frames";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("span.json: detections span frames 0 to " + std::to_string(kMaxAlphaPoseFrames)),
              std::string::npos) << e.what();
  }
  // 10^15 frames apart was a 10^17-byte allocation.
  const std::string huge = "[" + detection("0.jpg", coco_pose(0, 0), 0.9) + "," +
                           detection("999999999999999.jpg", coco_pose(0, 0), 0.9) + "]";
  EXPECT_THROW(parse_alphapose(huge, "span.json", {}), Error);
  const std::string ok = "[" + detection("0.jpg", coco_pose(0, 0), 0.9) + "," +
                         detection(std::to_string(kMaxAlphaPoseFrames - 1) + ".jpg", coco_pose(0, 0), 0.9) + "]";
  EXPECT_EQ(parse_alphapose(ok, "span.json", {}).pixels.dim(0), kMaxAlphaPoseFrames);
}

TEST_F(AlphaPose, ReadAlphaPoseIsParseAlphaPoseOnTheFile) {
  const std::string text = "[" + detection("3.jpg", coco_pose(0, 0), 0.9) + "," + detection("5.jpg", coco_pose(20, 0), 0.9) + "]";
  const std::string file = write(text);
  const Keypoints2D a = read_alphapose(file, {}), b = parse_alphapose(text, file, {});
  EXPECT_EQ(a.pixels.shape, b.pixels.shape);
  EXPECT_EQ(a.pixels.values, b.pixels.values);
  EXPECT_EQ(a.frames_missing, 1);
}

}  // namespace
}  // namespace liftkit::data
