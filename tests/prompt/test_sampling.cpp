#include <catch2/catch.hpp>

#include <cmath>
#include <gea/prompt/sampling.hpp>
#include <limits>
#include <map>
#include <string>
#include <vector>

#include "gea_test.hpp"

using Catch::Contains;

namespace Catch {
template <>
struct StringMaker<gea::MixtureDraw> {
  static std::string convert(const gea::MixtureDraw& d) {
    return "{" + std::to_string(d.dataset) + ", {" + std::to_string(d.span.trajectory) + ", " +
           std::to_string(d.span.begin) + ", " + std::to_string(d.span.length) + "}}";
  }
};
}  // namespace Catch

namespace {

// GEA's mixture: every dataset weight 1 except OpenX x2, Procgen x2, VQA x3.
std::vector<gea::MixtureDataset> gea_mixture() {
  std::vector<gea::MixtureDataset> out;
  std::size_t n = 3;
  for (const char* name : {"meta_world", "calvin", "maniskill", "habitat_pick", "habitat_place",
                           "habitat_nav", "babyai", "langr", "procgen", "atari",
                           "android_control", "openx", "vqa"}) {
    out.push_back({name, gea::gea_mixture_weight(name), std::vector<std::size_t>(n, 4 + n)});
    ++n;
  }
  return out;
}

}  // namespace

TEST_CASE("GEA's dataset weights", "[sampling]") {
  CHECK(gea::gea_mixture_weight("openx") == 2.0);
  CHECK(gea::gea_mixture_weight("procgen") == 2.0);
  CHECK(gea::gea_mixture_weight("vqa") == 3.0);
  CHECK(gea::gea_mixture_weight("babyai") == 1.0);
  const gea::MixtureSampler m(gea_mixture(), 3);
  const std::vector<double> p = m.probabilities();
  REQUIRE(p.size() == 13);
  CHECK(p[0] == Approx(1.0 / 17));
  CHECK(p[8] == Approx(2.0 / 17));   // procgen
  CHECK(p[11] == Approx(2.0 / 17));  // openx
  CHECK(p[12] == Approx(3.0 / 17));  // vqa
}

TEST_CASE("Realised proportions match the weights over 10^6 draws", "[sampling]") {
  const gea::MixtureSampler m(gea_mixture(), 3);
  gea::Rng rng(2024);
  const std::size_t n = 1000000;
  const std::vector<double> got = m.realised_proportions(rng, n);
  const std::vector<double> want = m.probabilities();
  double chi2 = 0.0;
  for (std::size_t i = 0; i < want.size(); ++i) {
    INFO(m.name(i) << ": " << got[i] << " vs " << want[i]);
    const double sigma = std::sqrt(want[i] * (1 - want[i]) / double(n));
    CHECK(std::abs(got[i] - want[i]) < 5 * sigma);
    chi2 += double(n) * (got[i] - want[i]) * (got[i] - want[i]) / want[i];
  }
  // 12 degrees of freedom: P(chi2 > 36.1) = 3e-4.
  CHECK(chi2 < 36.1);
}

TEST_CASE("A weight far below the others still gets its share", "[sampling]") {
  const gea::MixtureSampler m({{"rare", 1e-3, {5}}, {"common", 1.0, {5}}}, 2);
  gea::Rng rng(5);
  const std::size_t n = 1000000;
  const double want = 1e-3 / 1.001;
  const double got = m.realised_proportions(rng, n)[0];
  CHECK(std::abs(got - want) < 5 * std::sqrt(want / double(n)));
}

TEST_CASE("The same seed gives the same draws", "[sampling]") {
  const gea::MixtureSampler m(gea_mixture(), 3);
  gea::Rng a(42), b(42), c(43);
  std::vector<gea::MixtureDraw> da, db, dc;
  for (int i = 0; i < 1000; ++i) {
    da.push_back(m.sample(a));
    db.push_back(m.sample(b));
    dc.push_back(m.sample(c));
  }
  CHECK(da == db);
  CHECK(da != dc);
  // Pinned so that a change of algorithm, or a platform drawing differently, shows.
  gea::Rng z(0);
  const std::vector<gea::MixtureDraw> first = {m.sample(z), m.sample(z), m.sample(z), m.sample(z)};
  const std::vector<gea::MixtureDraw> pinned = {
      {9, {8, 1, 3}}, {7, {7, 11, 3}}, {7, {5, 10, 3}}, {12, {1, 1, 3}}};
  CHECK(first == pinned);
}

