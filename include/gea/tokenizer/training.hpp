// gea/tokenizer/training.hpp: ActionTokenizerT, the action tokenizer with
// its training: reconstruction MSE + commitment loss (weight 1.0), AdamW with
// cosine decay to 0 after a linear warmup over the first 10% of updates
// (docs/paper.md, "Action tokenizer"), EMA or gradient codebooks, k-means init.
//
// ActionTokenizerT derives from TokenizerModelT (gea/tokenizer/model.hpp), so
// every inference call is the model's; it adds the gradient buffers, the
// optimiser and EMA state, and the training calls. No JSON here.
//
// Randomness: the tokenizer owns one Rng, seeded by its constructor, for
// every draw training makes (random or k-means codebook init, dead-code
// restarts); save_checkpoint() saves its state with the step, the AdamW
// moments and the EMA state, so that a loaded checkpoint continues exactly.
//
// set_communicator() makes training data-parallel (gea/distributed/communicator.hpp): each
// rank trains on its own shard of every batch, the gradients are averaged
// before AdamW, the EMA codebook statistics are summed so the codebooks stay
// identical, and k-means and dead-code restarts are rank 0's and broadcast.
// Collectives follow gea's one rule (docs/conventions.md): the training calls
// of an attached tokenizer (set_communicator(), init_codebooks(),
// train_step()) are collective; every other call is local to this rank's
// data, and the figures over every rank's data come from the forms that take
// the Communicator& first: validation_mse(comm, shard), evaluate(comm, shard).
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <exception>
#include <limits>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "gea/detail/flat.hpp"
#include "gea/distributed/communicator.hpp"
#include "gea/error.hpp"
#include "gea/limits.hpp"
#include "gea/matrix.hpp"
#include "gea/nn/mlp.hpp"
#include "gea/nn/optim.hpp"
#include "gea/random.hpp"
#include "gea/rvq/quantizer.hpp"
#include "gea/tokenizer/model.hpp"

namespace gea {

/// How train_step() optimises. The paper gives AdamW, cosine decay to 0 with
/// warmup over the first 10% of updates, 15k updates; not the peak rate.
struct TokenizerTrainOptions {
  double peak_lr = 1e-3;
  std::int64_t total_steps = 15000;
  double warmup_fraction = 0.1;
  AdamWOptions adamw{};  ///< lr is taken from the schedule
  bool decay_biases = false;
  double max_grad_norm = 0.0;  ///< global L2 clip over all trained parameters; 0 = off
  /// A step that would go wrong (see train_step()) leaves every parameter,
  /// the optimiser and the EMA state as they were, and then: false (the
  /// default) throws a value_error, so that a broken batch or learning rate
  /// cannot go unnoticed; true returns TrainStats with skipped set, for a
  /// caller that counts skipped steps and goes on.
  bool skip_bad_steps = false;
  /// A step that would leave a weight, bias or code larger in magnitude is refused.
  double max_value = max_tokenizer_value;

  /// Throws value_error `gea::TokenizerTrainOptions::validate(): <field> must be <rule>, got <value>`.
  void validate() const {
    static constexpr const char* where = "gea::TokenizerTrainOptions::validate()";
    const auto bad = [&](const char* name, double v, const char* rule) {
      detail::fail<value_error>(where, ": ", name, " must be ", rule, ", got ", v);
    };
    if (!(peak_lr >= 0) || !std::isfinite(peak_lr)) bad("peak_lr", peak_lr, "finite and >= 0");
    if (total_steps < 1) bad("total_steps", double(total_steps), ">= 1");
    if (!(warmup_fraction >= 0 && warmup_fraction <= 1)) bad("warmup_fraction", warmup_fraction, "in [0, 1]");
    // Finite: a checkpoint stores them as JSON, which holds no infinity (0 is "no clip").
    if (!(max_grad_norm >= 0) || !std::isfinite(max_grad_norm))
      bad("max_grad_norm", max_grad_norm, "finite and >= 0 (0: no clipping)");
    if (!(max_value > 0) || !std::isfinite(max_value)) bad("max_value", max_value, "finite and > 0");
    AdamWOptions a = adamw;
    a.lr = peak_lr;
    a.validate();
  }
};

/// A training or validation batch: actions of one or more embodiments.
template <class Scalar>
class ActionBatchT {
 public:
  /// Adds raw (unnormalised) actions, N x the embodiment's dim.
  void add(std::string embodiment, const Eigen::Ref<const RowMatrix<Scalar>>& actions) {
    parts_.push_back({std::move(embodiment), RowMatrix<Scalar>(actions)});
  }
  struct Part {
    std::string embodiment;
    RowMatrix<Scalar> actions;
  };
  const std::vector<Part>& parts() const { return parts_; }
  Index rows() const {
    Index n = 0;
    for (const auto& p : parts_) n += p.actions.rows();
    return n;
  }
  void clear() { parts_.clear(); }

