// What a training example costs to assemble: the sequence builder on GEA's
// layout (196 tokens per image) and the mixture sampler on GEA's weights. The
// tokenizer is a stand-in that returns precomputed ids, so the figures are the
// builder's own cost, not a tokenizer's. gea only: neither has a peer.
//   sequence_build/gea/<steps>  one example from <steps> steps of context;
//   mixture_sample/gea/1        one draw of (dataset, example).
#include "bench_support.hpp"

#include <gea/prompt/builtin_domains.hpp>
#include <gea/prompt/prompt.hpp>
#include <gea/prompt/sampling.hpp>
#include <gea/prompt/sequence.hpp>

#include <string>
#include <vector>

namespace {

// Steps of context; GEA's SFT uses 3, its LangR RL 16.
void sequence_build(benchmark::State& state, std::int64_t steps_of_context) {
  const auto context = std::size_t(steps_of_context);
  const gea::Domain& calvin = gea::builtin_domains().at("calvin");
  const std::string prompt = gea::PromptFormatter().render(calvin, "open the drawer");
  const std::vector<std::int32_t> prompt_ids(60, 7);  // about the length of a GEA prompt
  const gea::SequenceBuilder builder(
      calvin, [&](const std::string&) { return prompt_ids; }, gea::SequenceOptions{});
  std::vector<gea::SequenceStep> steps;
  for (std::size_t i = 0; i < context; ++i) steps.push_back(gea::SequenceStep::tokens({30000 + std::int32_t(i), 30100}));
  std::size_t tokens = 0;
  for (auto _ : state) {
    gea::TrainingExample ex = builder.build(prompt, steps);
    tokens = ex.input_ids.size();
    benchmark::DoNotOptimize(ex.labels.data());
  }
  state.SetItemsProcessed(std::int64_t(state.iterations()));
  state.counters["tokens"] = double(tokens);
  state.counters["tokens/s"] =
      benchmark::Counter(double(tokens) * double(state.iterations()), benchmark::Counter::kIsRate);
}
void mixture_sample(benchmark::State& state, std::int64_t) {
  std::vector<gea::MixtureDataset> datasets;
  for (const char* name : {"meta_world", "calvin", "maniskill", "habitat_pick", "habitat_place",
                           "habitat_nav", "babyai", "langr", "procgen", "atari",
                           "android_control", "openx", "vqa"})
    datasets.push_back({name, gea::gea_mixture_weight(name), std::vector<std::size_t>(100000, 50)});
  const gea::MixtureSampler sampler(std::move(datasets), 3);
  gea::Rng rng(1);
  for (auto _ : state) benchmark::DoNotOptimize(sampler.sample(rng));
  state.SetItemsProcessed(std::int64_t(state.iterations()));
}
const bool registered = [] {
  gea_bench::add("sequence_build", "gea", {3, 16}, sequence_build, benchmark::kMicrosecond);
  gea_bench::add("mixture_sample", "gea", {1}, mixture_sample, benchmark::kNanosecond);
  return true;
}();

}  // namespace