TEST_CASE("SpanSampler: trajectories and starts are uniform", "[sampling]") {
  const gea::SpanSampler s({1, 3, 5, 10}, 3);
  gea::Rng rng(9);
  const int n = 400000;
  std::vector<int> per_traj(4, 0);
  std::map<std::size_t, std::vector<int>> starts;
  for (int i = 0; i < n; ++i) {
    const gea::StepSpan sp = s.sample(rng);
    REQUIRE(sp.trajectory < 4);
    ++per_traj[sp.trajectory];
    const std::size_t len = s.lengths()[sp.trajectory];
    if (len < 3) {
      // Shorter than the context: the whole trajectory.
      REQUIRE(sp.begin == 0);
      REQUIRE(sp.length == len);
      continue;
    }
    REQUIRE(sp.length == 3);
    REQUIRE(sp.begin + sp.length <= len);
    auto& c = starts[sp.trajectory];
    c.resize(len - 2, 0);
    ++c[sp.begin];
  }
  for (int k : per_traj) CHECK(std::abs(k - n / 4) < 5 * std::sqrt(n / 4.0));
  CHECK(starts[1].size() == 1);  // length 3 = context: one start
  for (std::size_t t : {std::size_t(2), std::size_t(3)}) {
    const auto& c = starts[t];
    const double each = double(n) / 4 / double(c.size());
    for (int k : c) CHECK(std::abs(k - each) < 5 * std::sqrt(each));
  }
  CHECK(starts[3].size() == 8);
}

TEST_CASE("Sampler errors", "[sampling][errors]") {
  using gea::value_error;
  GEA_REQUIRE_THROWS(gea::SpanSampler({3, 4}, 0), value_error, Contains("context length must be positive"));
  GEA_REQUIRE_THROWS(gea::SpanSampler({}, 3), value_error, Contains("no trajectories"));
  GEA_REQUIRE_THROWS(gea::SpanSampler({3, 0, 4}, 3), value_error, Contains("trajectory 1 has no steps"));

  GEA_REQUIRE_THROWS(gea::MixtureSampler({}, 3), value_error, Contains("gea::MixtureSampler: no datasets"));
  GEA_REQUIRE_THROWS(gea::MixtureSampler({{"a", 1.0, {3}}}, 0), value_error,
                     Contains("context length must be positive"));
  for (double w : {0.0, -1.0, std::numeric_limits<double>::quiet_NaN(),
                   std::numeric_limits<double>::infinity()}) {
    INFO(w);
    GEA_REQUIRE_THROWS(gea::MixtureSampler({{"a", 1.0, {3}}, {"b", w, {3}}}, 3), value_error,
                       Contains("dataset 1 ('b') has weight"));
  }
  GEA_REQUIRE_THROWS(gea::MixtureSampler({{"a", 1.0, {3}}, {"vqa", 3.0, {}}}, 3), value_error,
                     Contains("dataset 1 ('vqa') is empty"));
  GEA_REQUIRE_THROWS(gea::MixtureSampler({{"a", 1.0, {3, 0}}}, 3), value_error,
                     Contains("dataset 0 ('a'): gea::SpanSampler: trajectory 1 has no steps"));
  GEA_REQUIRE_THROWS(gea::MixtureSampler({{"a", 1e308, {3}}, {"b", 1e308, {3}}}, 3), value_error,
                     Contains("the weights sum to inf"));
  gea::Rng rng(1);
  GEA_REQUIRE_THROWS(gea::MixtureSampler({{"a", 1.0, {3}}}, 3).realised_proportions(rng, 0),
                     value_error, Contains("draws must be positive"));
}

