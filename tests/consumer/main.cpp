// Uses gea the way an application would: build a model, run it, check a result.
// Each optional target in GEA_CONSUMER_LINK (CMakeLists.txt) is linked, its gea
// header compiled and the library it brings called once.
#include <gea/nn/mlp.hpp>
#include <gea/version.hpp>
#include <iostream>
#ifdef GEA_CONSUMER_VISION
#include <gea/vision/preprocess.hpp>
#endif
#ifdef GEA_CONSUMER_HDF5
#include <gea/data/hdf5.hpp>
#endif
#ifdef GEA_CONSUMER_TFRECORD
#include <gea/data/tfrecord.hpp>
#endif
#ifdef GEA_CONSUMER_MPI
#include <gea/distributed/mpi.hpp>
#endif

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
#ifdef GEA_CONSUMER_VISION
  std::cout << "gea::vision: OpenCV " << cv::getVersionString() << "\n";
#endif
#ifdef GEA_CONSUMER_HDF5
  unsigned major = 0, minor = 0, release = 0;
  if (H5get_libversion(&major, &minor, &release) < 0) return 1;
  std::cout << "gea::hdf5: HDF5 " << major << "." << minor << "." << release << "\n";
#endif
#ifdef GEA_CONSUMER_TFRECORD
  std::cout << "gea::tfrecord: zlib " << zlibVersion() << "\n";
#endif
#ifdef GEA_CONSUMER_MPI
  int mpi_major = 0, mpi_minor = 0;
  MPI_Get_version(&mpi_major, &mpi_minor);  // allowed before MPI_Init
  std::cout << "gea::mpi: MPI " << mpi_major << "." << mpi_minor << "\n";
#endif
  return 0;
}
