// PPO on CartPole with gea: a categorical MLP policy read through the token
// policy head (the two actions are the allowed ids {0, 1}), an MLP value
// function, GAE, the clipped PPO loss, AdamW, and several environments in
// parallel. For each seed it trains until the mean return of the last 20
// episodes reaches 475 (of 500) or the step budget runs out, prints the
// learning curve and writes it as CSV.
//
//   ppo_cartpole [--seeds 0,1,2] [--max-steps 500000] [--stop-at-bar] [--csv curve.csv]   (--help)
//
// Exit status 0 when every seed reached the bar. Under mpirun (built with
// MPI) each process steps its own 8 environments and the update runs
// data-parallel: advantages normalised over every process's share of a
// minibatch, gradients averaged; rank 0 prints and writes the CSV.
#include <gea/distributed/communicator.hpp>
#include <gea/nn/mlp.hpp>
#include <gea/nn/optim.hpp>
#include <gea/random.hpp>
#include <gea/rl/allowed_tokens.hpp>
#include <gea/rl/distributed.hpp>
#include <gea/rl/gae.hpp>
#include <gea/rl/minibatch.hpp>
#include <gea/rl/ppo_loss.hpp>
#include <gea/rl/token_head.hpp>

#include "args.hpp"
#include "launch.hpp"

#include <charconv>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <deque>
#include <fstream>
#include <numeric>
#include <string>
#include <vector>

namespace {

using Matrix = gea::RowMatrix<float>;

// CartPole-v1 as Gym defines it: Euler steps of 0.02 s, +1 reward per step
// (the last one included), terminated when |angle| > 12 degrees or |x| > 2.4,
// truncated at 500 steps; the state starts uniform in +-0.05.
class CartPole {
 public:
  static constexpr int kMaxSteps = 500;

  explicit CartPole(std::uint64_t seed) : rng_(seed) { reset(); }

  const float* state() const { return s_; }

  void reset() {
    for (float& v : s_) v = float(rng_.uniform(-0.05, 0.05));
    steps_ = 0;
  }

  struct Outcome {
    float reward;
    bool terminated, truncated;
  };

  Outcome step(int action) {
    constexpr double gravity = 9.8, mass_cart = 1.0, mass_pole = 0.1, total = mass_cart + mass_pole;
    constexpr double half_length = 0.5, pole_moment = mass_pole * half_length, force_mag = 10.0, tau = 0.02;
    constexpr double angle_limit = 12.0 * 2.0 * 3.14159265358979323846 / 360.0, x_limit = 2.4;
    double x = s_[0], x_dot = s_[1], theta = s_[2], theta_dot = s_[3];
    const double force = action == 1 ? force_mag : -force_mag;
    const double c = std::cos(theta), s = std::sin(theta);
    const double temp = (force + pole_moment * theta_dot * theta_dot * s) / total;
    const double theta_acc = (gravity * s - c * temp) / (half_length * (4.0 / 3.0 - mass_pole * c * c / total));
    const double x_acc = temp - pole_moment * theta_acc * c / total;
    x += tau * x_dot;
    x_dot += tau * x_acc;
    theta += tau * theta_dot;
    theta_dot += tau * theta_acc;
    s_[0] = float(x), s_[1] = float(x_dot), s_[2] = float(theta), s_[3] = float(theta_dot);
    ++steps_;
    const bool terminated = x < -x_limit || x > x_limit || theta < -angle_limit || theta > angle_limit;
    return {1.0f, terminated, !terminated && steps_ >= kMaxSteps};
  }

