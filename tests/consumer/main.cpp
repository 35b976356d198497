// Uses gea the way an application would: build a model, run it, check a result.
#include <gea/gea.hpp>
#include <iostream>

int main() {
  gea::Mlp mlp({3, 8, 2}, gea::Activation::relu, 1);
  gea::RowMatrix<float> x = gea::RowMatrix<float>::Ones(4, 3);
  const auto& y = mlp.forward(x);
  if (y.rows() != 4 || y.cols() != 2) return 1;
  try {
    mlp.forward(gea::RowMatrix<float>::Ones(4, 5));
    return 1;
  } catch (const gea::shape_error& e) {
    std::cout << "gea consumer ok: " << e.what() << "\n";
  }
  return 0;
}
