// The model-output action grammar (click 12 31, scroll down, input_text "...")
// on arbitrary text; what parses must format and parse back to itself.
#include <gea/gui.hpp>

#include "../fuzz.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return gea_fuzz::run([&] {
    const gea::UiAction a = gea::parse_ui_action(gea_fuzz::text(data, size));
    if (!(gea::parse_ui_action(gea::format_ui_action(a)) == a)) std::abort();
  });
}
