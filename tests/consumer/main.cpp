// Uses gea the way an application would: build a model, run it, check a result.
#include <gea/nn/mlp.hpp>
#include <gea/version.hpp>
#include <iostream>

int main() {
  static_assert(GEA_VERSION == GEA_VERSION_MAJOR * 10000 + GEA_VERSION_MINOR * 100 + GEA_VERSION_PATCH);
  gea::Mlp mlp({3, 8, 2}, gea::Activation::relu, 1);
  gea::RowMatrix<float> x = gea::RowMatrix<float>::Ones(4, 3);
  const auto& y = mlp.forward(x);
  if (y.rows() != 4 || y.cols() != 2) return 1;
  try {
    mlp.forward(gea::RowMatrix<float>::Ones(4, 5));
    return 1;
  } catch (const gea::shape_error& e) {
    std::cout << "gea " << gea::version.string << " consumer ok: " << e.what() << "\n";
  }
  return 0;
}
