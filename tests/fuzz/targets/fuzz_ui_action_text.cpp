// The model-output action grammar (click 12 31, scroll down, input_text "...")
// on arbitrary text; what parses must format and parse back to itself, and
// write as Android Control JSON text (whose writer refuses text that is not
// UTF-8 with a gea::error) that reads back to itself.
#include <gea/gui.hpp>
#include <gea/gui/android_control_json.hpp>

#include "../fuzz.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return gea_fuzz::run([&] {
    const gea::UiAction a = gea::parse_ui_action(gea_fuzz::text(data, size));
    if (!(gea::parse_ui_action(gea::format_ui_action(a)) == a)) std::abort();
    const gea::TapGrid grid = gea::TapGrid::screen(1080, 2400);
    const std::string json = gea::action_to_android_control(a, grid).dump();
    gea_fuzz::must("fuzz_ui_action_text", [&] {
      const gea::UiAction back = gea::parse_android_control_action(json, grid);
      // A tap keeps its patch; text and the other fields are kept exactly.
      return back == a;
    });
  });
}
