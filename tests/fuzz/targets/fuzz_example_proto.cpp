// The tf.train.Example / SequenceExample decoder (the records of RLDS and
// Android Control files) on arbitrary bytes.
#include <gea/data/example_proto.hpp>

#include "../fuzz.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  gea_fuzz::run([&] { (void)gea::parse_example(gea_fuzz::text(data, size), "fuzz"); });
  return gea_fuzz::run([&] { (void)gea::parse_sequence_example(gea_fuzz::text(data, size), "fuzz"); });
}
