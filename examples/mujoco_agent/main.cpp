// GEA's two-stage recipe on a MuJoCo arm, end to end on a CPU: a scripted
// expert's demonstrations -> the action tokenizer (residual VQ) -> a token
// policy trained with the masked cross-entropy (SFT) -> PPO over the same
// tokens with constrained decoding, GAE, a PopArt value head and the SFT term
// at weight 0.1 (GEA's objective) -> success rates with Wilson intervals.
//
// The task (written here in MJCF, gea's choice): a planar 3-link arm with a
// one-finger gripper. Each episode draws a random arm pose and a random goal
// in the arm's reach; success is the fingertip within 2 cm of the goal with
// the gripper closed, within 80 control steps of 0.05 s. Actions are 4-d, as
// Meta-World's: three joint velocities in [-1, 1] (x 2 rad/s) and the gripper
// (+1 open, -1 close). Observations are the simulator's state.
//
//   mujoco_agent                       the full pipeline (default settings, a few minutes on 2 cores)
//   mujoco_agent --quick               the reduced configuration CI runs
//   mujoco_agent --eval out/ppo.safetensors   evaluate a saved policy
//   mujoco_agent --help                every option with its default
//
// Exit status 0 when every stage did what it claims (see --help: the checks).
#include <gea/rl.hpp>
#include <gea/eval/scores.hpp>
#include <gea/tokenizer.hpp>
#include <mujoco/mujoco.h>

#include <Eigen/LU>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <vector>

#include "args.hpp"
#include "progress.hpp"


namespace {

using Matrix = gea::RowMatrix<float>;
using gea::Index;
namespace fs = std::filesystem;

// ---------------------------------------------------------------------------
// The simulator

// Joint damping and armature keep the velocity servos stable at dt = 5 ms;
// geoms do not collide (the arm moves in the plane, the links may overlap).
constexpr const char* kArmXml = R"(<mujoco model="gea_planar_reach">
  <compiler angle="radian"/>
  <option timestep="0.005" gravity="0 0 -9.81"/>
  <default>
    <joint damping="0.05" armature="0.01"/>
    <geom contype="0" conaffinity="0" rgba="0.7 0.7 0.8 1"/>
  </default>
  <worldbody>
    <geom type="plane" size="0.4 0.4 0.01" pos="0 0 -0.02" rgba="0.9 0.9 0.9 1"/>
    <body name="upper" pos="0 0 0">
      <joint name="shoulder" type="hinge" axis="0 0 1"/>
      <geom type="capsule" fromto="0 0 0 0.12 0 0" size="0.01" mass="0.1"/>
      <body name="fore" pos="0.12 0 0">
        <joint name="elbow" type="hinge" axis="0 0 1" limited="true" range="-2.6 2.6"/>
        <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.01" mass="0.08"/>
        <body name="hand" pos="0.1 0 0">
          <joint name="wrist" type="hinge" axis="0 0 1" limited="true" range="-2.6 2.6"/>
          <geom type="capsule" fromto="0 0 0 0.06 0 0" size="0.008" mass="0.05"/>
          <geom type="box" size="0.012 0.003 0.008" pos="0.07 -0.012 0" mass="0.01"/>
          <site name="tip" pos="0.08 0 0" size="0.005" rgba="1 0 0 1"/>
          <body name="finger" pos="0.07 0 0">
            <joint name="grip" type="slide" axis="0 1 0" limited="true" range="0 0.02"/>
            <geom type="box" size="0.012 0.003 0.008" pos="0 0.003 0" mass="0.01"/>
          </body>
        </body>
      </body>
    </body>
    <body name="goal" mocap="true" pos="0.2 0 0">
      <site name="goal" size="0.02" rgba="0 0.8 0 0.4"/>
    </body>
  </worldbody>
  <actuator>
    <velocity name="shoulder" joint="shoulder" kv="0.5" ctrllimited="true" ctrlrange="-2 2"/>
    <velocity name="elbow" joint="elbow" kv="0.3" ctrllimited="true" ctrlrange="-2 2"/>
    <velocity name="wrist" joint="wrist" kv="0.2" ctrllimited="true" ctrlrange="-2 2"/>
    <position name="grip" joint="grip" kp="5" ctrllimited="true" ctrlrange="0 0.02"/>
  </actuator>
</mujoco>
)";

constexpr int kActionDim = 4, kObsDim = 16, kMaxSteps = 80, kFrameSkip = 10;
constexpr double kMaxJointSpeed = 2.0, kSuccessRadius = 0.02, kClosedBelow = 0.004, kGripOpen = 0.02;
constexpr double kPi = 3.14159265358979323846;
constexpr double kSuccessBonus = 5.0, kGoalMinRadius = 0.10, kGoalMaxRadius = 0.27;
const char* const kEmbodiment = "planar_arm";

// The model, loaded once from the string through MuJoCo's virtual file system.
std::shared_ptr<const mjModel> load_arm_model() {
  mjVFS vfs;
  mj_defaultVFS(&vfs);
  const int size = int(std::strlen(kArmXml));
  if (mj_makeEmptyFileVFS(&vfs, "arm.xml", size) != 0) throw gea::io_error("mujoco_agent: cannot create the MJCF in MuJoCo's VFS");
  std::memcpy(vfs.filedata[mj_findFileVFS(&vfs, "arm.xml")], kArmXml, std::size_t(size));
  char error[1000] = "";
  mjModel* m = mj_loadXML("arm.xml", &vfs, error, sizeof error);
  mj_deleteVFS(&vfs);
  if (!m) throw gea::format_error(std::string("mujoco_agent: MuJoCo rejected the arm's MJCF: ") + error);
  return std::shared_ptr<const mjModel>(m, [](const mjModel* p) { mj_deleteModel(const_cast<mjModel*>(p)); });
}

class ReachEnv {
 public:
  struct Outcome {
    float reward;
    bool success, truncated;
  };

  explicit ReachEnv(std::shared_ptr<const mjModel> model, std::uint64_t seed = 0)
      : model_(std::move(model)), data_(mj_makeData(model_.get()), mj_deleteData), rng_(seed) {
    tip_ = mj_name2id(model_.get(), mjOBJ_SITE, "tip");
    const int goal_body = mj_name2id(model_.get(), mjOBJ_BODY, "goal");
    mocap_ = model_->body_mocapid[goal_body];
    reset();
  }

  /// A new episode from the environment's own generator.
  void reset() { reset_from(rng_); }
  /// A new episode fixed by `seed` alone (held-out evaluation episodes).
  void reset(std::uint64_t seed) {
    gea::Rng rng(seed);
    reset_from(rng);
  }

  const double* tip() const { return data_->site_xpos + 3 * tip_; }
  const double* goal() const { return goal_; }
  double distance() const { return std::hypot(goal_[0] - tip()[0], goal_[1] - tip()[1]); }
  bool gripper_closed() const { return data_->qpos[3] < kClosedBelow; }
  const mjModel* model() const { return model_.get(); }
  const mjData* data() const { return data_.get(); }
  int steps() const { return steps_; }

