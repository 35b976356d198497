// gea/prompt/sequence.hpp: one GEA training sequence, token ids and labels: the
// prompt, then the last c observations interleaved with their actions, with
// only the action tokens trained; and the same sequence for inference, with the
// final action left to the model and the ids it may emit.
//
// docs/paper.md, "Training sequences": per-domain prompt + instruction, then the
// last c observations (c = 3 in SFT) interleaved with actions; prompt,
// instruction and image tokens are masked from the loss (label -100, Hugging
// Face's convention); each image is 196 visual tokens. Continuous actions are
// the Q ids per step of the action tokenizer (gea::TokenMap gives their range).
// The text tokenizer is the caller's: gea does not ship an LLM tokenizer.
#pragma once

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "gea/detail/enum_names.hpp"
#include "gea/error.hpp"
#include "gea/prompt/prompt.hpp"
#include "gea/prompt/sampling.hpp"
#include "gea/tokenizer/tokens.hpp"

namespace gea {

/// The label of a position the loss ignores (PyTorch's and Hugging Face's
/// ignore_index).
inline constexpr std::int32_t ignore_label = -100;

/// LLaVA's image placeholder (IMAGE_TOKEN_INDEX): an id no tokenizer emits,
/// replaced by visual embeddings at run time.
inline constexpr std::int32_t llava_image_token = -200;

/// Text -> token ids: any callable, e.g. a wrapper around a Hugging Face or
/// SentencePiece tokenizer. It must add no special tokens of its own.
using TextTokenizer = std::function<std::vector<std::int32_t>(const std::string&)>;

/// How an image appears in input_ids: `tokens_per_image` placeholders (one
/// per visual token, the runtime overwrites their embeddings), or a single
/// placeholder the runtime expands, as LLaVA does.
enum class ImageTokens { repeated, single };

template <>
struct enum_names<ImageTokens> {
  static constexpr const char* type = "gea::ImageTokens";
  static constexpr detail::EnumName<ImageTokens> table[] = {
      {ImageTokens::repeated, "repeated"}, {ImageTokens::single, "single"}
  };
};

/// Which actions are trained: every step of the span (GEA's description) or
/// the last step only.
enum class LossOn { all_steps, last_step };

template <>
struct enum_names<LossOn> {
  static constexpr const char* type = "gea::LossOn";
  static constexpr detail::EnumName<LossOn> table[] = {
      {LossOn::all_steps, "all_steps"}, {LossOn::last_step, "last_step"}
  };
};

/// The span draw that trains every step under a loss rule: full windows when
/// every step of a span is trained, end steps (the window clipped at the
/// trajectory's start) when only the last one is, since full windows would
/// never make the first c - 1 steps of a trajectory a target. Pass it to
/// SpanSampler / MixtureSampler.
inline SpanDraw span_draw_for(LossOn loss) {
  return loss == LossOn::last_step ? SpanDraw::end_steps : SpanDraw::windows;
}

/// What to do when a text token id falls in the action-token range.
enum class TextIdCheck { error, allow };

template <>
struct enum_names<TextIdCheck> {
  static constexpr const char* type = "gea::TextIdCheck";
  static constexpr detail::EnumName<TextIdCheck> table[] = {
      {TextIdCheck::error, "error"}, {TextIdCheck::allow, "allow"}
  };
};

struct SequenceOptions {
  TokenMap action_tokens;  ///< the id range of continuous actions
  std::int32_t image_token_id = llava_image_token;
  ImageTokens image_tokens = ImageTokens::repeated;
  std::int32_t tokens_per_image = 196;
  /// An id appended after every action and trained with it, e.g. the LLM's
  /// end-of-turn id, so that the model says when an action is complete.
  std::optional<std::int32_t> end_of_action_id;
  LossOn loss = LossOn::all_steps;
  /// GEA repurposes LLM ids 30000..30511 for actions; a prompt whose text
  /// tokenizes into that range would read as an action. `allow` keeps such ids
  /// (e.g. a Qwen2 vocabulary, where they are ordinary text, after checking the
  /// prompts), `error` throws.
  TextIdCheck text_ids = TextIdCheck::error;
  /// Prepended to a text action before tokenizing, e.g. " " for BPE
  /// vocabularies whose words carry their leading space.
  std::string text_action_prefix;

