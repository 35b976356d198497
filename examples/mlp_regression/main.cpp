// Fit a small MLP to f(x, y) = sin(2x) * cos(y) with AdamW and a cosine
// schedule with warmup: the smallest complete gea training loop.
//
//   mlp_regression [--steps N] [--seed S]
#include <gea/nn/mlp.hpp>
#include <gea/nn/optim.hpp>
#include <gea/random.hpp>

#include "args.hpp"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

namespace {

float target(float x, float y) { return std::sin(2.0f * x) * std::cos(y); }

// A batch of points uniform in [-2, 2]^2 with their targets.
void sample(gea::Rng& rng, gea::RowMatrix<float>& x, gea::RowMatrix<float>& y) {
  for (gea::Index i = 0; i < x.rows(); ++i) {
    x(i, 0) = float(rng.uniform(-2, 2));
    x(i, 1) = float(rng.uniform(-2, 2));
    y(i, 0) = target(x(i, 0), x(i, 1));
  }
}

}  // namespace

int main(int argc, char** argv) {
  long steps = 3000;
  std::uint64_t seed = 0;
  gea_example::Args args("mlp_regression", "Fits a small MLP to a smooth function with AdamW.");
  args.option("--steps", steps, "training steps", 10L).option("--seed", seed, "seed of initialisation and data");
  args.parse(argc, argv);

  gea::Mlp mlp({2, 64, 64, 1}, gea::Activation::tanh, seed);
  gea::AdamW opt(mlp.num_parameters(), {/*lr=*/3e-3, 0.9, 0.999, 1e-8, /*weight_decay=*/1e-4});
  for (gea::Index l = 0; l < mlp.num_layers(); ++l)  // no decay on biases
    opt.set_weight_decay(mlp.bias_offset(l), mlp.widths()[l + 1], 0.0);
  const auto schedule = gea::CosineWarmupSchedule::gea(3e-3, steps);

  gea::Rng rng(seed + 1);
  const gea::Index batch = 128;
  gea::RowMatrix<float> x(batch, 2), y(batch, 1), grad(batch, 1);
  gea::RowMatrix<float> x_val(1024, 2), y_val(1024, 1);
  sample(rng, x_val, y_val);

  double first_val = 0, val = 0;
  for (long step = 0; step < steps; ++step) {
    sample(rng, x, y);
    mlp.zero_grad();
    const auto& pred = mlp.forward(x);
    grad = (pred - y) * (2.0f / float(batch));  // d/dpred of mean squared error
    mlp.backward(grad);
    opt.step(mlp.parameters(), mlp.gradients(), schedule.lr(step));
    if (step % (steps / 10) == 0 || step + 1 == steps) {
      val = (mlp.forward(x_val) - y_val).squaredNorm() / double(x_val.rows());
      if (step == 0) first_val = val;
      std::printf("step %5ld  lr %.2e  validation mse %.5f\n", step, schedule.lr(step), val);
    }
  }
  std::printf("validation mse fell from %.4f to %.5f\n", first_val, val);
  if (!(val < first_val * 0.1)) {
    std::fprintf(stderr, "error: the validation MSE did not fall tenfold (%.5f -> %.5f)\n", first_val, val);
    return gea_example::exit_failure;
  }
  return 0;
}