 private:
  std::vector<Part> parts_;
};

using ActionBatch = ActionBatchT<float>;
using ActionBatchD = ActionBatchT<double>;

/// Where one train_step()'s wall-clock time went, in seconds: a few clock
/// reads per step, so always measured (gea's choice of parts).
struct TokenizerTrainTimes {
  double forward = 0;    ///< zeroing the gradients, encoder and decoder forward, the loss
  double rvq = 0;        ///< the quantiser: search, straight-through, commitment gradient, EMA update
  double backward = 0;   ///< decoder and encoder backward
  double optimiser = 0;  ///< gradient norm (and clip), the update's bound check, AdamW
  double total = 0;      ///< the whole call, the parts and the rest (batch assembly, rollback point)
};

/// What one train_step() did.
struct TokenizerTrainStats {
  std::int64_t step = 0;
  double lr = 0;
  double loss = 0;  ///< reconstruction + commitment (+ codebook loss in gradient mode)
  double reconstruction_mse = 0;
  double commitment_loss = 0;
  double codebook_loss = 0;
  double grad_norm = 0;  ///< before clipping
  std::vector<RvqLevelStats> levels;  ///< this rank's shard when data-parallel
  Index distinct_tuples = 0;          ///< this rank's shard when data-parallel
  Index restarted_codes = 0;
  bool skipped = false;     ///< the step was refused (TrainOptions::skip_bad_steps) and changed nothing
  std::string skip_reason;  ///< why, when skipped
  TokenizerTrainTimes times;  ///< this rank's, collectives included
};

/// GEA's action tokenizer with training: a TokenizerModelT plus what training needs.
/// Statistics of a batch without training: what train_step() reports before its update.
struct EvalStats {
  double reconstruction_mse = 0;  ///< over all rows, normalised units (each row over its own dims unless mse_includes_padding)
  double commitment_loss = 0;     ///< beta * sum_q mean((e_q - r_q)^2)
  std::map<std::string, double> mse_per_embodiment;  ///< as validation_mse()
};

template <class Scalar>
class ActionTokenizerT : public TokenizerModelT<Scalar>, public detail::TokenizerLoaders<ActionTokenizerT<Scalar>> {
  using Base = TokenizerModelT<Scalar>;

 public:
  using Matrix = RowMatrix<Scalar>;

  /// Weights drawn from `seed` as TokenizerModel draws them; training's own
  /// draws come from an Rng seeded by `seed` too.
  explicit ActionTokenizerT(TokenizerConfig config, std::uint64_t seed = 0)
      : Base(std::move(config), seed), rng_(seed) {
    set_train_options(TokenizerTrainOptions{});
  }

  // load(path), load(path, config), load(file), load(file, config) (needs
  // gea/tokenizer/io.hpp): reads a checkpoint to train on (or for inference;
  // TokenizerModel::load holds less memory). A field missing from gea.config
  // takes GEA's default and `report` lists it.
  //
  // A training checkpoint (save_checkpoint(), format
  // gea.action_tokenizer.train.v1) resumes exactly: the train options, the
  // step and schedule position, the AdamW moments and step counts, the EMA
  // state and the random state are the saved ones, so that training N steps,
  // saving, loading and training M more gives the weights of N + M steps.
  //
  // A weights file (save(), a PyTorch state_dict) starts a new run from those
  // weights: step 0, the schedule from its start, fresh AdamW moments, the
  // default TokenizerTrainOptions (set_train_options() changes them) and the
  // Rng of seed 0. A file without EMA tensors gets a fresh EMA state: counts
  // 1 and sums equal to the codes, so that the first EMA update moves every
  // code only by its share of the batch (with counts 0, every code unused by
  // that batch would be set to zero).
  using detail::TokenizerLoaders<ActionTokenizerT>::load;
  static constexpr const char* load_entry = "gea::ActionTokenizer::load()";

  /// Writes what resuming training needs (format gea.action_tokenizer.train.v1):
  /// save()'s tensors and EMA state, the AdamW moments of the encoder, the
  /// decoder (and the codebooks in gradient mode), and in the metadata key
  /// gea.train the step, the train options, the AdamW step counts and the
  /// Rng state. TokenizerModel::load() reads it for inference.
  template <class Io = detail::TokenizerIo>
  void save_checkpoint(const std::string& path) const {
    detail::require_tokenizer_io<Io>();
    if constexpr (detail::is_complete<Io>::value) Io::save_checkpoint(*this, path);
  }

  // ---- training -------------------------------------------------------------

  /// Sets the optimiser and schedule, and resets the optimiser state and the
  /// step count (a new run from the current weights).
  void set_train_options(TokenizerTrainOptions options) {
    options.validate();
    options.adamw.lr = options.peak_lr;
    train_ = options;
    schedule_ = CosineWarmupSchedule{options.peak_lr,
                                     std::int64_t(std::floor(options.warmup_fraction * double(options.total_steps))),
                                     options.total_steps};
    optimizers_ready_ = false;  // built at the first train_step(), so inference pays no optimiser memory
    step_ = 0;
  }
  const TokenizerTrainOptions& train_options() const { return train_; }
  const CosineWarmupSchedule& schedule() const { return schedule_; }
  std::int64_t steps_done() const { return step_; }

  /// Trains data-parallel over `comm`'s ranks from now on (nullptr: one
  /// process, the default; so does a communicator of size 1, with the same
  /// numbers). Collective: every rank calls it before training, and then
  /// train_step() and init_codebooks() together, each with its own shard of
  /// the data; a batch of b rows on each of p ranks trains as one process
  /// would on the p b rows (gradients weighted by each rank's rows).
  ///
  /// First every rank's config, train options, step and each embodiment's
  /// normaliser are compared with rank 0's (digests, one all-reduce): if any
  /// differ, every rank throws a value_error naming what differs and on which
  /// ranks (a rank that fitted its own normaliser statistics would train
  /// another model), and the tokenizer stays as it was. Then rank 0's
  /// parameters, codebooks and EMA state are broadcast. Every
  /// `check_interval` updates (0 never) check_replicas() compares the ranks'
  /// parameters and stops all of them if they drifted apart. A rank whose
  /// step fails (bad batch, non-finite loss) throws its error and the others
  /// a value_error at the same step. `comm` must outlive training.
  void set_communicator(Communicator* comm, std::int64_t check_interval = 100) {
    static constexpr const char* where = "gea::ActionTokenizer::set_communicator()";
    if (comm == nullptr || comm->size() == 1) {
      replica_check_ = ReplicaCheck(check_interval);
      comm_ = comm;
      return;
    }
    ReplicaCheck check(0);
    const std::exception_ptr failure = capture_error([&] { check = ReplicaCheck(check_interval); });
    agree_across_ranks(*comm, nullptr, 0, failure, where, {}, "tokenizer.set_communicator");
    require_same_setup(*comm, where);
    replica_check_ = check;
    comm_ = comm;
    broadcast_buffers<Scalar>(*comm_, {&encoder_.parameters(), &decoder_.parameters()}, 0, "tokenizer.parameters");
    broadcast_codebooks();
    this->weights_changed();
  }
  Communicator* communicator() const { return comm_; }

