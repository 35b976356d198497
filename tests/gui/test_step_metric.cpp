#include <catch2/catch.hpp>

#include <cmath>
#include <gea/gui/step_metric.hpp>
#include <gea_test.hpp>

using gea::UiActionType;
using gea::ScrollDirection;
using gea::StepAccuracy;
using gea::StepMatchOptions;
using gea::UiAction;
using gea::step_correct;
using Catch::Contains;

TEST_CASE("a tap is correct within 5 patches both ways: 5 passes, 6 fails", "[gui]") {
  for (auto make : {&UiAction::click, &UiAction::long_press}) {
    const UiAction truth = make({20, 20});
    REQUIRE(step_correct(make({20, 20}), truth));
    REQUIRE(step_correct(make({25, 20}), truth));
    REQUIRE(step_correct(make({15, 20}), truth));
    REQUIRE(step_correct(make({20, 25}), truth));
    REQUIRE(step_correct(make({20, 15}), truth));
    REQUIRE(step_correct(make({25, 25}), truth));
    REQUIRE(step_correct(make({15, 25}), truth));
    REQUIRE_FALSE(step_correct(make({26, 20}), truth));
    REQUIRE_FALSE(step_correct(make({14, 20}), truth));
    REQUIRE_FALSE(step_correct(make({20, 26}), truth));
    REQUIRE_FALSE(step_correct(make({20, 14}), truth));
    REQUIRE_FALSE(step_correct(make({25, 26}), truth));
    REQUIRE_FALSE(step_correct(make({26, 26}), truth));
  }
  // The type must match: a tap is not a long press.
  REQUIRE_FALSE(step_correct(UiAction::click({20, 20}), UiAction::long_press({20, 20})));
  REQUIRE_FALSE(step_correct(UiAction::long_press({20, 20}), UiAction::click({20, 20})));
}

TEST_CASE("the tap tolerance is a parameter", "[gui]") {
  StepMatchOptions exact;
  exact.tap_tolerance = 0;
  REQUIRE(step_correct(UiAction::click({3, 4}), UiAction::click({3, 4}), exact));
  REQUIRE_FALSE(step_correct(UiAction::click({3, 5}), UiAction::click({3, 4}), exact));
  StepMatchOptions wide;
  wide.tap_tolerance = 10;
  REQUIRE(step_correct(UiAction::click({13, 14}), UiAction::click({3, 4}), wide));
  REQUIRE_FALSE(step_correct(UiAction::click({14, 4}), UiAction::click({3, 4}), wide));
  StepMatchOptions bad;
  bad.tap_tolerance = -1;
  GEA_REQUIRE_THROWS(step_correct(UiAction::wait(), UiAction::wait(), bad), gea::value_error,
                     Contains("gea::StepMatchOptions::validate(): tap_tolerance must be >= 0, got -1"));
  GEA_REQUIRE_THROWS(StepAccuracy{bad}, gea::value_error, Contains("gea::StepMatchOptions::validate(): tap_tolerance must be >= 0, got -1"));
}

TEST_CASE("input text is correct when either string contains the other", "[gui]") {
  const UiAction truth = UiAction::input_text("hello world");
  REQUIRE(step_correct(UiAction::input_text("hello world"), truth));
  REQUIRE(step_correct(UiAction::input_text("hello"), truth));                // truth contains prediction
  REQUIRE(step_correct(UiAction::input_text("lo wo"), truth));
  REQUIRE(step_correct(UiAction::input_text("say hello world now"), truth));  // prediction contains truth
  REQUIRE_FALSE(step_correct(UiAction::input_text("hello there"), truth));
  REQUIRE_FALSE(step_correct(UiAction::input_text("helloworld"), truth));
  // Literal by default; ASCII case folding by option.
  REQUIRE_FALSE(step_correct(UiAction::input_text("Hello"), truth));
  StepMatchOptions fold;
  fold.text_ignore_case = true;
  REQUIRE(step_correct(UiAction::input_text("Hello"), truth, fold));
  REQUIRE(step_correct(UiAction::input_text("SAY HELLO WORLD"), truth, fold));
  REQUIRE_FALSE(step_correct(UiAction::input_text("HELLO THERE"), truth, fold));
  // The rule read literally: the empty string is in every string.
  REQUIRE(step_correct(UiAction::input_text(""), truth));
  REQUIRE(step_correct(truth, UiAction::input_text("")));
  // An app name is not typed text.
  REQUIRE_FALSE(step_correct(UiAction::open_app("hello world"), truth));
}

