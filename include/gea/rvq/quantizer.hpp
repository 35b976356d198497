// gea/rvq/quantizer.hpp: residual vector quantisation (RQ-VAE's quantiser,
// Lee et al. 2022): greedy and beam encode, decode, straight-through training,
// EMA or gradient codebooks, code-use metrics.
//
// GEA's action tokenizer quantises the 1024-d encoder output with 2 codebooks
// of 512 codes, level 2 quantising the residual left by level 1, trained with
// a commitment loss of weight 1.0 (docs/paper.md, "Action tokenizer"). How
// codebooks start and learn, and dead-code restarts, are gea's choices
// (gea/rvq/options.hpp, docs/rvq.md).
//
// Layout: codebooks are one flat buffer [Q, K, D] row-major (level q's K x D
// codebook is a view into it), EMA counts [Q, K] and sums [Q, K, D], so a
// checkpoint stores them as three tensors and an optimiser steps one vector.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/random.hpp"
#include "gea/detail/rvq_beam.hpp"
#include "gea/detail/rvq_distances.hpp"
#include "gea/detail/thread_pool.hpp"
#include "gea/rvq/kmeans.hpp"
#include "gea/rvq/options.hpp"

namespace gea {

/// Q levels of K codes of dimension D; level q quantises what levels < q left.
///
/// Threads: encode(), encode_into() with a caller's Workspace, and decode(),
/// are const and may run on one quantiser from several threads at once. The
/// training calls use scratch kept in the object.
///
/// Randomness: the quantiser owns an Rng seeded by its constructor, drawn only
/// by the initialisation forward_train() makes on its own; init_kmeans(),
/// init_random() and the dead-code restarts of update_codebooks() draw from
/// the caller's Rng.
template <class Scalar>
class ResidualVQT {
 public:
  using Matrix = RowMatrix<Scalar>;
  using VectorType = Vector<Scalar>;
  using LevelStats = RvqLevelStats;

  /// Batches of at most this many rows (samples x beams) get their distances
  /// code by code instead of by GEMM (docs/rvq.md).
  static constexpr Index small_batch_rows = detail::rvq_small_batch_rows;

  /// Scratch of one encode: allocation-free after the first call at a batch
  /// size and beam width. One per thread for shared use.
  class Workspace {
    friend class ResidualVQT;
    Matrix work;
    detail::RvqSearchScratch<Scalar> search;
    detail::RvqBeamScratch<Scalar> beam;
  };

  /// Codebooks start at zero and initialized() is false: forward_train()
  /// initialises them from its first batch (options.init, drawing from the
  /// Rng seeded by `seed`), or call init_kmeans() / init_random() or
  /// set_codebooks().
  explicit ResidualVQT(RvqOptions options = {}, std::uint64_t seed = 0)
      : options_(options), rng_(seed) {
    options_.validate();
    const Index Q = options_.levels, K = options_.codebook_size, D = options_.dim;
    codebooks_ = VectorType::Zero(Q * K * D);
    ema_counts_ = VectorType::Zero(Q * K);
    ema_sums_ = VectorType::Zero(Q * K * D);
    batch_counts_ = Eigen::Matrix<Index, Eigen::Dynamic, 1>::Zero(Q * K);
    level_sq_.assign(std::size_t(Q), 0.0);
  }

  const RvqOptions& options() const { return options_; }
  Index levels() const { return options_.levels; }
  Index codebook_size() const { return options_.codebook_size; }
  Index dim() const { return options_.dim; }

  /// Codebooks, flat [Q, K, D] row-major (checkpoint tensor rvq.codebooks).
  VectorType& codebooks() { return codebooks_; }
  const VectorType& codebooks() const { return codebooks_; }
  /// Level q's codebook, K x D, a view into codebooks().
  Eigen::Map<Matrix> codebook(Index q) {
    check_level(q, "gea::ResidualVQ::codebook()");
    return {codebooks_.data() + q * K() * D(), K(), D()};
  }
  Eigen::Map<const Matrix> codebook(Index q) const {
    check_level(q, "gea::ResidualVQ::codebook()");
    return {codebooks_.data() + q * K() * D(), K(), D()};
  }
  /// d(loss)/d(codebooks), same layout; backward() accumulates into it in
  /// gradient mode. Made (zero) when first needed: a quantiser that never
  /// trains by gradient holds none, and the const overload is empty until then.
  VectorType& codebook_gradients() { return grads(); }
  const VectorType& codebook_gradients() const { return grads_; }
  void zero_grad() {
    if (grads_.size() != 0) grads_.setZero();
  }