TEST_CASE("MixtureSampler's accessors reject a dataset index it does not hold", "[sampling][errors]") {
  const gea::MixtureSampler m(gea_mixture(), 3);
  REQUIRE(m.name(12) == "vqa");
  REQUIRE(m.weight(12) == 3.0);
  REQUIRE(m.spans(0).context() == 3);
  GEA_REQUIRE_THROWS(m.name(13), gea::value_error, Catch::Contains("gea::MixtureSampler::name(): dataset 13 is outside [0, 13)"));
  REQUIRE_THROWS_AS(m.weight(99), gea::value_error);
  REQUIRE_THROWS_AS(m.spans(13), gea::value_error);
}

TEST_CASE("SpanSampler end_steps: every step is a span's last step with probability 1 / L", "[sampling]") {
  // Context 3; a trajectory shorter than the context (2), equal to it (3) and longer (7).
  const gea::SpanSampler s({2, 3, 7}, 3, gea::SpanDraw::end_steps);
  REQUIRE(s.draw() == gea::SpanDraw::end_steps);
  gea::Rng rng(21);
  const int n = 300000;
  std::vector<std::vector<int>> last(3);
  for (std::size_t t = 0; t < 3; ++t) last[t].assign(s.lengths()[t], 0);
  for (int i = 0; i < n; ++i) {
    const gea::StepSpan sp = s.sample(rng);
    const std::size_t len = s.lengths()[sp.trajectory];
    const std::size_t end = sp.begin + sp.length - 1;
    REQUIRE(end < len);
    // The window is clipped at the start only: as long as the context allows.
    REQUIRE(sp.length == std::min<std::size_t>(3, end + 1));
    ++last[sp.trajectory][end];
  }
  for (std::size_t t = 0; t < 3; ++t) {
    const double each = double(n) / 3 / double(last[t].size());
    for (int k : last[t]) CHECK(std::abs(k - each) < 5 * std::sqrt(each));
  }
  // Full windows never end before step c - 1, so steps 0 and 1 of the long
  // trajectory, and all but the last of the short ones, are never a last step.
  const gea::SpanSampler w({2, 3, 7}, 3);
  std::vector<int> w_last(7, 0);
  int short_ends = 0;
  for (int i = 0; i < 30000; ++i) {
    const gea::StepSpan sp = w.sample(rng);
    if (sp.trajectory == 2) ++w_last[sp.begin + sp.length - 1];
    if (sp.trajectory == 1 && sp.begin + sp.length - 1 < 2) ++short_ends;
  }
  CHECK(w_last[0] == 0);
  CHECK(w_last[1] == 0);
  CHECK(short_ends == 0);
  // The mixture passes the draw on to each dataset.
  const gea::MixtureSampler m({{"a", 1.0, {4}}, {"b", 1.0, {1}}}, 3, gea::SpanDraw::end_steps);
  REQUIRE(m.spans(0).draw() == gea::SpanDraw::end_steps);
  REQUIRE(gea::from_string<gea::SpanDraw>("end_steps") == gea::SpanDraw::end_steps);
  REQUIRE(std::string(gea::to_string(gea::SpanDraw::windows)) == "windows");
}

TEST_CASE("gea_mixture_weight: a family's name exactly or followed by '/'", "[sampling]") {
  CHECK(gea::gea_mixture_weight("vqa") == 3.0);
  CHECK(gea::gea_mixture_weight("vqa/textvqa") == 3.0);
  CHECK(gea::gea_mixture_weight("openx") == 2.0);
  CHECK(gea::gea_mixture_weight("openx/fractal") == 2.0);
  CHECK(gea::gea_mixture_weight("procgen/coinrun") == 2.0);
  CHECK(gea::gea_mixture_weight("vqa_like") == 1.0);
  CHECK(gea::gea_mixture_weight("vqav2") == 1.0);
  CHECK(gea::gea_mixture_weight("VQA") == 1.0);
  CHECK(gea::gea_mixture_weight("openxx") == 1.0);
  CHECK(gea::gea_mixture_weight("") == 1.0);
  CHECK(gea::gea_mixture_weight("babyai") == 1.0);
}