  /// The state the policy sees (gea's choice of features and scales).
  void observe(float* o) const {
    const mjData* d = data_.get();
    for (int j = 0; j < 3; ++j) {
      o[2 * j] = float(std::cos(d->qpos[j]));
      o[2 * j + 1] = float(std::sin(d->qpos[j]));
      o[6 + j] = float(d->qvel[j] / kMaxJointSpeed);
    }
    o[9] = float(tip()[0] / 0.3), o[10] = float(tip()[1] / 0.3);
    o[11] = float(goal_[0] / 0.3), o[12] = float(goal_[1] / 0.3);
    o[13] = float((goal_[0] - tip()[0]) / 0.1), o[14] = float((goal_[1] - tip()[1]) / 0.1);
    o[15] = float(d->qpos[3] / kGripOpen);
  }

  /// One control step of kFrameSkip physics steps. Reward (gea's choice): ten
  /// times the progress towards the goal in metres, plus 5 on success, which
  /// ends the episode; the episode is truncated after kMaxSteps steps.
  Outcome step(const float* action) {
    mjData* d = data_.get();
    for (int j = 0; j < 3; ++j) d->ctrl[j] = kMaxJointSpeed * std::clamp(double(action[j]), -1.0, 1.0);
    d->ctrl[3] = action[3] >= 0.0f ? kGripOpen : 0.0;
    const double before = distance();
    for (int k = 0; k < kFrameSkip; ++k) mj_step(model_.get(), d);
    ++steps_;
    const double after = distance();
    const bool success = after < kSuccessRadius && gripper_closed();
    return {float(10.0 * (before - after) + (success ? kSuccessBonus : 0.0)), success, !success && steps_ >= kMaxSteps};
  }

 private:
  void reset_from(gea::Rng& rng) {
    mjData* d = data_.get();
    mj_resetData(model_.get(), d);
    d->qpos[0] = rng.uniform(-kPi, kPi);
    d->qpos[1] = rng.uniform(-2.2, 2.2);
    d->qpos[2] = rng.uniform(-2.2, 2.2);
    d->qpos[3] = kGripOpen;
    d->ctrl[3] = kGripOpen;
    const double r = std::sqrt(rng.uniform(kGoalMinRadius * kGoalMinRadius, kGoalMaxRadius * kGoalMaxRadius));
    const double a = rng.uniform(-kPi, kPi);
    goal_[0] = r * std::cos(a), goal_[1] = r * std::sin(a), goal_[2] = 0.0;
    for (int k = 0; k < 3; ++k) d->mocap_pos[3 * mocap_ + k] = goal_[k];
    mj_forward(model_.get(), d);
    steps_ = 0;
  }

  std::shared_ptr<const mjModel> model_;
  std::unique_ptr<mjData, void (*)(mjData*)> data_;
  gea::Rng rng_;
  int tip_ = 0, mocap_ = 0, steps_ = 0;
  double goal_[3]{};
};

// The scripted expert: damped least squares on the fingertip's Jacobian,
// v = gain (goal - tip) capped at 0.4 m/s, a null-space pull of the elbow and
// wrist towards straight, joint speeds scaled into range; the gripper closes
// within 1.5 cm of the goal. Deterministic: the demonstrations add noise to
// what is executed, not to what is recorded.
class Expert {
 public:
  void act(const ReachEnv& env, float* action) const {
    const mjModel* m = env.model();
    double jacp[3 * 4];
    mj_jacSite(m, env.data(), jacp, nullptr, mj_name2id(m, mjOBJ_SITE, "tip"));
    Eigen::Matrix<double, 2, 3> J;
    for (int r = 0; r < 2; ++r)
      for (int c = 0; c < 3; ++c) J(r, c) = jacp[r * m->nv + c];
    Eigen::Vector2d v(env.goal()[0] - env.tip()[0], env.goal()[1] - env.tip()[1]);
    v *= 6.0;
    if (v.norm() > 0.4) v *= 0.4 / v.norm();
    const Eigen::Matrix2d JJt = J * J.transpose() + 0.05 * 0.05 * Eigen::Matrix2d::Identity();
    const Eigen::Matrix<double, 3, 2> pinv = J.transpose() * JJt.inverse();
    // In the null space of the task, fold the elbow and wrist back towards
    // straight: a Jacobian controller alone gets stuck at the joint limits.
    const Eigen::Vector3d centre(0.0, -env.data()->qpos[1], -env.data()->qpos[2]);
    Eigen::Vector3d dq = pinv * v + 1.5 * (Eigen::Matrix3d::Identity() - pinv * J) * centre;
    const double peak = dq.cwiseAbs().maxCoeff();
    if (peak > kMaxJointSpeed) dq *= kMaxJointSpeed / peak;
    for (int j = 0; j < 3; ++j)
      action[j] = float(std::clamp(dq(j) / kMaxJointSpeed, -1.0, 1.0));
    action[3] = env.distance() < 0.015 ? -1.0f : 1.0f;
  }
};

// ---------------------------------------------------------------------------
// Options

struct Options {
  std::string out = "mujoco_agent_out";
  std::string eval_checkpoint;
  std::uint64_t seed = 0;
  long demos = 150;            // expert episodes for the tokenizer and SFT
  double expert_noise = 0.5;   // std of the noise on the demos' executed joint commands
  long tok_steps = 3000, tok_batch = 256, tok_hidden = 128, tok_latent = 16, tok_codes = 64;
  double tok_lr = 2e-3, dead_code_threshold = 0.05, ema_decay = 0.99;
  long tok_reinit_at = 0;  // k-means re-initialisation of the codebooks after this many updates; 0 = never
  long policy_hidden = 256, sft_steps = 4000, sft_batch = 256;
  double sft_lr = 3e-3;
  long ppo_updates = 300, envs = 16, rollout = 64, value_warmup = 5;
  double ppo_lr = 3e-4, value_lr = 1e-3, gamma = 0.99, lambda = 0.95, sft_weight = gea::SftLoss::gea_weight;
  long eval_episodes = 200, eval_parallel = 50;
  bool plots = true;
  bool tokenizer_only = false;  // stop after stage 1 (the codebook-collapse study)
  // The checks behind the exit status.
  double max_val_mse = 0.01, max_tokenizer_drop = 5.0, min_sft = 40.0;
};

void quick_preset(Options& o) {
  o.demos = 120, o.tok_steps = 1000, o.tok_hidden = 64, o.tok_codes = 32;
  o.policy_hidden = 128, o.sft_steps = 3000, o.sft_batch = 128, o.ppo_updates = 100, o.envs = 12;
  o.eval_episodes = 200, o.plots = false, o.min_sft = 20.0;
}

// ---------------------------------------------------------------------------
// Timing, CSV, plots

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

std::string format(const char* fmt, double a, double b = 0, double c = 0, double d = 0) {
  char buf[256];
  std::snprintf(buf, sizeof buf, fmt, a, b, c, d);
  return buf;
}