  /// k-means initialisation of the codebooks on the encoder outputs of `batch`
  /// (at least K actions). train_step() calls it on its own batch when the
  /// codebooks are not initialised and the batch is large enough.
  /// Data-parallel: rank 0's batch initialises, and the others receive the codebooks.
  void init_codebooks(const ActionBatchT<Scalar>& batch) {
    static constexpr const char* where = "gea::ActionTokenizer::init_codebooks()";
    if (!distributed()) {
      init_codebooks_here(batch);
      return;
    }
    std::exception_ptr failure;
    if (comm_->is_root()) failure = on_this_rank([&] { init_codebooks_here(batch); });
    agree_across_ranks(*comm_, nullptr, 0, failure, where, " to initialise the codebooks", "tokenizer.init_codebooks");
    broadcast_codebooks();
  }

  /// One update: forward, reconstruction + commitment loss, backward, AdamW on
  /// the MLPs (and the codebooks in gradient mode) at the scheduled rate, then
  /// the EMA codebook update with this step's assignments.
  ///
  /// A step is refused, changing no parameter, optimiser, EMA or random state
  /// (nor the codebooks a first step initialises), when its loss or gradient
  /// norm is not finite, or when its update would leave a weight, bias or code
  /// non-finite or larger in magnitude than TokenizerTrainOptions::max_value,
  /// or an EMA count or sum non-finite. Then it throws a value_error, or with
  /// TrainOptions::skip_bad_steps returns stats with skipped set; steps_done()
  /// does not advance.
  TokenizerTrainStats train_step(const ActionBatchT<Scalar>& batch) {
    static constexpr const char* where = "gea::ActionTokenizer::train_step()";
    const Clock::time_point start = Clock::now();
    // Shape errors come before anything changes; data-parallel, this rank's
    // error waits for the loss reduction, where the other ranks learn of it
    // (a rank that threw here would leave them in a collective).
    std::exception_ptr failure = on_this_rank([&] { assemble(batch, where); });
    if (!rvq_.initialized() && !distributed() && config_.rvq.init == CodebookInit::kmeans &&
        batch.rows() < config_.rvq.codebook_size)
      detail::fail<value_error>(where, ": the codebooks are not initialised and k-means needs at least ",
                                config_.rvq.codebook_size, " actions; call init_codebooks() with more data first");
    Rollback& before = rollback_point();
    TokenizerTrainStats stats;
    stats.step = step_;
    stats.lr = schedule_.lr(step_);
    if (!rvq_.initialized()) init_codebooks(batch);  // assembles x_ again, from the same batch

    std::string bad;
    lap_ = Clock::now();
    if (!failure) failure = on_this_rank([&] { bad = forward_backward(stats); });
    if (distributed()) reduce_losses(stats, bad, failure, where);
    lap(stats.times.forward);
    if (bad.empty()) bad = average_and_clip_gradients(stats);
    lap(stats.times.optimiser);
    if (bad.empty()) bad = update(stats, before);
    stats.times.total = seconds_since(start);
    if (!bad.empty()) return refuse(before, std::move(stats), bad, where);
    this->weights_changed();
    ++step_;
    if (distributed())
      replica_check_(*comm_, step_, {&encoder_.parameters(), &decoder_.parameters(), &rvq_.codebooks()},
                     "tokenizer parameters");
    stats.times.total = seconds_since(start);
    return stats;
  }

  /// Reconstruction MSE (normalised units, each sample over its own dims) of
  /// encode -> decode, per embodiment in `batch`. Local: this rank's batch
  /// only, even when data-parallel, so rank 0 may call it alone to log.
  std::map<std::string, double> validation_mse(const ActionBatchT<Scalar>& batch) const {
    return mse_per_embodiment(mse_sums(batch, "gea::ActionTokenizer::validation_mse()"));
  }

  /// validation_mse() over every rank's batch (each rank passes its shard),
  /// as one process computes it on the union. Collective over `comm`: every
  /// rank calls it, and a rank whose batch is bad throws its error while the
  /// others throw a value_error.
  std::map<std::string, double> validation_mse(Communicator& comm, const ActionBatchT<Scalar>& batch) const {
    static constexpr const char* where = "gea::ActionTokenizer::validation_mse(Communicator&)";
    std::vector<double> sums(2 * config_.embodiments.size(), 0.0);
    const std::exception_ptr failure = capture_error([&] { sums = mse_sums(batch, where); });
    agree_across_ranks(comm, sums.data(), sums.size(), failure, where, {}, "tokenizer.validation_mse");
    return mse_per_embodiment(sums);
  }

  // ---- mixed-embodiment batches -------------------------------------------

