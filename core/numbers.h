// Mathematical constants, once for every library (C++17 has no std::numbers).
#pragma once

namespace liftkit {

inline constexpr double kPi = 3.14159265358979323846;
inline constexpr double kDegToRad = kPi / 180.0;
inline constexpr double kRadToDeg = 180.0 / kPi;

}  // namespace liftkit