// gnuplot from Debian's gnuplot-nox (its libgd png terminal: small palette
// PNGs), fed a script on its standard input;
// skipped with a note when it is not installed.
void plot(const fs::path& png, const fs::path& csv, const std::string& title,
          const std::vector<std::pair<int, std::string>>& columns, const std::string& xlabel) {
  if (std::system("command -v gnuplot > /dev/null 2>&1") != 0) {
    std::printf("gnuplot not found: %s not drawn\n", png.string().c_str());
    return;
  }
  FILE* gp = popen("gnuplot", "w");
  if (!gp) return;
  const int n = int(columns.size()), cols = n > 3 ? 3 : n, rows = (n + cols - 1) / cols;
  std::fprintf(gp, "set terminal png size %d,%d font ',9'\nset output '%s'\nset datafile separator ','\n",
               330 * cols, 220 * rows + 30, png.string().c_str());
  std::fprintf(gp, "set multiplot layout %d,%d title '%s'\nset key off\nset grid\nset xlabel '%s'\n", rows, cols,
               title.c_str(), xlabel.c_str());
  for (const auto& [col, name] : columns)
    std::fprintf(gp, "set title '%s'\nplot '%s' every ::1 using 1:%d with lines lw 1.5\n", name.c_str(),
                 csv.string().c_str(), col);
  std::fprintf(gp, "unset multiplot\n");
  if (pclose(gp) == 0) std::printf("plot written to %s\n", png.string().c_str());
}

// ---------------------------------------------------------------------------
// Demonstrations

struct Demos {
  Matrix obs, actions;  // one row per control step
  long episodes = 0, successes = 0;
};

// DART-style (Laskey et al. 2017, gea's choice): the executed joint commands
// carry Gaussian noise of std `noise`, so that the demos visit the states a
// learned policy drifts into; the recorded action is the expert's own.
Demos collect_demos(const std::shared_ptr<const mjModel>& model, const Expert& expert, double noise, long episodes,
                    std::uint64_t seed) {
  Demos demos;
  std::vector<float> obs, act;
  ReachEnv env(model);
  gea::Rng rng(seed * 7 + 5);
  float o[kObsDim], a[kActionDim], executed[kActionDim];
  gea_example::Progress bar("demos", episodes);
  for (long ep = 0; ep < episodes; ++ep) {
    env.reset(seed * 1000003 + std::uint64_t(ep));
    for (;;) {
      env.observe(o);
      expert.act(env, a);
      obs.insert(obs.end(), o, o + kObsDim);
      act.insert(act.end(), a, a + kActionDim);
      for (int j = 0; j < kActionDim; ++j) executed[j] = j < 3 ? a[j] + float(rng.normal(0.0, noise)) : a[j];
      const auto out = env.step(executed);
      if (out.success) ++demos.successes;
      if (out.success || out.truncated) break;
    }
    bar.update(ep + 1);
  }
  demos.episodes = episodes;
  const Index n = Index(obs.size() / kObsDim);
  demos.obs = Eigen::Map<const Matrix>(obs.data(), n, kObsDim);
  demos.actions = Eigen::Map<const Matrix>(act.data(), n, kActionDim);
  return demos;
}

// ---------------------------------------------------------------------------
// The token policy: one MLP reads [state | token position one-hot | the
// previous token's code one-hot] and gives logits over the action-token ids,
// so the second token is predicted conditioned on the first, as an LLM
// decodes them (gea's choice of a small network in place of the LLM).

class TokenPolicy {
 public:
  TokenPolicy(const gea::TokenMap& map, Index hidden, std::uint64_t seed)
      : map_(map), head_(map.offset) {
    for (std::int32_t q = 0; q < map.levels; ++q) allowed_.add_level(map, q);
    vocab_ = map.id_count();
    net_ = gea::Mlp({input_dim(), hidden, hidden, vocab_}, gea::Activation::relu, seed);
    net_.weight(2) *= 0.1f;  // start near uniform over the allowed ids
  }

  Index levels() const { return map_.levels; }
  Index codes() const { return map_.codebook_size; }
  Index vocab() const { return vocab_; }
  Index input_dim() const { return kObsDim + levels() + codes(); }
  gea::Mlp& net() { return net_; }
  const gea::AllowedTokens& allowed() const { return allowed_; }
  gea::TokenPolicyHead& head() { return head_; }

  /// Rows for token position q of each observation; prev holds the previous
  /// position's ids (unused at q = 0).
  void rows_at(const Matrix& obs, Index q, const gea::IndexMatrix& prev, Matrix& rows) const {
    rows.setZero(obs.rows(), input_dim());
    rows.leftCols(kObsDim) = obs;
    for (Index i = 0; i < obs.rows(); ++i) {
      rows(i, kObsDim + q) = 1.0f;
      if (q > 0) rows(i, kObsDim + levels() + code_of(prev(i, q - 1), q - 1)) = 1.0f;
    }
  }

  /// Teacher-forced rows of N steps (N Q rows, step-major) for the given ids,
  /// with the allowed set of each row.
  void teacher_rows(const Matrix& obs, const gea::IndexMatrix& ids, Matrix& rows, std::vector<std::int32_t>& sets) const {
    const Index n = obs.rows(), q_levels = levels();
    rows.setZero(n * q_levels, input_dim());
    sets.resize(std::size_t(n * q_levels));
    for (Index i = 0; i < n; ++i)
      for (Index q = 0; q < q_levels; ++q) {
        const Index r = i * q_levels + q;
        rows.row(r).head(kObsDim) = obs.row(i);
        rows(r, kObsDim + q) = 1.0f;
        if (q > 0) rows(r, kObsDim + levels() + code_of(ids(i, q - 1), q - 1)) = 1.0f;
        sets[std::size_t(r)] = std::int32_t(q);
      }
  }

  /// Decodes one action per observation token by token (sampled, or greedy
  /// for evaluation), constrained to each position's allowed ids; returns
  /// N x Q ids and, in log_probs, each step's summed token log-probs.
  const gea::IndexMatrix& act(const Matrix& obs, bool greedy, gea::Rng& rng, gea::Vector<float>* log_probs = nullptr) {
    ids_.resize(obs.rows(), levels());
    if (log_probs) log_probs->setZero(obs.rows());
    for (Index q = 0; q < levels(); ++q) {
      rows_at(obs, q, ids_, rows_);
      const Matrix& logits = net_.forward(rows_);
      const gea::TokenIdVector& t = greedy ? head_.greedy(logits, allowed_, std::int32_t(q))
                                      : head_.sample(logits, allowed_, std::int32_t(q), rng);
      ids_.col(q) = t;
      if (log_probs) *log_probs += head_.log_probs();
    }
    return ids_;
  }

  void save(gea::SafetensorsWriter& w, const std::string& prefix) const { save_mlp(w, prefix, net_); }