  /// Every row of `batch` (its parts in order, any embodiments) -> rows() x Q token ids.
  IndexMatrix encode(const ActionBatchT<Scalar>& batch) const {
    static constexpr const char* where = "gea::ActionTokenizer::encode()";
    if (batch.rows() == 0) detail::fail<value_error>(where, ": the batch is empty");
    IndexMatrix ids(batch.rows(), config_.rvq.levels);
    typename Base::Workspace ws;
    Index row = 0;
    for (const auto& part : batch.parts()) {
      this->encode_into(part.actions, part.embodiment, ids.middleRows(row, part.actions.rows()), ws);
      row += part.actions.rows();
    }
    return ids;
  }

  /// rows() x Q ids of rows laid out as `layout` (its parts' embodiments and
  /// row counts; its actions are not read) -> a batch of the same parts holding
  /// the decoded actions.
  ActionBatchT<Scalar> decode(const Eigen::Ref<const IndexMatrix>& ids, const ActionBatchT<Scalar>& layout) const {
    static constexpr const char* where = "gea::ActionTokenizer::decode()";
    if (ids.rows() != layout.rows())
      detail::fail<shape_error>(where, ": ", ids.rows(), " rows of ids for a batch of ", layout.rows(), " rows");
    ActionBatchT<Scalar> out;
    Index row = 0;
    for (const auto& part : layout.parts()) {
      const Index n = part.actions.rows();
      out.add(part.embodiment, Base::decode(ids.middleRows(row, n), part.embodiment));
      row += n;
    }
    return out;
  }
  using Base::decode;
  using Base::encode;

  /// Reconstruction MSE, commitment loss and per-embodiment MSE of `batch`
  /// through encode -> decode, without training (weights and codebooks
  /// unchanged). Local: this rank's batch only, even when data-parallel.
  EvalStats evaluate(const ActionBatchT<Scalar>& batch) {
    std::vector<double> sums;
    EvalStats st = evaluate_here(batch, "gea::ActionTokenizer::evaluate()", sums);
    st.mse_per_embodiment = mse_per_embodiment(sums);
    return st;
  }

  /// evaluate() over every rank's batch (each rank passes its shard): every
  /// figure is the one one process computes on the union (means weighted by
  /// each rank's rows). Collective over `comm`, with the failure handling of
  /// validation_mse(comm, batch).
  EvalStats evaluate(Communicator& comm, const ActionBatchT<Scalar>& batch) {
    static constexpr const char* where = "gea::ActionTokenizer::evaluate(Communicator&)";
    const std::size_t e = config_.embodiments.size();
    std::vector<double> totals(3 + 2 * e, 0.0);
    const std::exception_ptr failure = capture_error([&] {
      std::vector<double> sums;
      const EvalStats here = evaluate_here(batch, where, sums);
      const double rows = double(x_.rows());
      totals[0] = rows * here.reconstruction_mse;
      totals[1] = rows * here.commitment_loss;
      totals[2] = rows;
      std::copy(sums.begin(), sums.end(), totals.begin() + 3);
    });
    agree_across_ranks(comm, totals.data(), totals.size(), failure, where, {}, "tokenizer.evaluate");
    EvalStats st;
    st.reconstruction_mse = totals[0] / totals[2];
    st.commitment_loss = totals[1] / totals[2];
    st.mse_per_embodiment = mse_per_embodiment(std::vector<double>(totals.begin() + 3, totals.end()));
    return st;
  }

  /// The commitment loss of `batch` without training (evaluate().commitment_loss):
  /// local; evaluate(comm, batch).commitment_loss is every rank's.
  double commitment_loss(const ActionBatchT<Scalar>& batch) { return evaluate(batch).commitment_loss; }

 private:
  bool distributed() const { return comm_ != nullptr && comm_->size() > 1; }

  // evaluate() on this rank's batch, the per-embodiment sums of mse_sums() into `sums`.
  EvalStats evaluate_here(const ActionBatchT<Scalar>& batch, const char* where, std::vector<double>& sums) {
    this->require_ready(where);
    assemble(batch, where);
    const Matrix z = encoder_.forward(x_);
    const IndexMatrix codes = rvq_.encode(z);
    EvalStats st;
    // Commitment: each level's residual against its code, as forward_train() computes it.
    Matrix r = z;
    const Index q = config_.rvq.levels, k = config_.rvq.codebook_size, d = config_.rvq.dim;
    double commit = 0;
    for (Index level = 0; level < q; ++level) {
      const Eigen::Map<const Matrix> book(rvq_.codebooks().data() + level * k * d, k, d);
      double sq = 0;
      for (Index i = 0; i < r.rows(); ++i) {
        sq += double((book.row(codes(i, level)) - r.row(i)).squaredNorm());
        r.row(i) -= book.row(codes(i, level));
      }
      commit += sq / double(r.rows() * d);
    }
    st.commitment_loss = config_.rvq.beta * commit;
    st.reconstruction_mse = reconstruction(this->decode_padded(codes), &grad_out_);
    sums = mse_sums(batch, where);
    return st;
  }

  // Per embodiment of the registry, in its (sorted) order: the sum over the
  // rows of `batch` of each row's squared error over its own dims, divided by
  // the dim, then the row count; 2 values each, so that ranks add them up.
  std::vector<double> mse_sums(const ActionBatchT<Scalar>& batch, const char* where) const {
    this->require_ready(where);
    const std::vector<std::string> names = config_.embodiments.names();
    std::vector<double> sums(2 * names.size(), 0.0);
    for (const auto& part : batch.parts()) {
      const Embodiment& e = config_.embodiments.get(part.embodiment);
      this->check_actions(part.actions, e, where);
      if (part.actions.rows() == 0) continue;
      const std::size_t i = std::size_t(std::lower_bound(names.begin(), names.end(), e.name) - names.begin());
      const Matrix x = e.normalizer.normalize(part.actions);
      const Matrix xhat = this->decode_padded(this->encode_codes(part.actions, part.embodiment));
      sums[2 * i] += double((xhat.leftCols(e.dim) - x).squaredNorm()) / double(e.dim);
      sums[2 * i + 1] += double(part.actions.rows());
    }
    return sums;
  }

