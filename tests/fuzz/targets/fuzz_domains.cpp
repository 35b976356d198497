// A domain table (domains.json) from arbitrary text.
#include <gea/prompt/domains_json.hpp>

#include "../fuzz.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return gea_fuzz::run([&] { (void)gea::parse_domains(gea_fuzz::text(data, size), "fuzz.json"); });
}