  static void save_mlp(gea::SafetensorsWriter& w, const std::string& prefix, const gea::Mlp& mlp) {
    for (Index l = 0; l < mlp.num_layers(); ++l) {
      w.add(prefix + ".layers." + std::to_string(l) + ".weight", mlp.weight(l));
      w.add_vector(prefix + ".layers." + std::to_string(l) + ".bias", mlp.bias(l));
    }
  }
  static gea::Mlp load_mlp(const gea::SafetensorsFile& f, const std::string& prefix, gea::Activation act) {
    std::vector<Index> widths;
    for (Index l = 0; f.contains(prefix + ".layers." + std::to_string(l) + ".weight"); ++l) {
      const Matrix w = f.matrix<float>(prefix + ".layers." + std::to_string(l) + ".weight");
      if (l == 0) widths.push_back(w.cols());
      if (w.cols() != widths.back())
        throw gea::format_error("mujoco_agent --eval: " + prefix + " layer " + std::to_string(l) + " takes " +
                                std::to_string(w.cols()) + " inputs, the layer before gives " + std::to_string(widths.back()));
      widths.push_back(w.rows());
    }
    if (widths.size() < 2) throw gea::format_error("mujoco_agent --eval: the checkpoint has no tensors '" + prefix + ".layers.*'");
    gea::Mlp mlp(widths, act, 0);
    for (Index l = 0; l < mlp.num_layers(); ++l) {
      mlp.weight(l) = f.matrix<float>(prefix + ".layers." + std::to_string(l) + ".weight");
      mlp.bias(l) = f.vector<float>(prefix + ".layers." + std::to_string(l) + ".bias", widths[std::size_t(l) + 1]);
    }
    return mlp;
  }
  void load(const gea::SafetensorsFile& f, const std::string& prefix) {
    gea::Mlp mlp = load_mlp(f, prefix, gea::Activation::relu);
    if (mlp.widths().front() != input_dim() || mlp.widths().back() != vocab_)
      throw gea::shape_error("mujoco_agent --eval: the policy maps " + std::to_string(mlp.widths().front()) + " inputs to " +
                             std::to_string(mlp.widths().back()) + " logits; this tokenizer needs " +
                             std::to_string(input_dim()) + " to " + std::to_string(vocab_));
    net_ = std::move(mlp);
  }

 private:
  Index code_of(std::int32_t id, Index q) const { return Index(id - map_.id(std::int32_t(q), 0)); }

  gea::TokenMap map_;
  gea::AllowedTokens allowed_;
  gea::TokenPolicyHead head_;
  gea::Mlp net_;
  Index vocab_ = 0;
  Matrix rows_;
  gea::IndexMatrix ids_;
};

// ---------------------------------------------------------------------------
// Evaluation: held-out episodes (seeds disjoint from the demos' and PPO's),
// `parallel` environments at a time.

template <class Actor>
void evaluate(const std::shared_ptr<const mjModel>& model, const std::string& name, long episodes, long parallel,
              gea::BenchmarkEvaluation& table, Actor actor) {
  const long p = std::min(parallel, episodes);
  std::vector<ReachEnv> envs;
  for (long e = 0; e < p; ++e) envs.emplace_back(model);
  std::vector<long> episode(std::size_t(p), -1);
  long next = 0, done = 0;
  auto start = [&](long e) {
    episode[std::size_t(e)] = next < episodes ? next++ : -1;
    if (episode[std::size_t(e)] >= 0) envs[std::size_t(e)].reset(0xE7A1ull * 1000003 + std::uint64_t(episode[std::size_t(e)]));
  };
  for (long e = 0; e < p; ++e) start(e);
  Matrix obs(p, kObsDim), actions(p, kActionDim);
  gea_example::Progress bar(name.substr(0, 10), episodes);
  while (done < episodes) {
    for (long e = 0; e < p; ++e) envs[std::size_t(e)].observe(&obs(e, 0));
    actor(envs, obs, actions);
    for (long e = 0; e < p; ++e) {
      if (episode[std::size_t(e)] < 0) continue;
      const auto out = envs[std::size_t(e)].step(&actions(e, 0));
      if (out.success || out.truncated) {
        table.add_success(name, out.success);
        bar.update(++done);
        start(e);
      }
    }
  }
}

/// | policy | success (%) | 95% CI (%) | episodes |, one row per policy.
std::string success_table(const gea::BenchmarkEvaluation& eval) {
  std::string s = "| policy | success (%) | Wilson 95% CI (%) | episodes |\n|---|---:|---|---:|\n";
  for (const auto& t : eval.tasks())
    s += "| " + t.name + " | " + format("%.1f", 100 * t.score) + " | " +
         format("[%.1f, %.1f]", 100 * t.ci95.low, 100 * t.ci95.high) + " | " + std::to_string(t.episodes) + " |\n";
  return s;
}

gea::BenchmarkEvaluation::Task task_of(const gea::BenchmarkEvaluation& eval, const std::string& name) {
  for (const auto& t : eval.tasks())
    if (t.name == name) return t;
  throw gea::value_error("mujoco_agent: no evaluation of " + name);
}

// ---------------------------------------------------------------------------
// Checkpoints: the policy (and value head) with what --eval needs in the metadata.

void save_policy(const fs::path& path, TokenPolicy& policy, const gea::Mlp* value, const gea::PopArt* popart,
                 const std::string& stage) {
  gea::SafetensorsWriter w;
  policy.save(w, "policy");
  nlohmann::json meta = {{"stage", stage}, {"tokenizer", "tokenizer.safetensors"}, {"obs_dim", kObsDim},
                         {"embodiment", kEmbodiment}};
  if (value) {
    TokenPolicy::save_mlp(w, "value", *value);
    meta["popart_mean"] = popart->mean();
    meta["popart_std"] = popart->stddev();
  }
  w.set_metadata("gea.mujoco_agent", meta.dump());
  w.save(path.string());
  std::printf("checkpoint written to %s\n", path.string().c_str());
}

// ---------------------------------------------------------------------------
// Stage 2: SFT on the demos' token ids.

struct TokenData {
  Matrix obs;
  gea::IndexMatrix ids;
};

struct SftBatch {
  Matrix obs, rows;
  gea::IndexMatrix ids;
  gea::TokenIdVector labels;
  std::vector<std::int32_t> sets;
};

void draw_sft_batch(const TokenData& data, const TokenPolicy& policy, Index b, gea::Rng& rng, SftBatch& out) {
  out.obs.resize(b, kObsDim);
  out.ids.resize(b, policy.levels());
  for (Index i = 0; i < b; ++i) {
    const auto r = Index(rng.below(std::uint64_t(data.obs.rows())));
    out.obs.row(i) = data.obs.row(r);
    out.ids.row(i) = data.ids.row(r);
  }
  policy.teacher_rows(out.obs, out.ids, out.rows, out.sets);
  out.labels = Eigen::Map<const gea::TokenIdVector>(out.ids.data(), out.ids.size());  // step-major, as the rows
}

void train_sft(TokenPolicy& policy, const TokenData& data, const Options& o, const fs::path& out_dir) {
  gea::AdamWOptions adam;
  adam.weight_decay = 0.0;  // gea's choice for the small policy
  gea::AdamW opt(policy.net().num_parameters(), adam);
  const gea::CosineWarmupSchedule schedule{o.sft_lr, o.sft_steps / 20, o.sft_steps};
  gea::SftLoss sft(policy.head().first_id());
  gea::Rng rng(o.seed * 11 + 3);
  SftBatch batch;
  std::ofstream csv(out_dir / "sft_curve.csv");
  csv << "step,loss,token_accuracy,lr\n";
  gea_example::Progress bar("SFT", o.sft_steps);
  for (long s = 0; s < o.sft_steps; ++s) {
    draw_sft_batch(data, policy, o.sft_batch, rng, batch);
    policy.net().zero_grad();
    const Matrix& logits = policy.net().forward(batch.rows);
    const double loss = sft.forward(logits, batch.labels);
    long correct = 0;
    for (Index r = 0; r < logits.rows(); ++r) {
      Index best;
      logits.row(r).maxCoeff(&best);
      correct += batch.labels(r) - policy.head().first_id() == best;
    }
    Matrix d_logits = Matrix::Zero(logits.rows(), logits.cols());
    sft.add_gradient(d_logits);
    policy.net().backward(d_logits);
    gea::clip_grad_norm<float>(policy.net().gradients(), 1.0);
    opt.step(policy.net().parameters(), policy.net().gradients(), schedule.lr(s));
    const double acc = double(correct) / double(logits.rows());
    csv << s << ',' << loss << ',' << acc << ',' << schedule.lr(s) << '\n';
    bar.update(s + 1, format("loss %.3f  token acc %.3f", loss, acc));
  }
}