 private:
  gea::Rng rng_;
  float s_[4]{};
  int steps_ = 0;
};

struct Config {
  std::vector<std::uint64_t> seeds = {0, 1, 2};
  long max_steps = 500000;
  bool stop_at_bar = false;
  std::string csv = "ppo_cartpole_curve.csv";
};

// CleanRL's CartPole settings (rollouts of 128 steps, 4 epochs x 4 minibatches,
// clip 0.2, CleanRL's clipped value loss, entropy 0.01, gradient norm 0.5, Adam
// eps 1e-5, the learning rate annealed linearly to 0, gamma 0.99 rather than
// GEA's 0.999 for this short task), with 8 environments and a learning rate
// of 2.5e-3 instead of 2.5e-4.
constexpr int kEnvs = 8, kSteps = 128, kEpochs = 4, kMinibatches = 4, kHidden = 64;
constexpr double kLr = 2.5e-3, kMaxGradNorm = 0.5, kBar = 475.0;
constexpr int kWindow = 20;

struct CurvePoint {
  long steps;
  double mean_return, approx_kl, clip_fraction, explained_variance, seconds;
  long episodes;
};

struct RunResult {
  bool reached = false;
  long steps_to_bar = -1;
  double best_mean = 0.0, seconds = 0.0;
  long steps = 0;
  std::vector<CurvePoint> curve;
};

RunResult train(std::uint64_t seed, const Config& cfg, gea::Communicator& comm) {
  const bool root = comm.is_root();
  const int ranks = comm.size();
  const auto start = std::chrono::steady_clock::now();
  auto seconds = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(); };

  gea::Mlp policy({4, kHidden, kHidden, 2}, gea::Activation::tanh, seed * 3 + 1);
  gea::Mlp value({4, kHidden, kHidden, 1}, gea::Activation::tanh, seed * 3 + 2);
  policy.weight(2) *= 0.01f;  // start near the uniform policy
  policy.bias(2).setZero();
  gea::AdamWOptions adam;
  adam.eps = 1e-5;
  adam.weight_decay = 0.0;
  gea::AdamW policy_opt(policy.num_parameters(), adam), value_opt(value.num_parameters(), adam);
  gea::broadcast_buffers<float>(comm, {&policy.parameters(), &value.parameters()});

  gea::AllowedTokens allowed;
  allowed.add_range(0, 2);  // action ids: 0 push left, 1 push right
  gea::TokenPolicyHead head;
  // Rank 0 samples and seeds its environments as one process does; rank r
  // steps environments r * 8 ... r * 8 + 7 and samples from its own stream.
  gea::Rng rng(seed * 3 + 3 + 1000003 * std::uint64_t(comm.rank()));

  std::vector<CartPole> envs;
  for (int e = 0; e < kEnvs; ++e) envs.emplace_back(seed * 1000 + std::uint64_t(comm.rank() * kEnvs + e));
  std::vector<float> episode_return(kEnvs, 0.0f);
  std::deque<double> recent;
  long episodes = 0;

  const long updates = cfg.max_steps / (long(kEnvs) * kSteps * ranks);
  const gea::LinearSchedule schedule{kLr, 0, updates};
  const gea::Index n = kSteps * kEnvs;
  Matrix obs(n, 4), rewards(kSteps, kEnvs), values(kSteps, kEnvs), next_values(kSteps, kEnvs);
  Matrix logp_old(kSteps, kEnvs);
  gea::StepFlagMatrix terminated(kSteps, kEnvs), truncated(kSteps, kEnvs);
  gea::TokenIdVector actions(n);
  Matrix current(kEnvs, 4), true_next(kEnvs, 4);

  gea::PpoOptions ppo;
  ppo.value_loss = gea::ValueLoss::clipped_max;
  ppo.entropy_coef = 0.01;
  gea::MinibatchSampler sampler(kSteps, kEnvs, {kEpochs, kMinibatches, gea::MinibatchOver::samples});
  // The generator the sampler used to seed itself with: the same minibatches,
  // and the same on every rank, so that rank minibatches j make one.
  gea::Rng minibatch_rng(seed);

