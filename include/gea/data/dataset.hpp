// gea/data/dataset.hpp: the interface every demonstration format shares.
//
// A DemoDataset is one embodiment's demonstrations in one file or folder
// (an HDF5 file of robomimic / LIBERO / ManiSkill demos, an RLDS TFRecord
// dataset of Open X-Embodiment, ...): a list of episodes, each with an N x d
// matrix of actions in the dataset's own units. Readers check the whole
// layout when they open, so reading an episode later fails only on data the
// opening could not see; every error names the dataset's path and embodiment.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "gea/error.hpp"
#include "gea/matrix.hpp"

namespace gea {

class DemoDataset {
 public:
  virtual ~DemoDataset() = default;

  /// The file or folder the episodes come from.
  virtual const std::string& path() const = 0;
  /// The embodiment the actions belong to (a name of the caller's choosing).
  virtual const std::string& embodiment() const = 0;
  /// The episodes' names in reading order (e.g. "data/demo_3", "traj_0", "record 12").
  virtual const std::vector<std::string>& episodes() const = 0;
  /// Every episode's action width d.
  virtual Index action_dim() const = 0;
  /// Episode i's actions, N x action_dim(), one step per row.
  virtual RowMatrix<float> actions(Index episode) const = 0;

  Index num_episodes() const { return Index(episodes().size()); }

  /// Calls f(index, name, actions) for every episode in order.
  template <class F>
  void for_each(F&& f) const {
    for (Index i = 0; i < num_episodes(); ++i) f(i, episodes()[std::size_t(i)], actions(i));
  }

  /// Every episode's actions stacked in order, sum(N) x action_dim().
  RowMatrix<float> all_actions() const {
    std::vector<RowMatrix<float>> parts;
    Index rows = 0;
    for (Index i = 0; i < num_episodes(); ++i) {
      parts.push_back(actions(i));
      rows += parts.back().rows();
    }
    RowMatrix<float> out(rows, action_dim());
    Index at = 0;
    for (const auto& p : parts) {
      out.middleRows(at, p.rows()) = p;
      at += p.rows();
    }
    return out;
  }

 protected:
  /// "'PATH' (embodiment NAME)": the context of this dataset's errors.
  std::string describe() const { return detail::cat("'", path(), "' (embodiment ", embodiment(), ")"); }

  void check_episode(Index i, const char* where) const {
    if (i < 0 || i >= num_episodes())
      detail::fail<value_error>(where, ": ", describe(), ": episode ", i, " is outside [0, ", num_episodes(), ")");
  }
};

}  // namespace gea