  /// EMA state: counts [Q, K] and sums [Q, K, D] (rvq.ema_counts, rvq.ema_sums).
  VectorType& ema_counts() { return ema_counts_; }
  const VectorType& ema_counts() const { return ema_counts_; }
  VectorType& ema_sums() { return ema_sums_; }
  const VectorType& ema_sums() const { return ema_sums_; }

  bool initialized() const { return initialized_; }
  void set_initialized(bool on) { initialized_ = on; }

  /// Codebooks from elsewhere (a checkpoint, another framework): Q*K*D values,
  /// flat [Q, K, D] row-major, all finite; the quantiser is then initialised.
  /// The EMA state is left as it is (set_ema_state() sets it).
  void set_codebooks(const ConstVectorRef<Scalar>& codebooks) {
    static constexpr const char* where = "gea::ResidualVQ::set_codebooks()";
    check_buffers(where);
    if (codebooks.size() != codebooks_.size())
      detail::fail<shape_error>(where, ": expected Q*K*D = ", Q(), "*", K(), "*", D(), " = ", codebooks_.size(),
                                " values, got ", codebooks.size());
    detail::require_finite(codebooks, where, "codebooks");
    codebooks_ = codebooks;
    initialized_ = true;
    has_forward_ = update_pending_ = false;
  }

  /// EMA counts (Q*K values, finite and >= 0) and sums (Q*K*D, finite).
  void set_ema_state(const ConstVectorRef<Scalar>& counts, const ConstVectorRef<Scalar>& sums) {
    static constexpr const char* where = "gea::ResidualVQ::set_ema_state()";
    check_buffers(where);
    if (counts.size() != ema_counts_.size() || sums.size() != ema_sums_.size())
      detail::fail<shape_error>(where, ": expected ", ema_counts_.size(), " counts (Q*K) and ", ema_sums_.size(),
                                " sums (Q*K*D), got ", counts.size(), " and ", sums.size());
    detail::require_finite(counts, where, "EMA counts");
    detail::require_finite(sums, where, "EMA sums");
    if ((counts.array() < Scalar(0)).any()) detail::fail<value_error>(where, ": an EMA count is negative");
    ema_counts_ = counts;
    ema_sums_ = sums;
  }

  /// The Rng of forward_train()'s own initialisation, for checkpoints.
  RngState rng_state() const { return rng_.state(); }
  void set_rng_state(const RngState& state) { rng_.set_state(state); }

