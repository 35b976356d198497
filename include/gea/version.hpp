// gea/version.hpp: the version of gea. A test checks it against project(VERSION)
// in the top-level CMakeLists.txt, so a copy of include/ carries its version.
#pragma once

#define GEA_VERSION_MAJOR 0
#define GEA_VERSION_MINOR 1
#define GEA_VERSION_PATCH 0
/// major * 10000 + minor * 100 + patch, for #if comparisons.
#define GEA_VERSION (GEA_VERSION_MAJOR * 10000 + GEA_VERSION_MINOR * 100 + GEA_VERSION_PATCH)
#define GEA_VERSION_STRING "0.1.0"

namespace gea {

struct Version {
  int major, minor, patch;
  const char* string;
};

/// The version of the gea headers this translation unit was compiled with.
inline constexpr Version version{GEA_VERSION_MAJOR, GEA_VERSION_MINOR, GEA_VERSION_PATCH, GEA_VERSION_STRING};

}  // namespace gea