  // mse_sums() -> the MSE of each embodiment that has rows.
  std::map<std::string, double> mse_per_embodiment(const std::vector<double>& sums) const {
    const std::vector<std::string> names = config_.embodiments.names();
    std::map<std::string, double> out;
    for (std::size_t i = 0; i < names.size() && 2 * i + 1 < sums.size(); ++i)
      if (sums[2 * i + 1] > 0) out[names[i]] = sums[2 * i] / sums[2 * i + 1];
    return out;
  }

  // Digests of what every rank must share, field by field in a fixed order
  // (a field added to TokenizerConfig, RvqOptions or the train options
  // belongs here too).
  static std::uint64_t config_digest(const TokenizerConfig& c) {
    detail::Fnv1a h;
    h.i64(c.padded_dim).i64(c.hidden).i64(c.layers).i64(c.latent).i64(std::int64_t(c.activation));
    const RvqOptions& q = c.rvq;
    h.i64(q.levels).i64(q.codebook_size).i64(q.dim).f64(q.beta).i64(std::int64_t(q.update)).f64(q.ema_decay);
    h.f64(q.ema_eps).f64(q.dead_code_threshold).i64(std::int64_t(q.init)).i64(q.kmeans_iters);
    h.i64(c.token_offset).i64(std::int64_t(c.token_layout)).i64(c.mse_includes_padding ? 1 : 0);
    h.u64(c.embodiments.size());
    for (const auto& name : c.embodiments.names()) h.text(name).i64(c.embodiments.get(name).dim);
    return h.value();
  }
  static std::uint64_t normalizer_digest(const Normalizer& n) {
    detail::Fnv1a h;
    h.i64(std::int64_t(n.kind())).i64(std::int64_t(n.policy())).i64(n.dim());
    for (Index j = 0; j < n.dim(); ++j) h.f64(n.first()(j)).f64(n.second()(j)).i64(n.passthrough(j) ? 1 : 0);
    return h.value();
  }
  std::uint64_t train_options_digest() const {
    const TokenizerTrainOptions& t = train_;
    detail::Fnv1a h;
    h.f64(t.peak_lr).i64(t.total_steps).f64(t.warmup_fraction).f64(t.adamw.beta1).f64(t.adamw.beta2);
    h.f64(t.adamw.eps).f64(t.adamw.weight_decay).i64(t.decay_biases ? 1 : 0).f64(t.max_grad_norm);
    h.i64(t.skip_bad_steps ? 1 : 0).f64(t.max_value);
    return h.value();
  }

  // set_communicator()'s check that every rank holds rank 0's config, train
  // options, step and normalisers. The ranks' digests are the same table on
  // every rank, so every rank takes the same branches (and makes the second
  // collective, naming the embodiments, together).
  void require_same_setup(Communicator& comm, const char* where) const {
    const std::vector<std::string> names = config_.embodiments.names();
    std::vector<std::uint64_t> each;
    detail::Fnv1a all_normalizers;
    for (const auto& name : names) {
      each.push_back(normalizer_digest(config_.embodiments.get(name).normalizer));
      all_normalizers.u64(each.back());
    }
    const std::vector<std::vector<int>> differ = ranks_differing_from_root(
        comm, {config_digest(config_), train_options_digest(), std::uint64_t(step_), all_normalizers.value()},
        "tokenizer.setup_digests");
    std::string text;
    const auto add = [&](const std::vector<int>& ranks, const std::string& what) {
      if (ranks.empty()) return;
      text += text.empty() ? (ranks.size() > 1 ? "ranks " : "rank ") : (ranks.size() > 1 ? "; ranks " : "; rank ");
      for (std::size_t i = 0; i < ranks.size(); ++i) text += detail::cat(i ? ", " : "", ranks[i]);
      text += (ranks.size() > 1 ? " hold " : " holds ") + what;
    };
    add(differ[0], "another tokenizer config (sizes, codebooks, token ids, embodiments' names or dims)");
    add(differ[1], "other train options (set_train_options())");
    add(differ[2], "another step (steps_done(): a checkpoint resumed on some ranks only?)");
    if (!differ[3].empty() && differ[0].empty()) {
      const std::vector<std::vector<int>> by_embodiment =
          ranks_differing_from_root(comm, each, "tokenizer.normalizer_digests");
      for (std::size_t i = 0; i < names.size(); ++i)
        add(by_embodiment[i], "another normaliser for embodiment '" + names[i] + "'");
    } else {
      add(differ[3], "other normalisers");
    }
    if (!text.empty())
      detail::fail<value_error>(where, ": the ranks do not hold rank 0's tokenizer: ", text,
                                " (every rank must build the same tokenizer: the same config, with normalisers "
                                "fitted once, e.g. loaded from one file)");
  }

  void init_codebooks_here(const ActionBatchT<Scalar>& batch) {
    static constexpr const char* where = "gea::ActionTokenizer::init_codebooks()";
    assemble(batch, where);
    if (config_.rvq.init == CodebookInit::random) {
      rvq_.init_random(rng_);
    } else {
      if (x_.rows() < config_.rvq.codebook_size)
        detail::fail<value_error>(where, ": k-means needs at least ", config_.rvq.codebook_size,
                                  " actions, got ", x_.rows());
      rvq_.init_kmeans(encoder_.forward(x_), rng_);
    }
    this->weights_changed();
  }