  /// Level by level on the residuals of z: k-means++ seeding, then
  /// options.kmeans_iters Lloyd iterations (an empty cluster keeps its centre;
  /// gea/rvq/kmeans.hpp), drawing from `rng`. The EMA state is set so that
  /// e_k = m_k / N'_k: N_k = the codes' counts in the final assignment,
  /// m_k = N'_k e_k.
  void init_kmeans(const Eigen::Ref<const Matrix>& z, Rng& rng) {
    static constexpr const char* where = "gea::ResidualVQ::init_kmeans()";
    check_buffers(where);
    check_input(z, where, "z");
    if (z.rows() < 1) detail::fail<value_error>(where, ": need at least one row, got 0");
    const Index N = z.rows();
    Matrix x = z;  // the residual each level clusters
    Matrix sums_scratch;
    detail::RvqSearchScratch<Scalar> search;
    std::vector<std::int32_t> assign(std::size_t(N), 0);
    for (Index q = 0; q < Q(); ++q) {
      Eigen::Map<Matrix> c = codebook(q);
      kmeans_plus_plus<Scalar>(x, c, rng);
      for (Index it = 0; it <= options_.kmeans_iters; ++it) {
        detail::rvq_nearest(book(q), q, x.data(), N, search, assign.data(), 1, where);
        if (it == options_.kmeans_iters) break;
        lloyd_update<Scalar>(x, assign, c, sums_scratch);
      }
      // EMA state consistent with the result, from the final assignment's counts.
      Eigen::Map<VectorType> counts(ema_counts_.data() + q * K(), K());
      counts.setZero();
      for (Index i = 0; i < N; ++i) counts(assign[std::size_t(i)]) += Scalar(1);
      const double total = double(N), eps = options_.ema_eps;
      Eigen::Map<Matrix> sums(ema_sums_.data() + q * K() * D(), K(), D());
      for (Index k = 0; k < K(); ++k) {
        const double smoothed = detail::laplace_smoothed(double(counts(k)), total, double(K()), eps);
        sums.row(k) = c.row(k) * Scalar(smoothed);
      }
      for (Index i = 0; i < N; ++i) x.row(i) -= c.row(assign[std::size_t(i)]);
    }
    initialized_ = true;
    has_forward_ = update_pending_ = false;
  }

  /// Codes uniform in [-1/K, 1/K) (the VQ-VAE reference init of its
  /// nn.Embedding), EMA counts 1 and sums equal to the codes, so that the
  /// smoothed counts are 1 and e_k = m_k / N'_k holds. Draws from `rng`.
  void init_random(Rng& rng) {
    check_buffers("gea::ResidualVQ::init_random()");
    const double bound = 1.0 / double(K());
    for (Index i = 0; i < codebooks_.size(); ++i) codebooks_(i) = Scalar(rng.uniform(-bound, bound));
    ema_counts_.setOnes();
    ema_sums_ = codebooks_;
    initialized_ = true;
    has_forward_ = update_pending_ = false;
  }

  // ---- Inference -----------------------------------------------------------

  /// N x Q codes of z (N x D). beam = 1 is greedy: each level takes the code
  /// nearest to its residual, ties to the lowest index. beam = B keeps the B
  /// code tuples of least total error ||z - sum e||^2 at every level and
  /// returns the best; B >= K^(Q-1) makes it exhaustive.
  /// With a workspace of its own per call (see encode_into() for loops).
  IndexMatrix encode(const Eigen::Ref<const Matrix>& z, Index beam) const {
    IndexMatrix codes(z.rows(), Q());
    Workspace ws;
    encode_impl(z, codes, beam, ws, "gea::ResidualVQ::encode()");
    return codes;
  }
  /// Greedy encode(), encode(z, 1). The overloads without a beam width are
  /// separate functions, not a default argument, so that a unit that never
  /// asks for a beam does not compile the beam search (about 15% of the
  /// compile time of a unit that includes gea/rvq.hpp and encodes once;
  /// docs/compile_time.md).
  IndexMatrix encode(const Eigen::Ref<const Matrix>& z) const {
    IndexMatrix codes(z.rows(), Q());
    Workspace ws;
    greedy_encode(z, codes, ws, "gea::ResidualVQ::encode()");
    return codes;
  }

  /// encode(z, beam) into `codes` (N x Q) with the caller's scratch `ws`;
  /// allocation-free after the first call at a batch size and beam width.
  void encode_into(const Eigen::Ref<const Matrix>& z, Index beam, Eigen::Ref<IndexMatrix> codes,
                   Workspace& ws) const {
    encode_impl(z, codes, beam, ws, "gea::ResidualVQ::encode_into()");
  }
  /// Greedy encode_into().
  void encode_into(const Eigen::Ref<const Matrix>& z, Eigen::Ref<IndexMatrix> codes, Workspace& ws) const {
    greedy_encode(z, codes, ws, "gea::ResidualVQ::encode_into()");
  }