// ---------------------------------------------------------------------------
// Stage 3: PPO over the tokens.

struct PpoCurvePoint {
  long update, env_steps, episodes;
  double success, mean_return, policy_loss, value_loss, sft_loss, entropy, kl, clip_fraction, explained_variance;
};

void train_ppo(TokenPolicy& policy, gea::Mlp& value, gea::PopArt& popart, gea::ActionTokenizer& tok,
               const TokenData& demo_tokens, const std::shared_ptr<const mjModel>& model, const Options& o,
               const fs::path& out_dir) {
  const Index E = o.envs, T = o.rollout, Q = policy.levels(), n = T * E;
  std::vector<ReachEnv> envs;
  for (Index e = 0; e < E; ++e) envs.emplace_back(model, o.seed * 7919 + 101 + std::uint64_t(e));
  gea::AdamWOptions adam;
  adam.weight_decay = 0.0;  // GEA: AdamW without a schedule; no decay here (gea's choice)
  adam.eps = 1e-5;
  gea::AdamW policy_opt(policy.net().num_parameters(), adam), value_opt(value.num_parameters(), adam);
  gea::PpoOptions ppo;  // clip 0.2 (GEA)
  const gea::MinibatchSampler sampler(T, E, {2, 6, gea::MinibatchOver::samples});  // GEA: 2 epochs x 6
  gea::Rng shuffle_rng(o.seed * 13 + 1);
  gea::SftLoss sft(policy.head().first_id());
  gea::Rng rng(o.seed * 17 + 9);

  Matrix obs(n, kObsDim), rewards(T, E), values(T, E), next_values(T, E), logp_old(T, E);
  gea::StepFlagMatrix terminated(T, E), truncated(T, E);
  gea::IndexMatrix ids(n, Q);
  Matrix current(E, kObsDim), next_obs(E, kObsDim), actions(E, kActionDim);
  gea::Vector<float> logp;
  std::vector<float> episode_return(std::size_t(E), 0.0f);
  std::ofstream csv(out_dir / "ppo_curve.csv");
  csv << "update,env_steps,episodes,success_rate,mean_return,policy_loss,value_loss,sft_loss,entropy,approx_kl,"
         "clip_fraction,explained_variance\n";
  long episodes = 0;
  gea_example::Progress bar("PPO", o.ppo_updates);
  Matrix rows;
  std::vector<std::int32_t> sets;
  SftBatch demo;
  gea::Vector<float> step_log_probs, step_entropies;
  gea::PpoBatch batch;
  gea::PpoBatchBuffers buffers;
  gea::PpoResult r;
  gea::PpoLossWorkspace loss_workspace;
  for (long update = 0; update < o.ppo_updates; ++update) {
    long finished = 0, succeeded = 0;
    double returns_sum = 0;
    for (Index t = 0; t < T; ++t) {
      for (Index e = 0; e < E; ++e) envs[std::size_t(e)].observe(&current(e, 0));
      obs.middleRows(t * E, E) = current;
      const gea::IndexMatrix& a = policy.act(current, false, rng, &logp);
      ids.middleRows(t * E, E) = a;
      logp_old.row(t) = logp.transpose();
      actions = tok.decode(a, kEmbodiment);
      values.row(t) = popart.denormalize(value.forward(current).col(0)).transpose();
      for (Index e = 0; e < E; ++e) {
        ReachEnv& env = envs[std::size_t(e)];
        const auto out = env.step(&actions(e, 0));
        rewards(t, e) = out.reward;
        terminated(t, e) = out.success;
        truncated(t, e) = out.truncated;
        env.observe(&next_obs(e, 0));  // the final observation when the episode ends
        episode_return[std::size_t(e)] += out.reward;
        if (out.success || out.truncated) {
          ++finished, ++episodes;
          succeeded += out.success;
          returns_sum += episode_return[std::size_t(e)];
          episode_return[std::size_t(e)] = 0.0f;
          env.reset();
        }
      }
      next_values.row(t) = popart.denormalize(value.forward(next_obs).col(0)).transpose();
    }
    const auto adv = gea::gae(rewards, values, next_values, terminated, truncated, {o.gamma, o.lambda});
    const double ev = gea::explained_variance(values, adv.returns);  // T x E, both read row by row
    popart.update(adv.returns, value);  // the head now predicts the new normalised returns
    const gea::Vector<float> target = popart.normalize(adv.returns);  // flat t * E + e
    gea::PpoBatch rollout;
    rollout.advantages = adv.advantages;
    rollout.returns = target;
    rollout.old_log_probs = logp_old;

    const bool policy_frozen = update < o.value_warmup;  // gea's choice: fit the new value head first
    double pl = 0, vl = 0, sl = 0, ent = 0, kl = 0, cf = 0;
    int count = 0;
    for (int epoch = 0; epoch < 2; ++epoch)
      for (const auto& idx : sampler.next_epoch(shuffle_rng)) {
        const Index b = Index(idx.size());
        const Matrix x = obs(idx, Eigen::all);
        const gea::IndexMatrix a = ids(idx, Eigen::all);
        policy.teacher_rows(x, a, rows, sets);
        const Matrix& logits = policy.net().forward(rows);
        policy.head().evaluate(logits, policy.allowed(), gea::RowSets(sets),
                               Eigen::Map<const gea::TokenIdVector>(a.data(), a.size()));
        const gea::StepTokens steps = gea::StepTokens::uniform(b, Q);
        steps.sum_into(policy.head().log_probs(), step_log_probs);
        steps.sum_into(policy.head().entropies(), step_entropies);
        batch.log_probs = step_log_probs;
        batch.entropies = step_entropies;
        batch.values = value.forward(x).col(0);
        gea::gather_ppo_batch_into(rollout, idx, batch, buffers);
        gea::ppo_loss_into(batch, ppo, r, loss_workspace);
        value.zero_grad();
        value.backward(r.d_values);
        gea::clip_grad_norm<float>(value.gradients(), 0.5);
        value_opt.step(value.parameters(), value.gradients(), o.value_lr);
        pl += r.policy_loss, vl += r.value_loss, ent += r.entropy, kl += r.approx_kl_k3, cf += r.clip_fraction;
        ++count;
        if (policy_frozen) continue;
        Matrix d_logits = Matrix::Zero(logits.rows(), logits.cols());
        policy.head().add_gradient(steps, r.d_log_probs, r.d_entropies, d_logits);
        policy.net().zero_grad();
        policy.net().backward(d_logits);
        // GEA keeps the SFT loss during RL (weight 0.1), here on a batch of demos.
        draw_sft_batch(demo_tokens, policy, b, rng, demo);
        const Matrix& demo_logits = policy.net().forward(demo.rows);
        sl += sft.forward(demo_logits, demo.labels);
        Matrix d_demo = Matrix::Zero(demo_logits.rows(), demo_logits.cols());
        sft.add_gradient(d_demo, o.sft_weight);
        policy.net().backward(d_demo);
        gea::clip_grad_norm<float>(policy.net().gradients(), 0.5);
        policy_opt.step(policy.net().parameters(), policy.net().gradients(), o.ppo_lr);
      }
    const PpoCurvePoint p{update + 1, (update + 1) * n, episodes,
                          finished ? double(succeeded) / double(finished) : std::nan(""),
                          finished ? returns_sum / double(finished) : std::nan(""),
                          pl / count, vl / count, policy_frozen ? std::nan("") : sl / count, ent / count,
                          kl / count, cf / count, ev};
    csv << p.update << ',' << p.env_steps << ',' << p.episodes << ',' << p.success << ',' << p.mean_return << ','
        << p.policy_loss << ',' << p.value_loss << ',' << p.sft_loss << ',' << p.entropy << ',' << p.kl << ','
        << p.clip_fraction << ',' << p.explained_variance << '\n';
    bar.update(update + 1, format("success %.2f  return %.2f  kl %.4f  clip %.3f", p.success, p.mean_return, p.kl,
                                  p.clip_fraction));
  }
}