  // Runs `f`. Data-parallel, its error is returned to be shared with the other
  // ranks (agree_across_ranks()) instead of thrown past their collectives.
  template <class F>
  std::exception_ptr on_this_rank(F&& f) const {
    if (!distributed()) {
      f();
      return nullptr;
    }
    return capture_error(std::forward<F>(f));
  }

  // What a refused step restores: the quantiser (Q*K*D values, small next to
  // the MLPs, whose updates are checked before they happen), the random state
  // and, once stepped, the codebooks' AdamW moments.
  // It is a member, so that its buffers are reused from step to step.
  struct Rollback {
    typename Base::Quantizer::VectorType books, counts, sums, book_m, book_v;
    std::int64_t book_steps = 0;
    bool book_moments = false;  // book_m, book_v and book_steps were saved this step
    bool initialized = false;
    RngState rng;
  };
  Rollback& rollback_point() {
    Rollback& r = rollback_;
    r.book_moments = false;
    r.books = rvq_.codebooks();
    r.counts = rvq_.ema_counts();
    r.sums = rvq_.ema_sums();
    r.initialized = rvq_.initialized();
    r.rng = rng_.state();
    return r;
  }

  TokenizerTrainStats refuse(const Rollback& r, TokenizerTrainStats stats, const std::string& reason,
                             const char* where) {
    rvq_.codebooks() = r.books;
    rvq_.ema_counts() = r.counts;
    rvq_.ema_sums() = r.sums;
    rvq_.set_initialized(r.initialized);
    rng_.set_state(r.rng);
    if (r.book_moments) opt_codebooks_.restore(r.book_m, r.book_v, r.book_steps);
    if (!train_.skip_bad_steps)
      detail::fail<value_error>(where, ": step ", step_, " refused: ", reason,
                                "; parameters, optimiser and EMA state are unchanged");
    stats.skipped = true;
    stats.skip_reason = reason;
    return stats;
  }

  // Data-parallel: the losses averaged over every rank's rows; a rank that
  // failed, or a non-finite loss anywhere, makes every rank refuse.
  void reduce_losses(TokenizerTrainStats& stats, std::string& bad, std::exception_ptr failure, const char* where) {
    const double rows = failure ? 0.0 : double(x_.rows());
    const bool fine = bad.empty() && !failure;
    double totals[5] = {fine ? rows * stats.reconstruction_mse : 0.0, fine ? rows * stats.commitment_loss : 0.0,
                        fine ? rows * stats.codebook_loss : 0.0, rows, fine ? 0.0 : 1.0};
    agree_across_ranks(*comm_, totals, 5, failure, where, detail::cat(" at step ", step_), "tokenizer.losses");
    if (totals[4] > 0 && bad.empty()) bad = detail::cat(totals[4], " other rank(s) had a non-finite loss or gradient");
    if (!bad.empty()) return;
    stats.reconstruction_mse = totals[0] / totals[3];
    stats.commitment_loss = totals[1] / totals[3];
    stats.codebook_loss = totals[2] / totals[3];
    stats.loss = stats.reconstruction_mse + stats.commitment_loss + stats.codebook_loss;
  }

  // Averages the gradients over the ranks (weighted by their rows), then
  // torch's clip_grad_norm_ over every trained parameter (an infinite bound
  // only measures). From here every rank sees the same gradients and
  // parameters, so each decision below is the same on every rank.
  std::string average_and_clip_gradients(TokenizerTrainStats& stats) {
    const bool grad_codebooks = config_.rvq.update == CodebookUpdate::gradient;
    std::vector<Vector<Scalar>*> grads = {&encoder_.gradients(), &decoder_.gradients()};
    if (grad_codebooks) grads.push_back(&rvq_.codebook_gradients());
    const auto over = [&](auto&& f) {
      if (grad_codebooks) return f({grads[0], grads[1], grads[2]});
      return f({grads[0], grads[1]});
    };
    if (distributed())
      over([&](std::initializer_list<Vector<Scalar>*> g) {
        average_gradients<Scalar>(*comm_, g, double(x_.rows()), "tokenizer.gradients");
        return 0.0;
      });
    const double bound = train_.max_grad_norm > 0 ? train_.max_grad_norm : std::numeric_limits<double>::infinity();
    stats.grad_norm = over([&](std::initializer_list<Vector<Scalar>*> g) { return clip_grad_norm<Scalar>(g, bound); });
    if (!std::isfinite(stats.grad_norm)) return detail::cat("the gradient norm is ", stats.grad_norm);
    return {};
  }

  // Builds the optimisers at the first step, so that inference pays no
  // optimiser memory.
  void make_optimizers() {
    if (optimizers_ready_) return;
    opt_encoder_ = make_optimizer(encoder_);
    opt_decoder_ = make_optimizer(decoder_);
    const bool grad_codebooks = config_.rvq.update == CodebookUpdate::gradient;
    opt_codebooks_ = AdamWT<Scalar>(grad_codebooks ? rvq_.codebooks().size() : 0, train_.adamw);
    opt_codebooks_.set_weight_decay(0, opt_codebooks_.size(), 0.0);  // codes are not weights to shrink
    optimizers_ready_ = true;
    moments_bounded_ = true;  // zero moments
  }

  // Adam's moments keep |m_i| <= C sqrt(v_i), C = (1 - b1) / sqrt(1 - b2) /
  // (1 - b1 / sqrt(b2)), from zero moments on (each update maps the bound onto
  // itself when b1 < sqrt(b2)), so one step moves a decayed value by at most
  // lr / (1 - b1^t) * sqrt(1 - b2^t) * C, and with eps > 0 leaves it finite.
  // The factor covers float rounding compounding over many steps.
  static double moment_ratio_bound(const AdamWOptions& o) {
    const double r = o.beta1 / std::sqrt(o.beta2);
    if (!(o.eps > 0) || !(r < 1)) return std::numeric_limits<double>::infinity();
    return (1 - o.beta1) / std::sqrt(1 - o.beta2) / (1 - r);
  }
  static bool moments_bounded(const AdamWT<Scalar>& opt) {
    const double c = moment_ratio_bound(opt.options()) * 1.01;
    if (!std::isfinite(c)) return false;
    return (opt.first_moment().array().abs().template cast<double>() <=
            c * opt.second_moment().array().template cast<double>().sqrt())
        .all();
  }