  /// Sum over the first `levels` levels (-1: all) of the chosen codes. `codes`
  /// has Q columns, or exactly `levels` columns.
  Matrix decode(const Eigen::Ref<const IndexMatrix>& codes, Index levels = -1) const {
    Matrix out(codes.rows(), D());
    decode_impl(codes, out, levels, "gea::ResidualVQ::decode()");
    return out;
  }

  /// decode() into `out` (N x D), allocation-free.
  void decode_into(const Eigen::Ref<const IndexMatrix>& codes, Eigen::Ref<Matrix> out,
                   Index levels = -1) const {
    decode_impl(codes, out, levels, "gea::ResidualVQ::decode_into()");
  }

  // ---- Training ------------------------------------------------------------

  /// Greedy codes of z and the straight-through output z + sg(quantized - z)
  /// (equal in value to the quantized z, computed as torch computes it). Keeps
  /// the residuals and codes for backward(), the losses, update_codebooks()
  /// and the metrics. Initialises the codebooks from this batch first if
  /// initialized() is false. The reference stays valid until the next call.
  const Matrix& forward_train(const Eigen::Ref<const Matrix>& z) {
    static constexpr const char* where = "gea::ResidualVQ::forward_train()";
    check_buffers(where);
    check_input(z, where, "z");
    if (z.rows() < 1) detail::fail<value_error>(where, ": need at least one row, got 0");
    if (!initialized_) {
      if (options_.init == CodebookInit::kmeans)
        init_kmeans(z, rng_);
      else
        init_random(rng_);
    }
    has_forward_ = update_pending_ = false;  // until this forward completes
    const Index N = z.rows();
    residuals_.resize((Q() + 1) * N, D());
    residuals_.topRows(N) = z;
    codes_.resize(N, Q());
    quantized_.setZero(N, D());
    batch_counts_.setZero();
    for (Index q = 0; q < Q(); ++q) {
      const Scalar* r = residuals_.data() + q * N * D();
      detail::rvq_nearest(book(q), q, r, N, train_search_, codes_.data() + q, Q(), where);
      const Eigen::Map<const Matrix> c = book(q);
      const Eigen::Map<const Matrix> in(r, N, D());
      Eigen::Map<Matrix> out(residuals_.data() + (q + 1) * N * D(), N, D());
      double sq = 0.0;
      for (Index n = 0; n < N; ++n) {
        const Index k = codes_(n, q);
        ++batch_counts_(q * K() + k);
        out.row(n) = in.row(n) - c.row(k);
        quantized_.row(n) += c.row(k);
        sq += double(out.row(n).squaredNorm());
      }
      level_sq_[std::size_t(q)] = sq;
    }
    quantized_ = z + (quantized_ - z);
    has_forward_ = update_pending_ = true;
    return quantized_;
  }

  /// Codes of the last forward_train(), N x Q.
  const IndexMatrix& last_codes() const {
    require_forward("gea::ResidualVQ::last_codes()");
    return codes_;
  }

  /// beta * sum_q mean over N x D of (sg(e_q) - r_q)^2, for the last forward_train().
  double commitment_loss() const {
    require_forward("gea::ResidualVQ::commitment_loss()");
    return options_.beta * sum_level_sq() / double(codes_.rows() * D());
  }

  /// sum_q mean over N x D of (e_q - sg(r_q))^2 (the same value without beta;
  /// its gradient goes to the codebooks, used in gradient mode).
  double codebook_loss() const {
    require_forward("gea::ResidualVQ::codebook_loss()");
    return sum_level_sq() / double(codes_.rows() * D());
  }

