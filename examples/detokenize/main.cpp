// Load an action-tokenizer checkpoint and turn LLM token ids back into actions.
//
//   detokenize CHECKPOINT EMBODIMENT [ID ...]      ids as arguments
//   echo "30012 30400 30007 30111" | detokenize tokenizer.safetensors calvin
//
// Ids come Q per action (Q = the checkpoint's codebook count, 2 for GEA), level
// by level; whitespace or commas separate them. One action is printed per line.
#include <gea/tokenizer.hpp>

#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <string>
#include <vector>

int main(int argc, char** argv) try {
  if (argc < 3) {
    std::fprintf(stderr, "usage: %s CHECKPOINT EMBODIMENT [ID ...]   (ids on stdin when none are given)\n", argv[0]);
    return 2;
  }
  auto tok = gea::ActionTokenizer::load(argv[1]);
  const std::string embodiment = argv[2];
  std::vector<std::int32_t> ids;
  auto parse = [&](const std::string& word) {
    char* end = nullptr;
    const long v = std::strtol(word.c_str(), &end, 10);
    if (word.empty() || *end != '\0' || v < INT32_MIN || v > INT32_MAX) {
      std::fprintf(stderr, "not a token id: '%s'\n", word.c_str());
      std::exit(2);
    }
    ids.push_back(std::int32_t(v));
  };
  if (argc > 3) {
    for (int i = 3; i < argc; ++i) parse(argv[i]);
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
  return 1;
}
