#include <catch2/catch.hpp>

#include <cmath>
#include <gea/gui/tap_grid.hpp>
#include <gea_test.hpp>

using gea::OutOfScreen;
using gea::TapPatch;
using gea::TapGrid;
using Catch::Contains;

TEST_CASE("TapGrid maps pixels of a 1080 x 1920 screen to 50 x 50 patches", "[gui]") {
  const TapGrid g = TapGrid::screen(1080, 1920);
  REQUIRE(g.cols == 50);
  REQUIRE(g.rows == 50);
  // A patch is 21.6 px wide and 38.4 px tall.
  REQUIRE(g.patch(0, 0) == TapPatch{0, 0});
  REQUIRE(g.patch(21, 38) == TapPatch{0, 0});
  REQUIRE(g.patch(22, 39) == TapPatch{1, 1});
  REQUIRE(g.patch(21.59, 38.39) == TapPatch{0, 0});
  REQUIRE(g.patch(540, 960) == TapPatch{25, 25});
  REQUIRE(g.patch(1079, 1919) == TapPatch{49, 49});
  // Every integer pixel lands in the patch whose span holds it.
  for (int x = 0; x < 1080; ++x) {
    const TapPatch p = g.patch(x, 0);
    REQUIRE(p.col * 1080 <= x * 50);
    REQUIRE(x * 50 < (p.col + 1) * 1080);
  }
}

TEST_CASE("TapGrid puts the right and bottom edges in the last patch", "[gui]") {
  const TapGrid g = TapGrid::screen(1080, 1920);
  REQUIRE(g.patch(1080, 1920) == TapPatch{49, 49});
  REQUIRE(g.patch(1080, 0) == TapPatch{49, 0});
  REQUIRE(g.patch(0, 1920) == TapPatch{0, 49});
  REQUIRE(g.patch(1079.999, 1919.999) == TapPatch{49, 49});
}

TEST_CASE("TapGrid rejects or clamps pixels off the screen, by option", "[gui]") {
  const TapGrid g = TapGrid::screen(1080, 1920);
  GEA_REQUIRE_THROWS(g.patch(1200, 5), gea::value_error,
                     Contains("gea::TapGrid::patch(): x = 1200 is outside the screen [0, 1080]"));
  GEA_REQUIRE_THROWS(g.patch(5, -0.5), gea::value_error, Contains("y = -0.5 is outside the screen [0, 1920]"));
  GEA_REQUIRE_THROWS(g.patch(1080.001, 5), gea::value_error, Contains("x = 1080"));
  GEA_REQUIRE_THROWS(g.patch(-1, 1921), gea::value_error, Contains("x = -1"));

  REQUIRE(g.patch(1200, 5, OutOfScreen::clamp) == TapPatch{49, 0});
  REQUIRE(g.patch(-40, 2500, OutOfScreen::clamp) == TapPatch{0, 49});
  REQUIRE(g.patch(-1e12, -3, OutOfScreen::clamp) == TapPatch{0, 0});
  REQUIRE(g.patch(500, 900, OutOfScreen::clamp) == g.patch(500, 900));

  // A non-finite coordinate means nothing, clamped or not.
  for (OutOfScreen o : {OutOfScreen::error, OutOfScreen::clamp}) {
    GEA_REQUIRE_THROWS(g.patch(std::nan(""), 5, o), gea::value_error, Contains("is not finite"));
    GEA_REQUIRE_THROWS(g.patch(5, INFINITY, o), gea::value_error, Contains("y = inf is not finite"));
  }
}