  /// dL/dz from dL/d(quantized): the straight-through gradient plus
  /// commit_weight * d(commitment_loss)/dz, which reaches z through every
  /// residual r_q = z - sum_{j<q} sg(e_j). In gradient mode also adds
  /// codebook_weight * d(codebook_loss)/d(codebooks) to codebook_gradients().
  /// The reference stays valid until the next call.
  const Matrix& backward(const Eigen::Ref<const Matrix>& d_quantized, double commit_weight = 1.0,
                         double codebook_weight = 1.0) {
    static constexpr const char* where = "gea::ResidualVQ::backward()";
    require_forward(where);
    check_buffers(where);
    const Index N = codes_.rows();
    detail::require_shape(d_quantized, N, D(), where, "d_quantized");
    detail::require_finite(d_quantized, where, "d_quantized");
    if (!(commit_weight >= 0.0) || !std::isfinite(commit_weight))
      detail::fail<value_error>(where, ": commit_weight must be finite and >= 0, got ", commit_weight);
    if (!(codebook_weight >= 0.0) || !std::isfinite(codebook_weight))
      detail::fail<value_error>(where, ": codebook_weight must be finite and >= 0, got ",
                                codebook_weight);
    // d/dr_q of mean((e_q - r_q)^2) = 2 (r_q - e_q) / (N D) = 2 r_{q+1} / (N D).
    const double scale = 2.0 / double(N * D());
    grad_z_ = d_quantized;
    const Scalar commit = Scalar(commit_weight * options_.beta * scale);
    if (commit != Scalar(0))
      for (Index q = 0; q < Q(); ++q) grad_z_ += commit * residual(q + 1);
    const Scalar book = Scalar(codebook_weight * scale);
    if (options_.update == CodebookUpdate::gradient && book != Scalar(0)) {
      VectorType& grad = grads();
      for (Index q = 0; q < Q(); ++q) {
        Eigen::Map<Matrix> g(grad.data() + q * K() * D(), K(), D());
        const Eigen::Map<const Matrix> next = residual(q + 1);
        for (Index n = 0; n < N; ++n) g.row(codes_(n, q)) -= book * next.row(n);
      }
    }
    return grad_z_;
  }

  /// Applies the last forward_train()'s assignments (once), then restarts
  /// dead codes; returns how many were restarted. Per level, with g =
  /// ema_decay and n_k, s_k the batch's count and residual sum of code k:
  ///   N_k <- g N_k + (1 - g) n_k                       (both modes)
  ///   m_k <- g m_k + (1 - g) s_k,  e_k = m_k / N'_k,
  ///   N'_k = (N_k + eps) / (sum N + K eps) * sum N      (ema mode only)
  /// A code whose N_k is then below dead_code_threshold becomes a residual of
  /// the current batch at its level, drawn without replacement from `rng`,
  /// with N_k = threshold and m_k = threshold * e_k (as if it had `threshold`
  /// assignments there); if a level has more dead codes than rows, the
  /// lowest-indexed ones restart and the rest wait for the next update.
  Index update_codebooks(Rng& rng) {
    require_forward("gea::ResidualVQ::update_codebooks()");
    batch_statistics(stats_);
    return update_codebooks(stats_, rng, DeadCodes::restart);
  }

  /// The last forward_train()'s n_k and s_k as one flat buffer: [Q, K] counts,
  /// then in ema mode [Q, K, D] residual sums. Summed over data-parallel
  /// ranks, it is the statistics of their whole batch.
  void batch_statistics(VectorType& out) const {
    require_forward("gea::ResidualVQ::batch_statistics()");
    const Index N = codes_.rows(), QK = Q() * K();
    out.resize(statistics_size());
    for (Index i = 0; i < QK; ++i) out(i) = Scalar(batch_counts_(i));
    if (options_.update != CodebookUpdate::ema) return;
    out.tail(QK * D()).setZero();
    for (Index q = 0; q < Q(); ++q) {
      Eigen::Map<Matrix> sums(out.data() + QK + q * K() * D(), K(), D());
      const Eigen::Map<const Matrix> in = residual(q);
      for (Index n = 0; n < N; ++n) sums.row(codes_(n, q)) += in.row(n);
    }
  }
  Index statistics_size() const {
    return Q() * K() * (options_.update == CodebookUpdate::ema ? 1 + D() : 1);
  }