  RunResult result;
  for (long update = 0; update < updates; ++update) {
    // Rollout.
    for (int t = 0; t < kSteps; ++t) {
      for (int e = 0; e < kEnvs; ++e)
        for (int k = 0; k < 4; ++k) current(e, k) = envs[std::size_t(e)].state()[k];
      obs.middleRows(t * kEnvs, kEnvs) = current;
      const gea::TokenIdVector& a = head.sample(policy.forward(current), allowed, 0, rng);
      actions.segment(t * kEnvs, kEnvs) = a;
      logp_old.row(t) = head.log_probs().transpose();
      values.row(t) = value.forward(current).col(0).transpose();
      for (int e = 0; e < kEnvs; ++e) {
        CartPole& env = envs[std::size_t(e)];
        const auto out = env.step(a(e));
        rewards(t, e) = out.reward;
        terminated(t, e) = out.terminated;
        truncated(t, e) = out.truncated;
        for (int k = 0; k < 4; ++k) true_next(e, k) = env.state()[k];  // the final observation if done
        episode_return[std::size_t(e)] += out.reward;
        if (out.terminated || out.truncated) {
          recent.push_back(episode_return[std::size_t(e)]);
          if (int(recent.size()) > kWindow) recent.pop_front();
          episode_return[std::size_t(e)] = 0.0f;
          ++episodes;
          env.reset();
        }
      }
      next_values.row(t) = value.forward(true_next).col(0).transpose();
    }
    result.steps = (update + 1) * n * ranks;
    const auto adv = gea::gae(rewards, values, next_values, terminated, truncated, {0.99, 0.95});

    // Update: flat index t * E + e matches obs rows and actions, and the
    // rollout's T x E arrays (row-major) in memory.
    gea::PpoBatch rollout;
    rollout.advantages = adv.advantages;
    rollout.returns = adv.returns;
    rollout.old_values = values;
    rollout.old_log_probs = logp_old;
    const double lr = schedule.lr(update);
    gea::PpoResult last;
    gea::PpoBatch batch;
    gea::PpoBatchBuffers buffers;
    gea::PpoLossWorkspace loss_workspace;
    double kl = 0, clipfrac = 0;
    int minibatches = 0;
    for (int epoch = 0; epoch < kEpochs; ++epoch)
      for (const auto& idx : sampler.next_epoch(minibatch_rng)) {
        const gea::Index b = gea::Index(idx.size());
        const Matrix x = obs(idx, Eigen::all);
        head.evaluate(policy.forward(x), allowed, 0, actions(idx));
        batch.log_probs = head.log_probs();
        batch.entropies = head.entropies();
        batch.values = value.forward(x).col(0);
        gea::gather_ppo_batch_into(rollout, idx, batch, buffers);
        gea::ppo_loss_into(comm, batch, ppo, last, loss_workspace);  // advantages normalised over every rank's share
        kl += last.approx_kl_k3;
        clipfrac += last.clip_fraction;
        ++minibatches;
        Matrix d_logits = Matrix::Zero(b, 2);
        head.add_gradient(last.d_log_probs, last.d_entropies, d_logits);
        policy.zero_grad();
        policy.backward(d_logits);
        value.zero_grad();
        value.backward(last.d_values);
        gea::average_gradients<float>(comm, {&policy.gradients(), &value.gradients()}, double(b));
        gea::clip_grad_norm({&policy.gradients(), &value.gradients()}, kMaxGradNorm);  // joint, as torch over all parameters
        policy_opt.step(policy.parameters(), policy.gradients(), lr);
        value_opt.step(value.parameters(), value.gradients(), lr);
      }

    // The last 20 episodes of every rank.
    double window[3] = {std::accumulate(recent.begin(), recent.end(), 0.0), double(recent.size()), double(episodes)};
    if (ranks > 1) comm.all_reduce_sum(window, 3);
    const double mean = window[1] == 0 ? 0.0 : window[0] / window[1];
    result.best_mean = std::max(result.best_mean, mean);
    const bool full_window = window[1] == double(kWindow * ranks);
    if (ranks > 1 && update % 10 == 0)
      gea::check_replicas<float>(comm, {&policy.parameters(), &value.parameters()}, "agent", update);
    result.curve.push_back({result.steps, mean, kl / minibatches, clipfrac / minibatches,
                            gea::explained_variance(values, adv.returns), seconds(), long(window[2])});
    if (full_window && mean >= kBar && !result.reached) {
      result.reached = true;
      result.steps_to_bar = result.steps;
    }
    if (root && (update % 10 == 0 || (result.reached && cfg.stop_at_bar)))
      std::printf("seed %llu  steps %7ld  episodes %5ld  mean return (last %d) %6.1f  kl %.4f  clip %.3f  ev %5.2f  %5.1f s\n",
                  static_cast<unsigned long long>(seed), result.steps, long(window[2]), kWindow, mean,
                  result.curve.back().approx_kl, result.curve.back().clip_fraction,
                  result.curve.back().explained_variance, seconds());
    if (result.reached && cfg.stop_at_bar) break;
  }
  result.seconds = seconds();
  return result;
}