// ---------------------------------------------------------------------------

// Stage 1: the action tokenizer on the expert's actions.

struct TokenizerReport {
  double val_mse = 0, seconds = 0;
  std::vector<double> usage;  // fraction of each level's codes used on the validation actions
  Index tuples = 0;
  // The early collapse of per-batch perplexity (level 0): its first value, its
  // minimum over the first 200 updates and where, the first update after that
  // minimum where it is back above K/4, and the total restarts.
  double first_perplexity = 0, min_perplexity = 1e300;
  long min_at = -1, recovered_at = -1, restarts = 0;
};

TokenizerReport train_tokenizer(gea::ActionTokenizer& tok, const Matrix& train, const Matrix& val, const Options& o,
                                const fs::path& out_dir) {
  TokenizerReport rep;
  const auto t0 = std::chrono::steady_clock::now();
  gea::TokenizerTrainOptions opt;
  opt.peak_lr = o.tok_lr;
  opt.total_steps = o.tok_steps;
  tok.set_train_options(opt);
  gea::Rng rng(o.seed * 5 + 2);
  auto sample = [&](Index n) {
    gea::ActionBatch b;
    Matrix rows(n, kActionDim);
    for (Index i = 0; i < n; ++i) rows.row(i) = train.row(Index(rng.below(std::uint64_t(train.rows()))));
    b.add(kEmbodiment, rows);
    return b;
  };
  tok.init_codebooks(sample(std::max<Index>(4 * o.tok_codes, o.tok_batch)));
  std::ofstream csv(out_dir / "tokenizer_curve.csv");
  csv << "step,loss,reconstruction_mse,commitment_loss,perplexity_0,perplexity_1,usage_0,usage_1,distinct_tuples,"
         "restarted_codes\n";
  gea_example::Progress bar("tokenizer", o.tok_steps);
  for (long s = 0; s < o.tok_steps; ++s) {
    if (o.tok_reinit_at > 0 && s == o.tok_reinit_at) tok.init_codebooks(sample(std::max<Index>(4 * o.tok_codes, o.tok_batch)));
    const gea::TokenizerTrainStats st = tok.train_step(sample(o.tok_batch));
    const double ppl = st.levels[0].perplexity;
    if (s == 0) rep.first_perplexity = ppl;
    if (s < 200 && ppl < rep.min_perplexity) rep.min_perplexity = ppl, rep.min_at = s, rep.recovered_at = -1;
    if (rep.recovered_at < 0 && rep.min_at >= 0 && s > rep.min_at && ppl > double(o.tok_codes) / 4) rep.recovered_at = s;
    rep.restarts += long(st.restarted_codes);
    csv << s << ',' << st.loss << ',' << st.reconstruction_mse << ',' << st.commitment_loss;
    for (const auto& l : st.levels) csv << ',' << l.perplexity;
    for (const auto& l : st.levels) csv << ',' << l.usage;
    csv << ',' << st.distinct_tuples << ',' << st.restarted_codes << '\n';
    bar.update(s + 1, format("mse %.5f  perplexity %.1f %.1f", st.reconstruction_mse, st.levels[0].perplexity,
                             st.levels.size() > 1 ? st.levels[1].perplexity : 0.0));
  }
  gea::ActionBatch vb;
  vb.add(kEmbodiment, val);
  rep.val_mse = tok.validation_mse(vb).at(kEmbodiment);
  const gea::IndexMatrix codes = tok.encode_codes(val, kEmbodiment);
  std::set<std::pair<int, int>> tuples;
  for (Index q = 0; q < codes.cols(); ++q) {
    std::set<int> used(codes.col(q).data(), codes.col(q).data() + codes.rows());
    rep.usage.push_back(double(used.size()) / double(tok.config().rvq.codebook_size));
  }
  for (Index i = 0; i < codes.rows(); ++i) tuples.insert({codes(i, 0), codes.cols() > 1 ? codes(i, 1) : 0});
  rep.tuples = Index(tuples.size());
  tok.compile_detokenizer();  // decoding becomes a table lookup (K^2 rows)
  rep.seconds = seconds_since(t0);
  return rep;
}

double measure_latency_us(TokenPolicy& policy, gea::ActionTokenizer& tok, const Matrix& one_obs, int reps) {
  gea::Rng rng(1);
  double sink = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < reps; ++i) sink += double(tok.decode(policy.act(one_obs, true, rng), kEmbodiment)(0, 0));
  const double us = seconds_since(t0) / reps * 1e6;
  if (!std::isfinite(sink)) std::printf("(non-finite action during the latency run)\n");
  return us;
}

// ---------------------------------------------------------------------------
// Command line