  /// update_codebooks() from `stats` (batch_statistics()' layout, this
  /// forward's or summed over ranks, n = the counts' total per level) in
  /// place of this forward's own; restarts dead codes (drawing from `rng`)
  /// unless `dead` is DeadCodes::keep (the ranks of data-parallel training
  /// but rank 0, which restarts for all of them).
  Index update_codebooks(const ConstVectorRef<Scalar>& stats, Rng& rng, DeadCodes dead) {
    static constexpr const char* where = "gea::ResidualVQ::update_codebooks()";
    require_forward(where);
    check_buffers(where);
    if (!update_pending_)
      detail::fail<logic_error>(where, ": the last forward_train()'s assignments were already applied");
    const Index QK = Q() * K();
    if (stats.size() != statistics_size())
      detail::fail<shape_error>(where, ": statistics must have ", statistics_size(), " entries, got ", stats.size());
    detail::require_finite(stats, where, "statistics");
    double N = 0;  // every level assigns each row once: level 0's counts sum to the rows
    for (Index k = 0; k < K(); ++k) N += double(stats(k));
    const double g = options_.ema_decay, eps = options_.ema_eps;
    // Check before changing anything that every level's counts can be smoothed.
    for (Index q = 0; q < Q(); ++q) {
      const double total = g * double(ema_counts_.segment(q * K(), K()).sum()) + (1.0 - g) * N;
      if (!(total > 0.0) || !std::isfinite(total))
        detail::fail<value_error>(where, ": level ", q, "'s EMA counts would sum to ", total,
                                  " (expected a positive finite value)");
    }
    update_pending_ = false;
    for (Index q = 0; q < Q(); ++q) {
      Eigen::Map<VectorType> counts(ema_counts_.data() + q * K(), K());
      for (Index k = 0; k < K(); ++k)
        counts(k) = Scalar(g * double(counts(k)) + (1.0 - g) * double(stats(q * K() + k)));
      if (options_.update != CodebookUpdate::ema) continue;
      const Eigen::Map<const Matrix> batch_sums(stats.data() + QK + q * K() * D(), K(), D());
      Eigen::Map<Matrix> sums(ema_sums_.data() + q * K() * D(), K(), D());
      sums = Scalar(g) * sums + Scalar(1.0 - g) * batch_sums;
      const double total = double(counts.sum());
      Eigen::Map<Matrix> c = codebook(q);
      for (Index k = 0; k < K(); ++k) {
        const double smoothed = detail::laplace_smoothed(double(counts(k)), total, double(K()), eps);
        c.row(k) = sums.row(k) / Scalar(smoothed);
      }
    }
    return dead == DeadCodes::restart ? restart_dead_codes(rng) : 0;
  }

  // ---- Metrics of the last forward_train() ---------------------------------

  std::vector<LevelStats> level_stats() const {
    require_forward("gea::ResidualVQ::level_stats()");
    const double N = double(codes_.rows());
    std::vector<LevelStats> stats;
    for (Index q = 0; q < Q(); ++q) {
      double entropy = 0.0;
      Index used = 0;
      for (Index k = 0; k < K(); ++k) {
        const Index c = batch_counts_(q * K() + k);
        if (c == 0) continue;
        ++used;
        const double p = double(c) / N;
        entropy -= p * std::log(p);
      }
      stats.push_back({std::exp(entropy), double(used) / double(K())});
    }
    return stats;
  }

  /// How many distinct code tuples (rows of last_codes()) the last batch has.
  Index distinct_tuples() const {
    require_forward("gea::ResidualVQ::distinct_tuples()");
    std::vector<Index> rows(std::size_t(codes_.rows()));
    for (std::size_t i = 0; i < rows.size(); ++i) rows[i] = Index(i);
    auto less = [&](Index a, Index b) {
      for (Index q = 0; q < Q(); ++q)
        if (codes_(a, q) != codes_(b, q)) return codes_(a, q) < codes_(b, q);
      return false;
    };
    std::sort(rows.begin(), rows.end(), less);
    Index distinct = rows.empty() ? 0 : 1;
    for (std::size_t i = 1; i < rows.size(); ++i) distinct += less(rows[i - 1], rows[i]) ? 1 : 0;
    return distinct;
  }

  /// A value_error naming `where`, the row and the level of the first code
  /// outside [0, K) in the first codes.cols() levels.
  void check_codes(const Eigen::Ref<const IndexMatrix>& codes, const char* where) const {
    detail::check_code_range(codes, K(), where);
  }