  void validate() const {
    static constexpr const char* where = "gea::SequenceOptions::validate()";
    action_tokens.validate(where);
    const TokenMap& map = action_tokens;
    if (tokens_per_image <= 0)
      detail::fail<value_error>(where, ": tokens_per_image must be positive, got ", tokens_per_image);
    detail::require_named(image_tokens, where, "image_tokens");
    detail::require_named(loss, where, "loss");
    detail::require_named(text_ids, where, "text_ids");
    // Negative: LLaVA's placeholder, which the model swaps for the image's features.
    if (map.contains(image_token_id))
      detail::fail<value_error>(where, ": image_token_id must be outside the action-token range [", map.first_id(),
                                ", ", map.end_id(), "), got ", image_token_id);
    if (end_of_action_id) {
      const std::int32_t eoa = *end_of_action_id;
      if (map.contains(eoa) || eoa < 0 || eoa == image_token_id)
        detail::fail<value_error>(where, ": end_of_action_id must be a non-negative id outside the action-token "
                                  "range [", map.first_id(), ", ", map.end_id(), ") and differ from image_token_id ",
                                  image_token_id, ", got ", eoa);
    }
  }
};

/// One step of a trajectory: an observation (one image) and the action taken.
/// Continuous domains give the action as its ids (Q per step, from the action
/// tokenizer); discrete and mixed domains as text: an action word, or Android
/// Control's action type and arguments ("click 12 30"). A step with no action
/// is an observation only, e.g. the current one at inference.
struct SequenceStep {
  std::vector<std::int32_t> action_ids;
  std::string action_text;

  static SequenceStep tokens(std::vector<std::int32_t> ids) { return {std::move(ids), {}}; }
  static SequenceStep text(std::string action) { return {{}, std::move(action)}; }
  static SequenceStep observation() { return {}; }
  bool has_action() const { return !action_ids.empty() || !action_text.empty(); }
};

enum class SegmentKind { prompt, image, action, end_of_action };

template <>
struct enum_names<SegmentKind> {
  static constexpr const char* type = "gea::SegmentKind";
  static constexpr detail::EnumName<SegmentKind> table[] = {
      {SegmentKind::prompt, "prompt"}, {SegmentKind::image, "image"}, {SegmentKind::action, "action"},
      {SegmentKind::end_of_action, "end_of_action"}
  };
};

/// A run of positions [begin, begin + length) of one kind; `step` is the
/// step's index in the span, -1 for the prompt.
struct SequenceSegment {
  SegmentKind kind;
  std::int32_t step;
  std::size_t begin;
  std::size_t length;
  bool labelled;
};

/// Where step `step`'s image sits in input_ids, for splicing in its visual
/// embeddings.
struct ImageSlot {
  std::int32_t step;
  std::size_t begin;
  std::size_t length;
};

struct SequenceLayout {
  std::vector<std::int32_t> input_ids;
  std::vector<ImageSlot> images;
  std::vector<SequenceSegment> segments;
};

/// labels[i] is input_ids[i] where trained and ignore_label elsewhere, aligned
/// with input_ids (the model shifts them, as Hugging Face's causal LMs do);
/// loss_mask[i] is 1 where trained.
struct TrainingExample : SequenceLayout {
  std::vector<std::int32_t> labels;
  std::vector<std::uint8_t> loss_mask;
};

/// What a constrained decoder may emit next.
struct NextTokens {
  bool any = false;               ///< free text: no constraint from here on
  std::vector<std::int32_t> ids;  ///< when !any: allowed ids, sorted; empty: the action is over
  bool may_stop = false;          ///< what came so far is already a whole action
};

/// The token sequences an action may take, for constrained decoding:
/// per_position (continuous: a set of ids at each of the Q positions, then the
/// end-of-action id if any), one_of (discrete: the tokenized action words) or
/// starts_with (mixed: one of the tokenized action types, then free text).
class ActionConstraint {
 public:
  enum class Kind { per_position, one_of, starts_with };