TEST_CASE("TapGrid::centre is the middle of the patch and maps back to it", "[gui]") {
  const TapGrid g = TapGrid::screen(1080, 1920);
  const gea::ScreenPixel c0 = g.centre({0, 0});
  REQUIRE(c0.x == Approx(10.8));
  REQUIRE(c0.y == Approx(19.2));
  const gea::ScreenPixel c = g.centre({49, 49});
  REQUIRE(c.x == Approx(1069.2));
  REQUIRE(c.y == Approx(1900.8));
  for (std::int32_t col = 0; col < g.cols; ++col)
    for (std::int32_t row = 0; row < g.rows; ++row) {
      const TapPatch p{col, row};
      REQUIRE(g.patch(g.centre(p)) == p);
      // Rounded to whole pixels, as Android Control stores taps.
      const gea::ScreenPixel q = g.centre(p);
      REQUIRE(g.patch(std::round(q.x), std::round(q.y)) == p);
    }
  GEA_REQUIRE_THROWS(g.centre({50, 0}), gea::value_error,
                     Contains("gea::TapGrid::centre(): patch (50, 0) is outside the 50 x 50 grid"));
  GEA_REQUIRE_THROWS(g.centre({0, -1}), gea::value_error, Contains("patch (0, -1)"));
}

TEST_CASE("TapGrid takes any grid and screen size", "[gui]") {
  TapGrid g;
  g.cols = 10;
  g.rows = 4;
  g.width = 100;
  g.height = 40;
  REQUIRE(g.patch(9.99, 9.99) == TapPatch{0, 0});
  REQUIRE(g.patch(10, 10) == TapPatch{1, 1});
  REQUIRE(g.patch(100, 40) == TapPatch{9, 3});
  REQUIRE(g.contains({9, 3}));
  REQUIRE_FALSE(g.contains({10, 3}));
  REQUIRE_FALSE(g.contains({9, 4}));
  REQUIRE_FALSE(g.contains({-1, 0}));
  // A screen wider than tall, as a landscape screenshot.
  const TapGrid land = TapGrid::screen(2400, 1080);
  REQUIRE(land.patch(2399, 1079) == TapPatch{49, 49});
  REQUIRE(land.patch(48, 21.6) == TapPatch{1, 1});
}

TEST_CASE("TapGrid rejects a grid or screen without a size", "[gui]") {
  GEA_REQUIRE_THROWS(TapGrid::screen(0, 1920), gea::value_error,
                     Contains("gea::TapGrid::screen(): the screen must have a positive width and height, got 0 x 1920"));
  GEA_REQUIRE_THROWS(TapGrid::screen(1080, -5), gea::value_error, Contains("got 1080 x -5"));
  TapGrid unset;  // no screen size given
  GEA_REQUIRE_THROWS(unset.patch(1, 1), gea::value_error, Contains("gea::TapGrid::patch(): the screen"));
  TapGrid no_cols = TapGrid::screen(1080, 1920);
  no_cols.cols = 0;
  GEA_REQUIRE_THROWS(no_cols.patch(1, 1), gea::value_error, Contains("positive cols and rows, got 0 x 50"));
  GEA_REQUIRE_THROWS(no_cols.centre({0, 0}), gea::value_error, Contains("gea::TapGrid::centre()"));
}

TEST_CASE("patch_distance is the larger of the column and row differences", "[gui]") {
  REQUIRE(gea::patch_distance({3, 4}, {3, 4}) == 0);
  REQUIRE(gea::patch_distance({3, 4}, {8, 4}) == 5);
  REQUIRE(gea::patch_distance({3, 4}, {1, 10}) == 6);
  REQUIRE(gea::patch_distance({10, 0}, {0, 10}) == 10);
  REQUIRE(gea::patch_distance({INT32_MIN, 0}, {INT32_MAX, 0}) == 4294967295LL);
}

TEST_CASE("OutOfScreen has string forms", "[gui]") {
  for (auto v : {gea::OutOfScreen::error, gea::OutOfScreen::clamp})
    REQUIRE(gea::from_string<gea::OutOfScreen>(gea::to_string(v)) == v);
  GEA_REQUIRE_THROWS(gea::from_string<gea::OutOfScreen>("wrap"), gea::value_error,
                     Catch::Contains("gea::from_string<gea::OutOfScreen>(): 'wrap' is not one of error, clamp"));
}