Options parse(int argc, char** argv, bool& quick) {
  // --quick first, so that the other flags given with it override its preset.
  Options o;
  quick = false;
  for (int i = 1; i < argc; ++i)
    if (std::string(argv[i]) == "--quick") quick = true;
  if (quick) quick_preset(o);
  std::uint64_t seed = o.seed;
  bool no_plots = !o.plots, quick_flag = quick;
  gea_example::Args args("mujoco_agent",
                         "GEA's recipe on a MuJoCo arm: expert demos -> action tokenizer -> token-policy SFT -> PPO.\n"
                         "Exit status 1 when a check fails: the tokenizer's validation MSE and its cost in expert\n"
                         "success, the SFT floor, PPO above SFT (outside both Wilson intervals unless --quick).");
  args.option("--out", o.out, "output directory: CSV, plots, checkpoints")
      .option("--eval", o.eval_checkpoint, "evaluate a saved policy (DIR/sft.safetensors or DIR/ppo.safetensors) and exit")
      .flag("--quick", quick_flag, "the reduced configuration CI runs (other flags still apply)")
      .option("--seed", seed, "seed of every stage")
      .option("--demos", o.demos, "expert episodes", 1L)
      .option("--expert-noise", o.expert_noise, "std of the noise on the demos' executed joint commands", 0.0)
      .option("--tokenizer-steps", o.tok_steps, "tokenizer updates", 1L)
      .option("--tokenizer-batch", o.tok_batch, "actions per tokenizer update", 1L)
      .option("--tokenizer-lr", o.tok_lr, "tokenizer peak learning rate", 0.0)
      .option("--tokenizer-hidden", o.tok_hidden, "tokenizer MLP width", 1L)
      .option("--tokenizer-latent", o.tok_latent, "tokenizer latent and code dim", 1L)
      .option("--codes", o.tok_codes, "codes per codebook (2 codebooks)", 2L, 4096L)
      .option("--dead-code-threshold", o.dead_code_threshold, "EMA count below which a code restarts (0: never)", 0.0)
      .option("--ema-decay", o.ema_decay, "codebook EMA decay", 0.0, 0.999999)
      .option("--tokenizer-reinit-at", o.tok_reinit_at, "k-means re-initialisation of the codebooks at this update (0: never)", 0L)
      .option("--policy-hidden", o.policy_hidden, "token policy MLP width", 1L)
      .option("--sft-steps", o.sft_steps, "SFT updates", 1L)
      .option("--sft-batch", o.sft_batch, "steps per SFT update", 1L)
      .option("--sft-lr", o.sft_lr, "SFT peak learning rate", 0.0)
      .option("--ppo-updates", o.ppo_updates, "PPO rollouts and updates", 0L)
      .option("--envs", o.envs, "environments stepped in parallel", 1L)
      .option("--rollout", o.rollout, "steps per environment per rollout", 1L)
      .option("--value-warmup", o.value_warmup, "first updates that train the value head alone", 0L)
      .option("--ppo-lr", o.ppo_lr, "policy learning rate in PPO", 0.0)
      .option("--value-lr", o.value_lr, "value head learning rate", 0.0)
      .option("--gamma", o.gamma, "discount", 0.0, 1.0)
      .option("--lambda", o.lambda, "GAE lambda", 0.0, 1.0)
      .option("--sft-weight", o.sft_weight, "weight of the SFT term during PPO", 0.0)
      .option("--eval-episodes", o.eval_episodes, "held-out episodes per policy", 1L)
      .flag("--no-plots", no_plots, "skip the gnuplot PNGs")
      .flag("--tokenizer-only", o.tokenizer_only, "stop after training the tokenizer (for the codebook study)")
      .option("--max-val-mse", o.max_val_mse, "check: tokenizer validation MSE at most this (normalised units)")
      .option("--max-tokenizer-drop", o.max_tokenizer_drop, "check: expert success lost through the tokenizer, points")
      .option("--min-sft", o.min_sft, "check: SFT success floor, %");
  args.parse(argc, argv);
  o.seed = seed;
  o.plots = !no_plots;
  if (o.rollout * o.envs < 6) args.bad("--rollout x --envs must hold at least 6 steps (6 minibatches)");
  return o;
}

// ---------------------------------------------------------------------------