  ActionConstraint() = default;
  ActionConstraint(Kind kind, std::vector<std::vector<std::int32_t>> ids)
      : kind_(kind), ids_(std::move(ids)) {
    if (kind_ == Kind::per_position)
      for (auto& set : ids_) {
        std::sort(set.begin(), set.end());
        set.erase(std::unique(set.begin(), set.end()), set.end());
      }
  }

  Kind kind() const { return kind_; }
  /// per_position: the set at each position; otherwise the candidate sequences.
  const std::vector<std::vector<std::int32_t>>& ids() const { return ids_; }

  /// The ids allowed after `generated` (the action's ids so far). Ids that no
  /// allowed action starts with are a value_error.
  NextTokens next(const std::vector<std::int32_t>& generated) const {
    static constexpr const char* where = "gea::ActionConstraint::next()";
    const std::size_t g = generated.size();
    NextTokens out;
    if (kind_ == Kind::per_position) {
      if (g > ids_.size())
        detail::fail<value_error>(where, ": ", g, " ids generated, the action has only ",
                                  ids_.size());
      for (std::size_t p = 0; p < g; ++p)
        if (!std::binary_search(ids_[p].begin(), ids_[p].end(), generated[p]))
          detail::fail<value_error>(where, ": id ", generated[p], " is not allowed at position ", p);
      if (g < ids_.size()) out.ids = ids_[g];
      out.may_stop = g == ids_.size();
      return out;
    }
    bool started = false;
    for (const auto& seq : ids_) {
      const std::size_t common = std::min(g, seq.size());
      if (!std::equal(seq.begin(), seq.begin() + std::ptrdiff_t(common), generated.begin()))
        continue;
      if (seq.size() > g) {
        out.ids.push_back(seq[g]);
        started = true;
      } else if (seq.size() == g || kind_ == Kind::starts_with) {
        out.may_stop = true;
        out.any = out.any || kind_ == Kind::starts_with;
        started = true;
      }
    }
    if (!started)
      detail::fail<value_error>(where, ": the ", g, " ids generated start no allowed action");
    if (out.any) out.ids.clear();
    std::sort(out.ids.begin(), out.ids.end());
    out.ids.erase(std::unique(out.ids.begin(), out.ids.end()), out.ids.end());
    return out;
  }

  /// The ids an action may start with.
  std::vector<std::int32_t> first_ids() const { return next({}).ids; }

 private:
  Kind kind_ = Kind::one_of;
  std::vector<std::vector<std::int32_t>> ids_;
};

/// The prompt and history for predicting the next action, and the ids that
/// action may take.
struct InferenceExample : SequenceLayout {
  ActionConstraint next_action;
};

/// Builds sequences for one domain with one text tokenizer.
class SequenceBuilder {
 public:
  SequenceBuilder(Domain domain, TextTokenizer tokenizer, SequenceOptions options = {})
      : domain_(std::move(domain)),
        tokenize_(std::move(tokenizer)),
        opt_(detail::validated(std::move(options))) {
    static constexpr const char* where = "gea::SequenceBuilder";
    domain_.validate(where);
    if (!tokenize_) detail::fail<value_error>(where, ": the tokenizer is empty");
    const TokenMap& map = opt_.action_tokens;

    std::vector<std::vector<std::int32_t>> allowed;
    if (domain_.action_kind == ActionKind::continuous) {
      for (std::int32_t q = 0; q < map.levels; ++q) allowed.push_back(map.allowed_ids(q));
      if (opt_.end_of_action_id) allowed.push_back({*opt_.end_of_action_id});
      next_ = ActionConstraint(ActionConstraint::Kind::per_position, std::move(allowed));
      return;
    }
    // Each action word (or action type) is tokenized once, so that training
    // sequences and the decoding constraint use the very same ids.
    for (const std::string& w : domain_.action_words) {
      std::vector<std::int32_t> ids = tokenize_(opt_.text_action_prefix + w);
      check_text(ids, where, "action word '" + w + "'");
      if (ids.empty()) detail::fail<value_error>(where, ": action word '", w, "' tokenizes to no ids");
      for (std::size_t k = 0; k < word_ids_.size(); ++k)
        if (word_ids_[k] == ids)
          detail::fail<value_error>(where, ": action words '", domain_.action_words[k], "' and '",
                                    w, "' tokenize to the same ids");
      word_ids_.push_back(ids);
      if (domain_.action_kind == ActionKind::discrete && opt_.end_of_action_id)
        ids.push_back(*opt_.end_of_action_id);
      allowed.push_back(std::move(ids));
    }
    next_ = ActionConstraint(domain_.action_kind == ActionKind::discrete
                                 ? ActionConstraint::Kind::one_of
                                 : ActionConstraint::Kind::starts_with,
                             std::move(allowed));
  }

