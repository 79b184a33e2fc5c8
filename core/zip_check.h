// Whole-archive integrity of the zip files LibTorch writes (checkpoints): every entry's
// stored CRC-32 against its bytes. LibTorch checks only the records a reader opens, so a
// damaged record elsewhere (the optimizer state, when eval reads the model) would pass
// unnoticed; every checkpoint reader calls this first.
#pragma once

#include <string>

namespace liftkit::core {

// Throws liftkit::Error naming `path` and the entry when the file is not a readable zip
// archive (no end-of-central-directory record, entries outside the file) or an entry's
// CRC-32 does not match its data. `what` names the expected kind of file in messages, e.g.
// "a liftkit checkpoint". Entries may be stored (the tensors) or deflated (LibTorch's code
// records), checked on their inflated bytes. Reads the whole file once (zlib).
void verify_zip_archive(const std::string& path, const std::string& what);

}  // namespace liftkit::core