  // The largest |value| AdamW's step at `lr` would leave in `mlp`, or an upper
  // bound of it at most `limit`: the bound costs one read of the parameters,
  // and only when it exceeds the limit does the exact dry run (a full update
  // computed and thrown away) decide.
  double max_abs_after_step(const MlpT<Scalar>& mlp, const AdamWT<Scalar>& opt, double lr, double limit) const {
    const AdamWOptions& o = opt.options();
    const double c = moment_ratio_bound(o) * 1.05;
    if (moments_bounded_ && std::isfinite(c) && mlp.num_parameters() > 0) {
      const double t = double(opt.steps() + 1);
      const double move = lr / (1 - std::pow(o.beta1, t)) * std::sqrt(1 - std::pow(o.beta2, t)) * c;
      const double shrink = std::max(1.0, std::abs(1 - lr * o.weight_decay));
      const double bound = detail::max_abs(mlp.parameters().data(), mlp.num_parameters()) * shrink + move;
      if (bound <= limit * (1 - 1e-6)) return bound;  // false for NaN: the exact dry run decides
    }
    return opt.max_abs_after_step(mlp.parameters(), mlp.gradients(), lr);
  }

  // AdamW and the EMA update, or why the step must be refused. The MLPs'
  // updates are checked before they happen (they are too large to copy); the
  // quantiser's are checked after, and rolled back from `before`.
  std::string update(TokenizerTrainStats& stats, Rollback& before) {
    make_optimizers();
    const double limit = train_.max_value;
    const auto too_large = [&](double v) { return !(v <= limit); };
    const auto limit_text = [&] {
      return detail::cat(" (limit TokenizerTrainOptions::max_value = ", limit, ", default gea::max_tokenizer_value)");
    };
    const double enc_after = max_abs_after_step(encoder_, opt_encoder_, stats.lr, limit);
    const double dec_after = max_abs_after_step(decoder_, opt_decoder_, stats.lr, limit);
    lap(stats.times.optimiser);
    if (too_large(enc_after) || too_large(dec_after))
      return detail::cat("the update would leave an encoder or decoder parameter at |", std::max(enc_after, dec_after),
                         "|", limit_text());
    if (config_.rvq.update == CodebookUpdate::gradient) {
      before.book_m = opt_codebooks_.first_moment();
      before.book_v = opt_codebooks_.second_moment();
      before.book_steps = opt_codebooks_.steps();
      before.book_moments = true;
      opt_codebooks_.step(rvq_.codebooks(), rvq_.codebook_gradients(), stats.lr);
    }
    stats.levels = rvq_.level_stats();
    stats.distinct_tuples = rvq_.distinct_tuples();
    if (config_.rvq.update == CodebookUpdate::ema)
      stats.restarted_codes = distributed() ? update_codebooks_together() : rvq_.update_codebooks(rng_);
    const double books_after = detail::max_abs(rvq_.codebooks().data(), rvq_.codebooks().size());
    if (too_large(books_after))  // NaN and infinity included
      return detail::cat("the update would leave a code at |", books_after, "|", limit_text());
    if (!detail::all_finite(rvq_.ema_counts().data(), rvq_.ema_counts().size()) ||
        !detail::all_finite(rvq_.ema_sums().data(), rvq_.ema_sums().size()))
      return "the update would leave a non-finite EMA count or sum";
    lap(stats.times.rvq);
    opt_encoder_.step(encoder_.parameters(), encoder_.gradients(), stats.lr);
    opt_decoder_.step(decoder_.parameters(), decoder_.gradients(), stats.lr);
    lap(stats.times.optimiser);
    return {};
  }

  // This rank's forward and backward pass over x_ (assembled by the caller):
  // the losses into `stats`, the gradients into the buffers; returns why the
  // step must be refused (a non-finite encoder output, loss or gradient), or
  // nothing.
  std::string forward_backward(TokenizerTrainStats& stats) {
    encoder_.set_training(true);
    decoder_.set_training(true);
    encoder_.zero_grad();
    decoder_.zero_grad();
    rvq_.zero_grad();
    const Matrix& z = encoder_.forward(x_);
    if (!detail::all_finite(z.data(), z.size())) return "the encoder output is not finite";
    lap(stats.times.forward);
    const Matrix& zq = rvq_.forward_train(z);
    lap(stats.times.rvq);
    const Matrix& xhat = decoder_.forward(zq);
    stats.reconstruction_mse = reconstruction(xhat, &grad_out_);
    stats.commitment_loss = rvq_.commitment_loss();
    stats.codebook_loss = config_.rvq.update == CodebookUpdate::gradient ? rvq_.codebook_loss() : 0.0;
    stats.loss = stats.reconstruction_mse + stats.commitment_loss + stats.codebook_loss;
    if (!std::isfinite(stats.loss)) return detail::cat("the loss is ", stats.loss, "; lower the learning rate");
    lap(stats.times.forward);
    const Matrix& d_zq = decoder_.backward(grad_out_);
    if (!detail::all_finite(d_zq.data(), d_zq.size())) return "the gradient is not finite";
    lap(stats.times.backward);
    const Matrix& d_z = rvq_.backward(d_zq, 1.0, 1.0);
    lap(stats.times.rvq);
    encoder_.backward(d_z);
    lap(stats.times.backward);
    return {};
  }

