// gea/detail/rvq_beam.hpp: beam search over the residual quantiser's levels.
//
// Greedy encoding takes the nearest code level by level; beam search keeps
// the B code tuples of least total error ||z - sum e||^2 at every level and
// returns the best, exhaustive for B >= K^(Q-1). GEA encodes greedily (the
// paper names no search); beam search is gea's option (docs/rvq.md).
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <utility>
#include <vector>

#include "gea/detail/gemm.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"
#include "gea/detail/rvq_distances.hpp"

namespace gea::detail {

/// Beam search's scratch, sized once for the widest level and kept.
template <class Scalar>
struct RvqBeamScratch {
  std::vector<GemmPlan<Scalar>> beam_plans;
  RowMatrix<Scalar> beam_res, next_res, beam_dist;
  Vector<Scalar> beam_score, next_score, cand_score, norms;
  IndexMatrix beam_codes, next_codes;
  std::vector<Index> cand;
  static constexpr int max_parts = 64;  // threads whose candidate scratch is kept
};

/// N x Q codes of z by beam search of width `beam` over the Q codebooks of K
/// x D codes, flat [Q, K, D] at `codebooks`. The caller checks the inputs.
/// Level q starts from width(q) = min(beam, K^q) beams per
/// sample, rows n*width .. n*width + width - 1 of the beam buffers, sorted by
/// total error ||z - sum e||^2. The buffers are sized once for the widest
/// level and viewed through maps, so that repeated calls allocate nothing.
template <class Scalar>
void rvq_beam_encode(const Scalar* codebooks, Index Q, Index K, Index D,
                     const Eigen::Ref<const RowMatrix<Scalar>>& z, Eigen::Ref<IndexMatrix> codes, Index beam,
                     RvqBeamScratch<Scalar>& ws, const char* where) {
  using Matrix = RowMatrix<Scalar>;
  using VectorType = Vector<Scalar>;
  const Index N = z.rows();
  Index widest = 1;
  for (Index q = 0, w = 1; q < Q; ++q) {
    widest = std::max(widest, w);
    w = w > beam / K ? beam : std::min(beam, w * K);
  }
  const Index max_rows = N * std::min(beam, widest * K);
  auto fit = [](auto& m, Index rows, Index cols) {
    if (m.rows() != rows || m.cols() != cols) m.resize(rows, cols);
  };
  fit(ws.beam_res, max_rows, D);
  fit(ws.next_res, max_rows, D);
  fit(ws.beam_dist, N * widest, K);
  fit(ws.beam_codes, max_rows, Q);
  fit(ws.next_codes, max_rows, Q);
  fit(ws.beam_score, max_rows, 1);
  fit(ws.next_score, max_rows, 1);
  ws.beam_plans.resize(std::size_t(Q));
  fit(ws.norms, K, 1);

  Scalar* res = ws.beam_res.data();
  Scalar* next_res = ws.next_res.data();
  std::int32_t* bcodes = ws.beam_codes.data();
  std::int32_t* ncodes = ws.next_codes.data();
  Scalar* score = ws.beam_score.data();
  Scalar* next_score = ws.next_score.data();
  Eigen::Map<Matrix>(res, N, D) = z;
  Eigen::Map<VectorType>(score, N).noalias() = z.rowwise().squaredNorm();
  Index width = 1;
  for (Index q = 0; q < Q; ++q) {
    const Index candidates = width * K, next_width = std::min(beam, candidates);
    const bool last = q + 1 == Q;
    const Eigen::Map<const Matrix> c(codebooks + q * K * D, K, D);
    rvq_partial_distances(c, q, res, N * width, ws.beam_dist.data(), ws.norms.data(),
                          ws.beam_plans[std::size_t(q)], where);
    // Samples are independent: they are spread over gea's pool, each part
    // with its own candidate scratch. Only the best tuple of the last level
    // is returned, so there the search keeps one beam (the first of the
    // sorted order the other levels keep).
    const Index kept = last ? 1 : next_width;
    const int parts = int(std::min<Index>({Index(ThreadPool::current().threads()), N,
                                           Index(RvqBeamScratch<Scalar>::max_parts)}));
    fit(ws.cand_score, parts * widest * K, 1);
    if (ws.cand.size() < std::size_t(parts * widest * K)) ws.cand.resize(std::size_t(parts * widest * K));
    bool overflow[RvqBeamScratch<Scalar>::max_parts] = {};
    ThreadPool::current().parallel_for(parts, [&](int part) {
      Scalar* s = ws.cand_score.data() + part * widest * K;
      Index* cand = ws.cand.data() + std::size_t(part * widest * K);
      const auto before = [s](Index a, Index b) { return s[a] < s[b] || (s[a] == s[b] && a < b); };
      for (Index n = N * part / parts; n < N * (part + 1) / parts; ++n) {
        for (Index b = 0; b < width; ++b)
          for (Index k = 0; k < K; ++k) s[b * K + k] = score[n * width + b] + ws.beam_dist(n * width + b, k);
        for (Index i = 0; i < candidates; ++i) cand[i] = i;
        if (kept == 1)
          std::iter_swap(cand, std::min_element(cand, cand + candidates, before));
        else
          std::partial_sort(cand, cand + kept, cand + candidates, before);
        for (Index j = 0; j < kept; ++j) {
          const Index pick = cand[j], b = pick / K, k = pick % K;
          const Index from = n * width + b, to = n * kept + j;
          if (!std::isfinite(double(s[pick]))) {
            overflow[part] = true;
            break;
          }
          std::copy(bcodes + from * Q, bcodes + from * Q + q, ncodes + to * Q);
          ncodes[to * Q + q] = std::int32_t(k);
          next_score[to] = s[pick];
          if (last) continue;
          Eigen::Map<VectorType> r_new(next_res + to * D, D);
          r_new = Eigen::Map<const VectorType>(res + from * D, D) - c.row(k).transpose();
          // Rescore from the residual itself so that rounding cannot pile up.
          next_score[to] = r_new.squaredNorm();
        }
      }
    });
    for (int part = 0; part < parts; ++part)
      if (overflow[part]) fail<value_error>(where, ": the distances overflowed (inputs or codes too large)");
    std::swap(res, next_res);
    std::swap(bcodes, ncodes);
    std::swap(score, next_score);
    width = last ? 1 : next_width;
  }
  for (Index n = 0; n < N; ++n)
    for (Index q = 0; q < Q; ++q) codes(n, q) = bcodes[n * width * Q + q];
}

}  // namespace gea::detail
