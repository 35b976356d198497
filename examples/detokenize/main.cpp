// Load an action-tokenizer checkpoint and turn LLM token ids back into actions.
//
//   detokenize CHECKPOINT EMBODIMENT [ID ...]      ids as arguments
//   echo "30012 30400 30007 30111" | detokenize tokenizer.safetensors calvin
//
// Ids come Q per action (Q = the checkpoint's codebook count, 2 for GEA), level
// by level; whitespace or commas separate them. One action is printed per line.
#include <gea/tokenizer/io.hpp>
#include <gea/tokenizer/model.hpp>

#include "args.hpp"

#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <string>
#include <vector>

int main(int argc, char** argv) try {
  std::string checkpoint, embodiment;
  std::vector<std::string> id_args;
  gea_example::Args args("detokenize", "Turns LLM token ids back into actions with a tokenizer checkpoint.\n"
                                       "Ids are read from stdin when none are given as arguments.");
  args.positional("CHECKPOINT", checkpoint, "a tokenizer checkpoint (.safetensors)")
      .positional("EMBODIMENT", embodiment, "the embodiment whose actions the ids encode")
      .rest("ID", id_args, "token ids, Q per action, level by level");
  args.parse(argc, argv);
  const auto tok = gea::TokenizerModel::load(checkpoint);  // inference only: no gradients, no optimiser
  std::vector<std::int32_t> ids;
  auto parse = [&](const std::string& word) {
    char* end = nullptr;
    const long long v = std::strtoll(word.c_str(), &end, 10);
    if (word.empty() || *end != '\0' || v < INT32_MIN || v > INT32_MAX) args.bad("not a token id: '" + word + "'");
    ids.push_back(std::int32_t(v));
  };
  if (!id_args.empty()) {
    for (const auto& w : id_args) parse(w);
  } else {
    std::string word;
    char c;
    while (std::cin.get(c)) {
      if (c == ' ' || c == '\n' || c == '\t' || c == ',' || c == '\r') {
        if (!word.empty()) parse(word);
        word.clear();
      } else {
        word.push_back(c);
      }
    }
    if (!word.empty()) parse(word);
  }
  const gea::RowMatrix<float> actions = tok.decode(ids, embodiment);
  for (gea::Index i = 0; i < actions.rows(); ++i) {
    for (gea::Index j = 0; j < actions.cols(); ++j) std::printf(j ? " %.6f" : "%.6f", actions(i, j));
    std::printf("\n");
  }
  return 0;
} catch (const gea::error& e) {
  std::fprintf(stderr, "error: %s\n", e.what());
  return gea_example::exit_failure;
}