  // The EMA update from the statistics of every rank's rows; rank 0 alone
  // restarts dead codes, from its rows, and sends the result.
  Index update_codebooks_together() {
    rvq_.batch_statistics(rvq_statistics_);
    comm_->all_reduce_sum(rvq_statistics_, "tokenizer.ema_statistics");
    double restarted = double(
        rvq_.update_codebooks(rvq_statistics_, rng_, comm_->is_root() ? DeadCodes::restart : DeadCodes::keep));
    comm_->broadcast(&restarted, 1, 0, "tokenizer.restarted_codes");
    if (restarted > 0) broadcast_codebooks();
    return Index(restarted);
  }

  // Rank 0's codebooks, EMA state and whether they are initialised, to every rank.
  void broadcast_codebooks() {
    double initialized = rvq_.initialized() ? 1.0 : 0.0;
    comm_->broadcast(&initialized, 1, 0, "tokenizer.codebooks_initialized");
    broadcast_buffers<Scalar>(*comm_, {&rvq_.codebooks(), &rvq_.ema_counts(), &rvq_.ema_sums()}, 0, "tokenizer.codebooks");
    rvq_.set_initialized(initialized != 0.0);
    this->weights_changed();
  }

  AdamWT<Scalar> make_optimizer(const MlpT<Scalar>& mlp) const {
    AdamWT<Scalar> opt(mlp.num_parameters(), train_.adamw);
    if (!train_.decay_biases)
      for (Index l = 0; l < mlp.num_layers(); ++l) opt.set_weight_decay(mlp.bias_offset(l), mlp.widths()[l + 1], 0.0);
    return opt;
  }

  // Normalised, padded rows of `batch` into x_, each row's native dim into dims_.
  void assemble(const ActionBatchT<Scalar>& batch, const char* where) {
    const Index n = batch.rows();
    if (n == 0) detail::fail<value_error>(where, ": the batch is empty");
    x_.setZero(n, config_.padded_dim);
    dims_.resize(std::size_t(n));
    Index row = 0;
    for (const auto& part : batch.parts()) {
      const Embodiment& e = config_.embodiments.get(part.embodiment);
      this->check_actions(part.actions, e, where);
      x_.block(row, 0, part.actions.rows(), e.dim) = e.normalizer.normalize(part.actions);
      for (Index i = 0; i < part.actions.rows(); ++i) dims_[std::size_t(row + i)] = e.dim;
      row += part.actions.rows();
    }
  }

  // MSE of xhat against x_ (each sample over its own dims unless
  // mse_includes_padding), and its gradient into *grad.
  double reconstruction(const Matrix& xhat, Matrix* grad) const {
    const Index n = x_.rows(), p = config_.padded_dim;
    grad->setZero(n, p);
    double total = 0;
    for (Index i = 0; i < n; ++i) {
      const Index d = config_.mse_includes_padding ? p : dims_[std::size_t(i)];
      double row = 0;
      for (Index j = 0; j < d; ++j) {
        const double diff = double(xhat(i, j)) - double(x_(i, j));
        row += diff * diff;
        (*grad)(i, j) = Scalar(2.0 * diff / (double(n) * double(d)));
      }
      total += row / double(d);
    }
    return total / double(n);
  }

  // Per-part timing of train_step() (TokenizerTrainTimes): lap() adds the
  // time since the last lap to `part`.
  using Clock = std::chrono::steady_clock;
  static double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }
  void lap(double& part) {
    const Clock::time_point now = Clock::now();
    part += std::chrono::duration<double>(now - lap_).count();
    lap_ = now;
  }

  friend struct detail::TokenizerIo;

  ActionTokenizerT(TokenizerConfig config, detail::TokenizerZeroInit zero) : Base(std::move(config), zero) {
    set_train_options(TokenizerTrainOptions{});
  }

  // A training checkpoint's state (detail::TokenizerTrainState, checked by
  // gea/tokenizer/io.hpp), on a tokenizer just built from its weights.
  template <class State>
  void resume(const State& st) {
    set_train_options(st.options);
    step_ = st.step;
    rng_.set_state(st.rng);
    if (!st.optimizers_ready) return;
    make_optimizers();
    AdamWT<Scalar>* opts[3] = {&opt_encoder_, &opt_decoder_, &opt_codebooks_};
    for (int i = 0; i < 3; ++i) opts[i]->restore(st.exp_avg[i], st.exp_avg_sq[i], st.adamw_steps[i]);
    moments_bounded_ = moments_bounded(opt_encoder_) && moments_bounded(opt_decoder_);
  }

  using Base::config_;
  using Base::decoder_;
  using Base::encoder_;
  using Base::rvq_;

  Rng rng_;
  TokenizerTrainOptions train_;
  CosineWarmupSchedule schedule_;
  AdamWT<Scalar> opt_encoder_, opt_decoder_, opt_codebooks_;
  std::int64_t step_ = 0;
  Matrix x_, grad_out_;
  std::vector<Index> dims_;
  bool optimizers_ready_ = false;
  bool moments_bounded_ = false;  // |m| <= C sqrt(v) holds for the MLPs' moments (moment_ratio_bound())
  Communicator* comm_ = nullptr;
  ReplicaCheck replica_check_{0};
  Vector<Scalar> rvq_statistics_;
  Clock::time_point lap_{};
  Rollback rollback_;
};

using ActionTokenizer = ActionTokenizerT<float>;
using ActionTokenizerD = ActionTokenizerT<double>;

}  // namespace gea
