// Reports for `liftkit data`: one-line dataset counts and the built-in camera parameters.
#pragma once

#include <ostream>
#include <string>
#include <vector>

#include "data/dataset.h"

namespace liftkit::data {

// "7 subjects, 210 actions, 4 cameras per subject, 126000 frames": frames count each
// action once (per camera they are the same), the 2D length.
std::string dataset_counts(const Dataset& dataset);

// The Human3.6M cameras of `subjects` (h36m_cameras), as text (translation in metres) or,
// with `json`, as {subject: [camera, ...]} with every float printed as the shortest text
// that reads back as the same float. Throws liftkit::Error for an unknown subject.
void write_cameras(const std::vector<std::string>& subjects, bool json, std::ostream& out);

}  // namespace liftkit::data
