// One Android Control action (JSON text) on a screen whose size the first
// bytes choose, the action written back (as a JSON object and as text) and
// read again.
#include <gea/gui/android_control_json.hpp>

#include "../fuzz.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size < 4) return 0;
  const int width = 1 + (data[0] | (data[1] << 8)), height = 1 + (data[2] | (data[3] << 8));
  return gea_fuzz::run([&] {
    const gea::TapGrid grid = gea::TapGrid::screen(width, height);
    const auto mode = (data[0] & 1) ? gea::OutOfScreen::clamp : gea::OutOfScreen::error;
    const gea::UiAction a = gea::parse_android_control_action(gea_fuzz::text(data + 4, size - 4), grid, mode);
    const gea::UiAction back = gea::action_from_android_control(gea::action_to_android_control(a, grid), grid);
    if (!(back == a)) std::abort();  // the JSON round trip must be exact
    const std::string json = gea::action_to_android_control(a, grid).dump();
    gea_fuzz::must("fuzz_android_control_json", [&] { return gea::parse_android_control_action(json, grid) == a; });
  });
}
