// Prints a GEA domain's prompt for an instruction, the token layout of a short
// training sequence built on it, and the ids the next action may take.
//
//   format_prompt [--domains domains.json] [--chat raw|chatml] [--context c]
//                 <domain> <instruction...>
//
// Without --domains the table compiled into <gea/prompt/builtin_domains.hpp> is used.
// The text tokenizer is a toy (one id per whitespace-separated word); a real
// program passes its LLM's tokenizer instead.
#include <gea/prompt/builtin_domains.hpp>
#include <gea/prompt/domains_json.hpp>
#include <gea/prompt/prompt.hpp>
#include <gea/prompt/sequence.hpp>

#include "args.hpp"
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

namespace {

/// One id per distinct word, from 1000 up in order of first appearance.
class WhitespaceTokenizer {
 public:
  std::vector<std::int32_t> operator()(const std::string& text) const {
    std::istringstream in(text);
    std::vector<std::int32_t> ids;
    for (std::string word; in >> word;)
      ids.push_back(vocab_->emplace(word, std::int32_t(1000 + vocab_->size())).first->second);
    return ids;
  }

 private:
  std::shared_ptr<std::map<std::string, std::int32_t>> vocab_ =
      std::make_shared<std::map<std::string, std::int32_t>>();
};

/// "30000..30511" for runs of consecutive ids.
std::string ranges(const std::vector<std::int32_t>& ids) {
  std::string out;
  for (std::size_t i = 0; i < ids.size();) {
    std::size_t j = i;
    while (j + 1 < ids.size() && ids[j + 1] == ids[j] + 1) ++j;
    out += (out.empty() ? "" : ", ") + std::to_string(ids[i]);
    if (j > i) out += ".." + std::to_string(ids[j]);
    i = j + 1;
  }
  return out;
}

/// "[1003 1012]": a token sequence.
std::string sequence(const std::vector<std::int32_t>& ids) {
  std::string out = "[";
  for (std::size_t i = 0; i < ids.size(); ++i) out += (i ? " " : "") + std::to_string(ids[i]);
  return out + "]";
}

/// A made-up history of `c` steps in the domain's action format.
std::vector<gea::SequenceStep> history(const gea::Domain& d, const gea::TokenMap& map, std::size_t c) {
  std::vector<gea::SequenceStep> steps;
  for (std::size_t i = 0; i < c; ++i) {
    if (d.action_kind == gea::ActionKind::continuous) {
      std::vector<std::int32_t> ids;
      for (std::int32_t q = 0; q < map.levels; ++q)
        ids.push_back(map.id(q, std::int32_t((37 * i + 11 * std::size_t(q)) % std::size_t(map.codebook_size))));
      steps.push_back(gea::SequenceStep::tokens(ids));
      continue;
    }
    // Android Control's arguments: a tap is (column, row) on the 50 x 50 grid.
    static const std::map<std::string, std::string> arguments = {
        {"click", " 12 30"}, {"long_press", " 40 7"}, {"scroll", " down"},
        {"open_app", " Settings"}, {"input_text", " airplane mode"}};
    std::string action = d.action_words[i % d.action_words.size()];
    const auto arg = arguments.find(action);
    if (d.action_kind == gea::ActionKind::mixed && arg != arguments.end()) action += arg->second;
    steps.push_back(gea::SequenceStep::text(action));
  }
  return steps;
}

}  // namespace

int main(int argc, char** argv) {
  std::string domains_path, chat = "raw", domain_name;
  std::size_t context = 3;
  std::vector<std::string> words;
  gea_example::Args args("format_prompt", "Prints a domain's prompt for an instruction, the token layout of a short\n"
                                          "training sequence built on it, and the ids the next action may take.");
  args.option("--domains", domains_path, "a domain table (JSON); the built-in table without it")
      .option("--chat", chat, "raw or chatml")
      .option("--context", context, "steps in the training sequence", std::size_t(1))
      .positional("DOMAIN", domain_name, "a domain of the table, e.g. calvin")
      .rest("WORD", words, "the instruction (at least one word)");
  args.parse(argc, argv);
  if (words.empty()) args.bad("missing the instruction");
  std::vector<std::string> rest{domain_name};
  rest.insert(rest.end(), words.begin(), words.end());
  std::string instruction = rest[1];
  for (std::size_t i = 2; i < rest.size(); ++i) instruction += " " + rest[i];

  try {
    const gea::DomainTable table =
        domains_path.empty() ? gea::builtin_domains() : gea::load_domains(domains_path);
    const gea::Domain& domain = table.at(rest[0]);
    const gea::PromptFormatter formatter(gea::from_string<gea::ChatFormat>(chat));
    const std::string prompt = formatter.render(domain, instruction);
    std::cout << "== prompt (" << chat << ") ==\n" << prompt << "\n\n";

    gea::SequenceOptions options;  // GEA's: 196 tokens per image, ids from 30000
    const gea::SequenceBuilder builder(domain, WhitespaceTokenizer(), options);
    const std::vector<gea::SequenceStep> steps = history(domain, options.action_tokens, context);
    const gea::TrainingExample ex = builder.build(prompt, steps);

    std::cout << "== training sequence: " << steps.size() << " steps, " << ex.input_ids.size()
              << " tokens ==\n";
    std::printf("%-14s %5s %6s %7s  %s\n", "segment", "step", "begin", "length", "labelled");
    std::size_t labelled = 0;
    for (const gea::SequenceSegment& s : ex.segments) {
      const std::string step = s.step < 0 ? "-" : std::to_string(s.step);
      std::printf("%-14s %5s %6zu %7zu  %s\n", gea::to_string(s.kind), step.c_str(), s.begin,
                  s.length, s.labelled ? "yes" : "no");
      if (s.labelled) labelled += s.length;
    }
    std::cout << labelled << " of " << ex.input_ids.size() << " positions labelled\n\n";

    const gea::InferenceExample inf = builder.inference(prompt, steps);
    const gea::ActionConstraint& next = inf.next_action;
    std::cout << "== next action (" << inf.input_ids.size() << " tokens of context) ==\n";
    if (next.kind() == gea::ActionConstraint::Kind::per_position) {
      for (std::size_t p = 0; p < next.ids().size(); ++p)
        std::cout << "position " << p << ": " << ranges(next.ids()[p]) << " ("
                  << next.ids()[p].size() << " ids)\n";
    } else {
      const bool free_after = next.kind() == gea::ActionConstraint::Kind::starts_with;
      std::cout << "first id one of: " << ranges(next.first_ids()) << "\n"
                << (free_after ? "the action starts with one of:\n" : "the action is one of:\n");
      for (std::size_t k = 0; k < next.ids().size(); ++k)
        std::cout << "  " << domain.action_words[k] << " -> " << sequence(next.ids()[k]) << "\n";
      if (free_after) std::cout << "then free text (its arguments)\n";
    }
  } catch (const gea::error& e) {
    std::cerr << "error: " << e.what() << "\n";
    return gea_example::exit_failure;
  }
  return 0;
}