 private:
  Index Q() const { return options_.levels; }
  Index K() const { return options_.codebook_size; }
  Index D() const { return options_.dim; }

  VectorType& grads() {
    if (grads_.size() == 0) grads_ = VectorType::Zero(codebooks_.size());
    return grads_;
  }

  void check_level(Index q, const char* where) const {
    if (q < 0 || q >= Q()) detail::fail<value_error>(where, ": level ", q, " is outside [0, ", Q(), ")");
  }

  // The buffers are public references, so a caller can resize them: check
  // before every use rather than read past their end.
  void check_buffers(const char* where) const {
    auto check = [&](const VectorType& v, Index expected, const char* name, const char* shape) {
      if (v.size() != expected)
        detail::fail<shape_error>(where, ": ", name, " must hold ", shape, " = ", expected,
                                  " values, got ", v.size());
    };
    check(codebooks_, Q() * K() * D(), "codebooks", "Q*K*D");
    if (grads_.size() != 0) check(grads_, Q() * K() * D(), "codebook gradients", "Q*K*D");
    check(ema_counts_, Q() * K(), "EMA counts", "Q*K");
    check(ema_sums_, Q() * K() * D(), "EMA sums", "Q*K*D");
  }

  void check_input(const Eigen::Ref<const Matrix>& z, const char* where, const char* what) const {
    detail::require_cols(z, D(), where, what);
    detail::require_finite(z, where, what);
  }

  void require_initialized(const char* where) const {
    if (!initialized_)
      detail::fail<logic_error>(where, ": the codebooks are not initialised (call init_kmeans(), "
                                       "init_random() or forward_train(), or load them and "
                                       "set_initialized(true))");
  }

  void require_forward(const char* where) const {
    if (!has_forward_) detail::fail<logic_error>(where, ": call forward_train() first");
  }

  Eigen::Map<const Matrix> book(Index q) const { return {codebooks_.data() + q * K() * D(), K(), D()}; }

  // r_i of the last forward_train(), N x D.
  Eigen::Map<const Matrix> residual(Index i) const {
    return {residuals_.data() + i * codes_.rows() * D(), codes_.rows(), D()};
  }

  double sum_level_sq() const {
    double s = 0.0;
    for (double v : level_sq_) s += v;
    return s;
  }

  // The checks every encode makes, in this order.
  void check_encode(const Eigen::Ref<const Matrix>& z, const Eigen::Ref<IndexMatrix>& codes,
                    const char* where) const {
    check_buffers(where);
    require_initialized(where);
    check_input(z, where, "z");
    detail::require_shape(codes, z.rows(), Q(), where, "codes");
  }

  // Only the overloads that take a beam width reach the beam search.
  void encode_impl(const Eigen::Ref<const Matrix>& z, Eigen::Ref<IndexMatrix> codes, Index beam,
                   Workspace& ws, const char* where) const {
    if (beam == 1) return greedy_encode(z, codes, ws, where);
    check_encode(z, codes, where);
    if (beam < 1) detail::fail<value_error>(where, ": beam must be >= 1, got ", beam);
    if (z.rows() == 0) return;
    detail::rvq_beam_encode(codebooks_.data(), Q(), K(), D(), z, codes, beam, ws.beam, where);
  }

  void greedy_encode(const Eigen::Ref<const Matrix>& z, Eigen::Ref<IndexMatrix> codes, Workspace& ws,
                     const char* where) const {
    check_encode(z, codes, where);
    if (z.rows() == 0) return;
    const Index N = z.rows();
    ws.work.resize(N, D());
    ws.work = z;
    for (Index q = 0; q < Q(); ++q) {
      detail::rvq_nearest(book(q), q, ws.work.data(), N, ws.search, codes.data() + q, codes.outerStride(),
                          where);
      if (q + 1 == Q()) break;
      const Eigen::Map<const Matrix> c = book(q);
      for (Index n = 0; n < N; ++n) ws.work.row(n) -= c.row(codes(n, q));
    }
  }