  const Domain& domain() const { return domain_; }
  const SequenceOptions& options() const { return opt_; }
  /// The ids the next action may take (the same for every step of a domain).
  const ActionConstraint& next_action() const { return next_; }

  /// The training example of `prompt` (rendered text) and `count` steps, each
  /// with its action: [prompt] then per step [image][action][end of action].
  TrainingExample build(const std::string& prompt, const SequenceStep* steps, std::size_t count) const {
    TrainingExample ex;
    static_cast<SequenceLayout&>(ex) = layout("gea::SequenceBuilder::build()", prompt, steps, count, true);
    ex.labels.assign(ex.input_ids.size(), ignore_label);
    ex.loss_mask.assign(ex.input_ids.size(), 0);
    for (const SequenceSegment& s : ex.segments) {
      if (!s.labelled) continue;
      for (std::size_t i = s.begin; i < s.begin + s.length; ++i) {
        ex.labels[i] = ex.input_ids[i];
        ex.loss_mask[i] = 1;
      }
    }
    return ex;
  }
  TrainingExample build(const std::string& prompt, const std::vector<SequenceStep>& steps) const {
    return build(prompt, steps.data(), steps.size());
  }

  /// The same layout for predicting the last step's action: every step but the
  /// last with its action, the last step's observation alone (its action, if
  /// given, is left out). input_ids are the training example's up to the last
  /// action.
  InferenceExample inference(const std::string& prompt, const SequenceStep* steps, std::size_t count) const {
    InferenceExample ex;
    static_cast<SequenceLayout&>(ex) =
        layout("gea::SequenceBuilder::inference()", prompt, steps, count, false);
    ex.next_action = next_;
    return ex;
  }
  InferenceExample inference(const std::string& prompt, const std::vector<SequenceStep>& steps) const {
    return inference(prompt, steps.data(), steps.size());
  }

 private:
  void check_text(const std::vector<std::int32_t>& ids, const char* where,
                  const std::string& what) const {
    const TokenMap& map = opt_.action_tokens;
    for (std::size_t i = 0; i < ids.size(); ++i) {
      if (ids[i] < 0)
        detail::fail<value_error>(where, ": the tokenizer gave the negative id ", ids[i],
                                  " at position ", i, " of ", what);
      if (opt_.text_ids == TextIdCheck::error && map.contains(ids[i]))
        detail::fail<value_error>(where, ": text token ", ids[i], " at position ", i, " of ", what,
                                  " is inside the action-token range [", map.first_id(), ", ",
                                  map.end_id(), ") (set text_ids = TextIdCheck::allow to keep it)");
    }
  }

