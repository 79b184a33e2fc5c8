// core/zip_check.h on the fuzz seeds (tests/fuzz/make_seeds.py zip_archives): Python's
// zipfile wrote them, stored and deflated entries, zip64 included.
#include <gtest/gtest.h>

#include <string>

#include "core/error.h"
#include "core/zip_check.h"

namespace {

std::string seed(const std::string& name) { return std::string(LIFTKIT_SOURCE_DIR) + "/tests/fuzz/corpus/fuzz_zip/" + name; }

std::string refusal(const std::string& path) {
  try {
    liftkit::core::verify_zip_archive(path, "a liftkit checkpoint");
  } catch (const liftkit::Error& e) {
    return e.what();
  }
  return "";
}

TEST(ZipCheck, AcceptsStoredDeflatedAndZip64Archives) {
  EXPECT_EQ(refusal(seed("valid-stored-and-deflated.pt")), "");
  EXPECT_EQ(refusal(seed("valid-zip64.pt")), "");
}

TEST(ZipCheck, NamesTheDamagedEntryOrWhatIsMissing) {
  const std::string flipped = refusal(seed("bad-flipped-byte.pt"));
  EXPECT_NE(flipped.find("bad-flipped-byte.pt: damaged: the CRC-32 of archive entry 'archive/data.pkl'"),
            std::string::npos)
      << flipped;
  const std::string renamed = refusal(seed("bad-local-name.pt"));
  EXPECT_NE(renamed.find("archive entry 'archive/data.pkl' has another name in its local header"), std::string::npos)
      << renamed;
  for (const char* name : {"bad-truncated.pt", "bad-empty.pt"}) {
    const std::string why = refusal(seed(name));
    EXPECT_NE(why.find(std::string(name) + ": no zip end-of-central-directory record; expected a liftkit checkpoint"),
              std::string::npos)
        << why;
  }
}

}  // namespace