int run_eval(const Options& o, const std::shared_ptr<const mjModel>& model) {
  const fs::path ckpt = o.eval_checkpoint;
  const gea::SafetensorsFile f = gea::SafetensorsFile::load(ckpt.string());
  const auto meta_it = f.metadata().find("gea.mujoco_agent");
  if (meta_it == f.metadata().end())
    throw gea::format_error("mujoco_agent --eval: '" + ckpt.string() + "' has no 'gea.mujoco_agent' metadata");
  nlohmann::json meta;
  try {
    meta = nlohmann::json::parse(meta_it->second);
  } catch (const nlohmann::json::exception& e) {
    throw gea::format_error("mujoco_agent --eval: '" + ckpt.string() + "' metadata is not JSON: " + e.what());
  }
  if (!meta.contains("tokenizer") || !meta["tokenizer"].is_string() || !meta.contains("stage") || !meta["stage"].is_string())
    throw gea::format_error("mujoco_agent --eval: '" + ckpt.string() + "' metadata lacks 'tokenizer' or 'stage'");
  const fs::path tok_path = ckpt.parent_path() / meta["tokenizer"].get<std::string>();
  gea::ActionTokenizer tok = gea::ActionTokenizer::load(tok_path.string());
  tok.compile_detokenizer();
  TokenPolicy policy(tok.token_map(), 1, 0);
  policy.load(f, "policy");
  const std::string name = meta["stage"].get<std::string>();
  gea::BenchmarkEvaluation eval("mujoco planar reach", gea::EvalMetric::success_rate);
  gea::Rng rng(0);
  evaluate(model, name, o.eval_episodes, o.eval_parallel, eval, [&](std::vector<ReachEnv>&, const Matrix& obs, Matrix& act) {
    act = tok.decode(policy.act(obs, true, rng), kEmbodiment);
  });
  std::printf("\n%s", success_table(eval).c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) try {
  bool quick = false;
  const Options o = parse(argc, argv, quick);
  const auto model = load_arm_model();
  if (!o.eval_checkpoint.empty()) return run_eval(o, model);
  const fs::path out_dir = o.out;
  fs::create_directories(out_dir);
  const auto t_all = std::chrono::steady_clock::now();
  std::vector<std::pair<std::string, double>> timings;
  std::printf("MuJoCo %s, planar 3-link arm with a gripper: reach within %.0f cm with the gripper closed, %d steps of %.2f s\n",
              mj_versionString(), 100 * kSuccessRadius, kMaxSteps, kFrameSkip * model->opt.timestep);

  // Stage 0: demonstrations (the last tenth of the steps validates the tokenizer).
  auto t0 = std::chrono::steady_clock::now();
  const Expert expert;
  const Demos demos = collect_demos(model, expert, o.expert_noise, o.demos, o.seed);
  const Index n_val = std::max<Index>(1, demos.actions.rows() / 10), n_train = demos.actions.rows() - n_val;
  const Matrix train_actions = demos.actions.topRows(n_train), val_actions = demos.actions.bottomRows(n_val);
  timings.push_back({"demonstrations", seconds_since(t0)});
  std::printf("demonstrations: %ld episodes, %ld control steps, success of the noisy execution %.1f%%\n", demos.episodes,
              long(demos.actions.rows()), 100.0 * double(demos.successes) / double(demos.episodes));

  // Stage 1: the tokenizer (GEA's shape: 4 Linear layers each side, 2 codebooks; smaller widths).
  gea::TokenizerConfig config;
  config.hidden = o.tok_hidden;
  config.latent = o.tok_latent;
  config.rvq.codebook_size = o.tok_codes;
  config.rvq.dead_code_threshold = o.dead_code_threshold;
  config.rvq.ema_decay = o.ema_decay;
  gea::Normalizer norm = gea::Normalizer::fit_min_max(train_actions);  // 1st / 99th percentiles
  norm.set_passthrough(3);  // the gripper is already +-1
  config.embodiments.add({kEmbodiment, kActionDim, norm});
  gea::ActionTokenizer tok(config, o.seed);
  const TokenizerReport tok_rep = train_tokenizer(tok, train_actions, val_actions, o, out_dir);
  tok.save((out_dir / "tokenizer.safetensors").string());
  timings.push_back({"tokenizer", tok_rep.seconds});
  std::printf("tokenizer: validation MSE %.5f (normalised units), code usage", tok_rep.val_mse);
  for (std::size_t q = 0; q < tok_rep.usage.size(); ++q) std::printf(" level %zu %.0f%%", q, 100 * tok_rep.usage[q]);
  std::printf(", %ld distinct tuples on %ld validation actions\n", long(tok_rep.tuples), long(val_actions.rows()));
  std::printf("tokenizer collapse: level-0 batch perplexity %.1f at update 0, min %.1f at update %ld, back above K/4 = %.0f at "
              "update %ld; %ld codes restarted\n",
              tok_rep.first_perplexity, tok_rep.min_perplexity, tok_rep.min_at, double(o.tok_codes) / 4,
              tok_rep.recovered_at, tok_rep.restarts);
  if (o.tokenizer_only) return tok_rep.val_mse <= o.max_val_mse ? 0 : 1;

  // Stage 2: SFT on the demos' tokens.
  t0 = std::chrono::steady_clock::now();
  const TokenData demo_tokens{demos.obs, tok.encode(demos.actions, kEmbodiment)};
  TokenPolicy policy(tok.token_map(), o.policy_hidden, o.seed * 3 + 1);
  train_sft(policy, demo_tokens, o, out_dir);
  save_policy(out_dir / "sft.safetensors", policy, nullptr, nullptr, "SFT");
  timings.push_back({"SFT", seconds_since(t0)});

  // Evaluation of the expert, the expert through the tokenizer and SFT.
  t0 = std::chrono::steady_clock::now();
  gea::BenchmarkEvaluation eval("mujoco planar reach", gea::EvalMetric::success_rate);
  gea::Rng eval_rng(o.seed * 31 + 7);
  evaluate(model, "expert", o.eval_episodes, o.eval_parallel, eval, [&](std::vector<ReachEnv>& envs, const Matrix&, Matrix& act) {
    for (std::size_t e = 0; e < envs.size(); ++e) expert.act(envs[e], &act(Index(e), 0));
  });
  evaluate(model, "expert via tokenizer", o.eval_episodes, o.eval_parallel, eval,
           [&](std::vector<ReachEnv>& envs, const Matrix&, Matrix& act) {
             for (std::size_t e = 0; e < envs.size(); ++e) expert.act(envs[e], &act(Index(e), 0));
             act = tok.decode(tok.encode(act, kEmbodiment), kEmbodiment);
           });
  auto greedy_policy = [&](std::vector<ReachEnv>&, const Matrix& obs, Matrix& act) {
    act = tok.decode(policy.act(obs, true, eval_rng), kEmbodiment);
  };
  evaluate(model, "SFT", o.eval_episodes, o.eval_parallel, eval, greedy_policy);
  double eval_seconds = seconds_since(t0);

  // Stage 3: PPO from the SFT policy.
  t0 = std::chrono::steady_clock::now();
  gea::Mlp value = gea::ValueHeadInput{0, 0, kObsDim}.make_mlp(gea::Activation::tanh, o.seed * 3 + 2, 128);
  gea::PopArt popart;
  train_ppo(policy, value, popart, tok, demo_tokens, model, o, out_dir);
  save_policy(out_dir / "ppo.safetensors", policy, &value, &popart, "PPO");
  timings.push_back({"PPO", seconds_since(t0)});
  t0 = std::chrono::steady_clock::now();
  evaluate(model, "PPO", o.eval_episodes, o.eval_parallel, eval, greedy_policy);
  eval_seconds += seconds_since(t0);
  timings.push_back({"evaluation (4 policies)", eval_seconds});

  Matrix one(1, kObsDim);
  one.row(0) = demos.obs.row(0);
  const double latency = measure_latency_us(policy, tok, one, 2000);
  const double total = seconds_since(t_all);

  // Report.
  const auto expert_t = task_of(eval, "expert"), via_t = task_of(eval, "expert via tokenizer");
  const auto sft_t = task_of(eval, "SFT"), ppo_t = task_of(eval, "PPO");
  std::string report = "\n" + success_table(eval) + "\n| stage | time (s) |\n|---|---:|\n";
  for (const auto& [stage, s] : timings) report += "| " + stage + " | " + format("%.1f", s) + " |\n";
  report += "| **total** | " + format("%.1f", total) + " |\n\n";
  report += format("per-control-step latency at batch 1 (policy, 2 tokens + detokenize): %.1f us\n", latency);
  report += format("tokenizer: validation MSE %.5f, code usage on validation %.0f%% / %.0f%%\n", tok_rep.val_mse,
                   100 * tok_rep.usage[0], tok_rep.usage.size() > 1 ? 100 * tok_rep.usage[1] : 0.0);
  std::printf("%s", report.c_str());
  std::ofstream(out_dir / "results.md") << report;

  if (o.plots) {
    plot(out_dir / "tokenizer.png", out_dir / "tokenizer_curve.csv", "action tokenizer",
         {{3, "reconstruction MSE"}, {4, "commitment loss"}, {5, "perplexity, level 0"}, {6, "perplexity, level 1"},
          {7, "code usage in batch, level 0"}, {10, "restarted codes"}}, "step");
    plot(out_dir / "sft.png", out_dir / "sft_curve.csv", "SFT", {{2, "cross-entropy"}, {3, "token accuracy"}}, "step");
    plot(out_dir / "ppo.png", out_dir / "ppo_curve.csv", "PPO",
         {{4, "success rate (rollouts)"}, {5, "episode return"}, {6, "policy loss"}, {7, "value loss"},
          {8, "SFT loss (demos)"}, {9, "entropy"}, {10, "approx KL (k3)"}, {11, "clip fraction"},
          {12, "explained variance"}}, "update");
  }

  // The checks.
  bool ok = true;
  auto check = [&](bool pass, const std::string& what) {
    std::printf("check: %-70s %s\n", what.c_str(), pass ? "ok" : "FAILED");
    ok = ok && pass;
  };
  check(tok_rep.val_mse <= o.max_val_mse, format("tokenizer validation MSE %.5f <= %.5f", tok_rep.val_mse, o.max_val_mse));
  check(100 * (expert_t.score - via_t.score) <= o.max_tokenizer_drop,
        format("expert via tokenizer loses %.1f <= %.1f points", 100 * (expert_t.score - via_t.score), o.max_tokenizer_drop));
  check(100 * sft_t.score >= o.min_sft, format("SFT success %.1f%% >= %.1f%%", 100 * sft_t.score, o.min_sft));
  check(ppo_t.score > sft_t.score, format("PPO %.1f%% above SFT %.1f%%", 100 * ppo_t.score, 100 * sft_t.score));
  if (!quick)
    check(ppo_t.ci95.low > sft_t.ci95.high,
          format("PPO's interval low %.1f%% above SFT's high %.1f%%", 100 * ppo_t.ci95.low, 100 * sft_t.ci95.high));
  return ok ? 0 : 1;
} catch (const gea::error& e) {
  std::fprintf(stderr, "error: %s\n", e.what());
  return 1;
}