TEST_CASE("scroll needs the direction, open app the name ignoring case", "[gui]") {
  REQUIRE(step_correct(UiAction::scroll(ScrollDirection::up), UiAction::scroll(ScrollDirection::up)));
  REQUIRE_FALSE(step_correct(UiAction::scroll(ScrollDirection::down), UiAction::scroll(ScrollDirection::up)));
  REQUIRE_FALSE(step_correct(UiAction::scroll(ScrollDirection::left), UiAction::scroll(ScrollDirection::right)));
  REQUIRE(step_correct(UiAction::open_app("gmail"), UiAction::open_app("Gmail")));
  REQUIRE(step_correct(UiAction::open_app("GOOGLE MAPS"), UiAction::open_app("Google Maps")));
  REQUIRE_FALSE(step_correct(UiAction::open_app("Gmail Go"), UiAction::open_app("Gmail")));
  REQUIRE_FALSE(step_correct(UiAction::open_app("Gmai"), UiAction::open_app("Gmail")));
}

TEST_CASE("argument-free actions are correct when the type matches", "[gui]") {
  REQUIRE(step_correct(UiAction::navigate_home(), UiAction::navigate_home()));
  REQUIRE(step_correct(UiAction::navigate_back(), UiAction::navigate_back()));
  REQUIRE(step_correct(UiAction::wait(), UiAction::wait()));
  REQUIRE_FALSE(step_correct(UiAction::navigate_home(), UiAction::navigate_back()));
  REQUIRE_FALSE(step_correct(UiAction::wait(), UiAction::navigate_back()));
  REQUIRE_FALSE(step_correct(UiAction::scroll(ScrollDirection::down), UiAction::wait()));
}

TEST_CASE("StepAccuracy counts overall and per type of the truth", "[gui]") {
  StepAccuracy acc;
  REQUIRE(std::isnan(acc.overall().rate()));
  REQUIRE(acc.add(UiAction::click({10, 10}), UiAction::click({12, 9})));
  REQUIRE_FALSE(acc.add(UiAction::click({10, 10}), UiAction::click({16, 9})));
  REQUIRE_FALSE(acc.add(UiAction::wait(), UiAction::click({1, 1})));
  REQUIRE(acc.add(UiAction::scroll(ScrollDirection::up), UiAction::scroll(ScrollDirection::up)));
  REQUIRE(acc.add(UiAction::input_text("abc"), UiAction::input_text("xabcx")));
  acc.add_unparsed(UiAction::input_text("abc"));

  REQUIRE(acc.of(UiActionType::click).correct == 1);
  REQUIRE(acc.of(UiActionType::click).total == 3);
  REQUIRE(acc.of(UiActionType::click).rate() == Approx(1.0 / 3));
  REQUIRE(acc.of(UiActionType::scroll).rate() == 1.0);
  REQUIRE(acc.of(UiActionType::input_text).rate() == 0.5);
  REQUIRE(acc.of(UiActionType::wait).total == 0);  // the wrong "wait" counts under the truth's type
  REQUIRE(std::isnan(acc.of(UiActionType::wait).rate()));
  REQUIRE(acc.overall().correct == 3);
  REQUIRE(acc.overall().total == 6);
  REQUIRE(acc.overall().rate() == 0.5);

  StepAccuracy other;
  other.add(UiAction::wait(), UiAction::wait());
  other.add(UiAction::navigate_back(), UiAction::navigate_home());
  acc.merge(other);
  REQUIRE(acc.overall().total == 8);
  REQUIRE(acc.overall().correct == 4);
  REQUIRE(acc.of(UiActionType::wait).rate() == 1.0);
  REQUIRE(acc.of(UiActionType::navigate_home).rate() == 0.0);
}

TEST_CASE("StepAccuracy applies its own match options", "[gui]") {
  StepMatchOptions loose;
  loose.tap_tolerance = 8;
  StepAccuracy strict, wide(loose);
  REQUIRE_FALSE(strict.add(UiAction::click({0, 0}), UiAction::click({7, 7})));
  REQUIRE(wide.add(UiAction::click({0, 0}), UiAction::click({7, 7})));
  REQUIRE(wide.match().tap_tolerance == 8);
}