  template <class Out>
  void decode_impl(const Eigen::Ref<const IndexMatrix>& codes, Out& out, Index levels,
                   const char* where) const {
    check_buffers(where);
    require_initialized(where);
    if (levels < -1 || levels > Q())
      detail::fail<value_error>(where, ": levels must be -1 (all) or in [0, ", Q(), "], got ", levels);
    const Index used = levels < 0 ? Q() : levels;
    if (codes.cols() != Q() && codes.cols() != used)
      detail::fail<shape_error>(where, ": codes must have ", Q(), " columns",
                                used != Q() ? detail::cat(" (or ", used, ")") : std::string(),
                                ", got ", codes.rows(), " x ", codes.cols());
    detail::require_shape(out, codes.rows(), D(), where, "output");
    check_codes(codes.leftCols(used), where);
    // Row by row, so that each output row stays in cache while its codes are
    // added (0 + c_0 + c_1 + ... in level order, the same sum at every thread
    // count), the rows of a large batch cut over gea's pool (gea/threads.hpp).
    const Index N = codes.rows();
    const detail::Slices slices =
        detail::slice_work(N, 1, double(N) * double(used) * double(D()), min_decode_values_per_part);
    detail::ThreadPool::current().parallel_for(slices.parts, [&](int part) {
      for (Index n = slices.begin(part); n < slices.end(part); ++n) {
        auto o = out.row(n);
        o.setZero();
        for (Index q = 0; q < used; ++q) o += book(q).row(codes(n, q));
      }
    });
  }

  // Below this many added values per slice, a hand-off to a worker costs more
  // than the slice (gea's choice, measured with benchmarks/bench_rvq.cpp).
  static constexpr double min_decode_values_per_part = double(1 << 18);

  Index restart_dead_codes(Rng& rng) {
    const double threshold = options_.dead_code_threshold;
    if (threshold <= 0.0) return 0;
    const Index N = codes_.rows();
    pool_.resize(std::size_t(N));
    Index restarted = 0;
    for (Index q = 0; q < Q(); ++q) {
      for (Index i = 0; i < N; ++i) pool_[std::size_t(i)] = i;
      Eigen::Map<VectorType> counts(ema_counts_.data() + q * K(), K());
      Eigen::Map<Matrix> sums(ema_sums_.data() + q * K() * D(), K(), D());
      Eigen::Map<Matrix> c = codebook(q);
      const Eigen::Map<const Matrix> in = residual(q);
      Index drawn = 0;
      for (Index k = 0; k < K() && drawn < N; ++k) {
        if (!(double(counts(k)) < threshold)) continue;
        // A partial Fisher-Yates shuffle draws rows without replacement.
        const Index j = drawn + Index(rng.below(std::uint64_t(N - drawn)));
        std::swap(pool_[std::size_t(drawn)], pool_[std::size_t(j)]);
        c.row(k) = in.row(pool_[std::size_t(drawn)]);
        counts(k) = Scalar(threshold);
        sums.row(k) = Scalar(threshold) * c.row(k);
        ++drawn;
      }
      restarted += drawn;
    }
    return restarted;
  }

  RvqOptions options_;
  Rng rng_;
  VectorType codebooks_, grads_, ema_counts_, ema_sums_;
  bool initialized_ = false;

  // Scratch reused across training calls.
  detail::RvqSearchScratch<Scalar> train_search_;
  std::vector<Index> pool_;
  VectorType stats_;

  // The last forward_train(): residuals r_0 = z, r_1, ..., r_Q stacked, N rows each.
  Matrix residuals_, quantized_, grad_z_;
  IndexMatrix codes_;
  Eigen::Matrix<Index, Eigen::Dynamic, 1> batch_counts_;  // [Q, K]
  std::vector<double> level_sq_;                          // ||r_{q+1}||^2 per level
  bool has_forward_ = false, update_pending_ = false;
};

using ResidualVQ = ResidualVQT<float>;
using ResidualVQD = ResidualVQT<double>;

}  // namespace gea