Config parse(int argc, char** argv) {
  Config cfg;
  std::string seeds = "0,1,2";
  gea_example::Args args("ppo_cartpole", "PPO on CartPole-v1 with gea's RL pieces; exit status 0 when every seed\n"
                                         "reaches a mean return of 475 over its last 20 episodes.");
  args.option("--seeds", seeds, "comma-separated seeds")
      .option("--max-steps", cfg.max_steps, "environment steps per seed", long(kEnvs * kSteps))
      .flag("--stop-at-bar", cfg.stop_at_bar, "stop a seed once it reaches the bar")
      .option("--csv", cfg.csv, "learning curve to write");
  args.parse(argc, argv);
  cfg.seeds.clear();
  std::size_t at = 0;
  while (at <= seeds.size()) {
    const std::size_t comma = std::min(seeds.find(',', at), seeds.size());
    const std::string item = seeds.substr(at, comma - at);
    std::uint64_t v = 0;
    const auto [ptr, ec] = std::from_chars(item.data(), item.data() + item.size(), v);
    if (item.empty() || ec != std::errc() || ptr != item.data() + item.size())
      args.bad("--seeds: expected non-negative integers separated by commas, got '" + seeds + "'");
    cfg.seeds.push_back(v);
    at = comma + 1;
  }
  return cfg;
}

}  // namespace

int main(int argc, char** argv) {
  const Config cfg = parse(argc, argv);
  return gea_example::launch(argc, argv, [&](gea::Communicator& comm) {
    const bool root = comm.is_root();
    std::ofstream csv;
    if (root) {
      csv.open(cfg.csv);
      if (!csv) {
        std::fprintf(stderr, "error: cannot write %s\n", cfg.csv.c_str());
        comm.abort(gea_example::exit_failure, "cannot write " + cfg.csv);
      }
      csv << "seed,steps,episodes,mean_return_last20,approx_kl_k3,clip_fraction,explained_variance,seconds\n";
    }
    bool all = true;
    std::vector<RunResult> results;
    for (const auto seed : cfg.seeds) {
      results.push_back(train(seed, cfg, comm));
      if (root)
        for (const auto& p : results.back().curve)
          csv << seed << ',' << p.steps << ',' << p.episodes << ',' << p.mean_return << ',' << p.approx_kl << ','
              << p.clip_fraction << ',' << p.explained_variance << ',' << p.seconds << '\n';
      all = all && results.back().reached;
    }
    if (!root) return all ? 0 : gea_example::exit_failure;
    if (comm.size() > 1) std::printf("\n%d processes of %d environments each\n", comm.size(), kEnvs);
    std::printf("\n| seed | reached %.0f | env steps to the bar | best mean (last %d) | steps run | wall time (s) |\n",
                kBar, kWindow);
    std::printf("|---:|:---:|---:|---:|---:|---:|\n");
    for (std::size_t i = 0; i < results.size(); ++i) {
      const auto& r = results[i];
      std::printf("| %llu | %s | %ld | %.1f | %ld | %.1f |\n", static_cast<unsigned long long>(cfg.seeds[i]),
                  r.reached ? "yes" : "no", r.steps_to_bar, r.best_mean, r.steps, r.seconds);
    }
    std::printf("learning curve written to %s\n", cfg.csv.c_str());
    if (!all) {
      std::fprintf(stderr, "error: not every seed reached a mean return of %.0f\n", kBar);
      return gea_example::exit_failure;
    }
    return 0;
  });
}
