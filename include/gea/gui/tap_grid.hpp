// gea/gui/tap_grid.hpp: the screen cut into patches, the way GEA names a tap.
//
// GEA discretises a tap into a 50 x 50 grid of patches over the screen (a
// 50-column, 50-row grid: docs/paper.md, "Android Control"); a tap argument is
// two integers, column then row. The screen size is an input, since Android
// Control records it per screenshot.
#pragma once

#include <cmath>
#include <cstdint>
#include <string_view>

#include "gea/detail/enum_names.hpp"
#include "gea/error.hpp"

namespace gea {

/// A patch of a TapGrid: column (from the left) and row (from the top).
struct TapPatch {
  std::int32_t col = 0;
  std::int32_t row = 0;

  friend bool operator==(TapPatch a, TapPatch b) { return a.col == b.col && a.row == b.row; }
  friend bool operator!=(TapPatch a, TapPatch b) { return !(a == b); }
};

/// A position on the screen in pixels (x from the left, y from the top).
struct ScreenPixel {
  double x = 0;
  double y = 0;
};

/// What TapGrid::patch() does with a pixel off the screen.
enum class OutOfScreen { error, clamp };

template <>
struct enum_names<OutOfScreen> {
  static constexpr const char* type = "gea::OutOfScreen";
  static constexpr detail::EnumName<OutOfScreen> table[] = {
      {OutOfScreen::error, "error"}, {OutOfScreen::clamp, "clamp"}
  };
};

/// Patch distance: the larger of the column and the row differences (a tap is
/// within t patches "horizontally and vertically" when this is <= t).
inline std::int64_t patch_distance(TapPatch a, TapPatch b) {
  const std::int64_t dc = std::int64_t(a.col) - b.col, dr = std::int64_t(a.row) - b.row;
  const std::int64_t adc = dc < 0 ? -dc : dc, adr = dr < 0 ? -dr : dr;
  return adc > adr ? adc : adr;
}

/// The screen (width x height pixels) cut into cols x rows patches.
struct TapGrid {
  std::int32_t cols = 50;
  std::int32_t rows = 50;
  std::int32_t width = 0;   ///< screen width in pixels (no default: it is per screenshot)
  std::int32_t height = 0;  ///< screen height in pixels

  /// GEA's 50 x 50 grid over a width x height screen.
  static TapGrid screen(std::int32_t width, std::int32_t height) {
    TapGrid g;
    g.width = width;
    g.height = height;
    g.validate("gea::TapGrid::screen()");
    return g;
  }

  /// Throws value_error unless the grid has positive cols and rows: all that
  /// naming a patch needs (the text grammar reads no screen size).
  void validate_patches(const char* where = "gea::TapGrid") const {
    if (cols <= 0 || rows <= 0)
      detail::fail<value_error>(where, ": the grid must have positive cols and rows, got ", cols,
                                " x ", rows);
  }

  /// Throws value_error unless the grid and the screen have positive sizes.
  void validate(const char* where = "gea::TapGrid") const {
    validate_patches(where);
    if (width <= 0 || height <= 0)
      detail::fail<value_error>(where, ": the screen must have a positive width and height, got ",
                                width, " x ", height);
  }

  bool contains(TapPatch p) const { return p.col >= 0 && p.col < cols && p.row >= 0 && p.row < rows; }

  /// The patch holding pixel (x, y). The screen spans [0, width] x [0, height]:
  /// a pixel on the right or bottom edge belongs to the last patch. A pixel off
  /// the screen is a value_error, or is moved to the nearest edge with
  /// OutOfScreen::clamp; a non-finite coordinate is always a value_error.
  TapPatch patch(double x, double y, OutOfScreen off_screen = OutOfScreen::error) const {
    static constexpr const char* where = "gea::TapGrid::patch()";
    validate(where);
    return {axis_patch(x, width, cols, off_screen, where, "x"),
            axis_patch(y, height, rows, off_screen, where, "y")};
  }
  TapPatch patch(ScreenPixel p, OutOfScreen off_screen = OutOfScreen::error) const {
    return patch(p.x, p.y, off_screen);
  }

  /// The centre of patch p in pixels; patch(centre(p)) == p.
  ScreenPixel centre(TapPatch p) const {
    static constexpr const char* where = "gea::TapGrid::centre()";
    validate(where);
    if (!contains(p))
      detail::fail<value_error>(where, ": patch (", p.col, ", ", p.row, ") is outside the ", cols,
                                " x ", rows, " grid");
    return {(p.col + 0.5) * width / cols, (p.row + 0.5) * height / rows};
  }

 private:
  static std::int32_t axis_patch(double v, std::int32_t extent, std::int32_t count,
                                 OutOfScreen off_screen, const char* where, const char* name) {
    if (!std::isfinite(v)) detail::fail<value_error>(where, ": ", name, " = ", v, " is not finite");
    if (v < 0 || v > extent) {
      if (off_screen == OutOfScreen::error)
        detail::fail<value_error>(where, ": ", name, " = ", v, " is outside the screen [0, ",
                                  extent, "]");
      v = v < 0 ? 0.0 : double(extent);
    }
    // For integer pixels the quotient is exact enough that floor never lands on
    // the wrong side of a patch border.
    const auto k = static_cast<std::int32_t>(std::floor(v * count / extent));
    return k < count ? k : count - 1;
  }
};

}  // namespace gea