  std::vector<std::int32_t> action_ids(const char* where, const SequenceStep& s, std::size_t step) const {
    const std::string at = " at step " + std::to_string(step);
    if (!s.action_ids.empty() && !s.action_text.empty())
      detail::fail<value_error>(where, ": the step", at, " has both action ids and action text");
    if (!s.has_action()) detail::fail<value_error>(where, ": the step", at, " has no action");
    if (domain_.action_kind == ActionKind::continuous) {
      if (s.action_ids.empty())
        detail::fail<value_error>(where, ": domain '", domain_.name,
                                  "' has continuous actions, the step", at, " gives text");
      const TokenMap& map = opt_.action_tokens;
      if (s.action_ids.size() != std::size_t(map.levels))
        detail::fail<value_error>(where, ": the action", at, " has ", s.action_ids.size(),
                                  " ids, expected ", map.levels, " (one per level)");
      for (std::int32_t q = 0; q < map.levels; ++q) {
        const std::int32_t id = s.action_ids[std::size_t(q)], lo = map.id(q, 0),
                           hi = map.id(q, map.codebook_size);
        if (id < lo || id >= hi)
          detail::fail<value_error>(where, ": action id ", id, at, ", level ", q,
                                    " is outside [", lo, ", ", hi, ")");
      }
      return s.action_ids;
    }
    if (s.action_text.empty())
      detail::fail<value_error>(where, ": domain '", domain_.name, "' has ",
                                to_string(domain_.action_kind), " actions, the step", at,
                                " gives ids");
    if (domain_.action_kind == ActionKind::discrete) {
      const std::ptrdiff_t k = domain_.action_index(s.action_text);
      if (k < 0)
        detail::fail<value_error>(where, ": action '", s.action_text, "'", at,
                                  " is not one of the ", domain_.action_words.size(),
                                  " action words of '", domain_.name, "'");
      return word_ids_[std::size_t(k)];
    }
    const std::string type = s.action_text.substr(0, s.action_text.find_first_of(" \t\n"));
    const std::ptrdiff_t k = domain_.action_index(type);
    if (k < 0)
      detail::fail<value_error>(where, ": action '", s.action_text, "'", at,
                                " does not start with an action type of '", domain_.name, "'");
    std::vector<std::int32_t> ids = tokenize_(opt_.text_action_prefix + s.action_text);
    check_text(ids, where, "the action" + at);
    const auto& head = word_ids_[std::size_t(k)];
    if (ids.size() < head.size() || !std::equal(head.begin(), head.end(), ids.begin()))
      detail::fail<value_error>(where, ": the ids of action '", s.action_text, "'", at,
                                " do not start with the ids of its type '", type,
                                "', so constrained decoding could not produce it");
    return ids;
  }

  SequenceLayout layout(const char* where, const std::string& prompt, const SequenceStep* steps,
                  std::size_t count, bool training) const {
    if (count == 0 || steps == nullptr)
      detail::fail<value_error>(where, ": needs at least one step, got none");
    SequenceLayout seq;
    auto& ids = seq.input_ids;
    const auto add = [&](SegmentKind kind, std::int32_t step, const std::vector<std::int32_t>& run,
                         bool labelled) {
      seq.segments.push_back({kind, step, ids.size(), run.size(), labelled});
      ids.insert(ids.end(), run.begin(), run.end());
    };
    std::vector<std::int32_t> prompt_ids = tokenize_(prompt);
    check_text(prompt_ids, where, "the prompt");
    if (!prompt_ids.empty()) add(SegmentKind::prompt, -1, prompt_ids, false);

    const std::vector<std::int32_t> image(
        opt_.image_tokens == ImageTokens::repeated ? std::size_t(opt_.tokens_per_image) : 1,
        opt_.image_token_id);
    for (std::size_t i = 0; i < count; ++i) {
      const auto step = static_cast<std::int32_t>(i);
      seq.images.push_back({step, ids.size(), image.size()});
      add(SegmentKind::image, step, image, false);
      const bool last = i + 1 == count;
      if (last && !training) break;
      const bool labelled = opt_.loss == LossOn::all_steps || last;
      add(SegmentKind::action, step, action_ids(where, steps[i], i), labelled);
      if (opt_.end_of_action_id) add(SegmentKind::end_of_action, step, {*opt_.end_of_action_id}, labelled);
    }
    return seq;
  }

  Domain domain_;
  TextTokenizer tokenize_;
  SequenceOptions opt_;
  std::vector<std::vector<std::int32_t>> word_ids_;  // per action word (type, for mixed)
  ActionConstraint next_;
};

}  // namespace gea
