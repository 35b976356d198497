#include <catch2/catch.hpp>

#include <cstdio>
#include <filesystem>
#include <gea/random.hpp>
#include <gea/vision/preprocess.hpp>
#include <gea_test.hpp>

using gea::ImagePreprocessor;
using gea::Index;
using gea::Interpolation;
using gea::PreprocessOptions;
using gea::ResizeMode;
using gea::RowMatrix;
using Catch::Contains;

namespace {

float siglip(int v) { return float((v / 255.0 - 0.5) / 0.5); }

cv::Mat random_image(int rows, int cols, int type, std::uint64_t seed) {
  gea::Rng rng(seed);
  cv::Mat m(rows, cols, type);
  for (int r = 0; r < rows; ++r) {
    unsigned char* p = m.ptr<unsigned char>(r);
    for (int i = 0; i < cols * m.channels(); ++i) p[i] = static_cast<unsigned char>(rng.below(256));
  }
  return m;
}

PreprocessOptions with_size(int size) {
  PreprocessOptions o;
  o.size = size;
  return o;
}

}  // namespace

TEST_CASE("a constant BGR screen becomes constant SigLIP planes in RGB order", "[vision]") {
  const cv::Mat screen(1920, 1080, CV_8UC3, cv::Scalar(10, 20, 30));  // B, G, R
  ImagePreprocessor pre;
  REQUIRE(pre.size() == 384);
  const RowMatrix<float> x = pre(screen);
  REQUIRE(x.rows() == 3);
  REQUIRE(x.cols() == 384 * 384);
  REQUIRE((x.row(0).array() - siglip(30)).abs().maxCoeff() < 1e-6f);  // R
  REQUIRE((x.row(1).array() - siglip(20)).abs().maxCoeff() < 1e-6f);  // G
  REQUIRE((x.row(2).array() - siglip(10)).abs().maxCoeff() < 1e-6f);  // B
  REQUIRE(siglip(0) == -1.0f);
  REQUIRE(siglip(255) == 1.0f);

  PreprocessOptions rgb;
  rgb.input_is_bgr = false;
  const RowMatrix<float> y = gea::preprocess_image(screen, rgb);
  REQUIRE(y.row(0) == x.row(2));
  REQUIRE(y.row(2) == x.row(0));
}

TEST_CASE("preprocessing equals OpenCV's resize followed by the scaling, in CHW", "[vision]") {
  const cv::Mat img = random_image(50, 70, CV_8UC3, 1);
  for (Interpolation interp : {Interpolation::nearest, Interpolation::bilinear, Interpolation::bicubic,
                               Interpolation::area, Interpolation::lanczos}) {
    PreprocessOptions o = with_size(32);
    o.interpolation = interp;
    o.mean = {0.1f, 0.2f, 0.3f};
    o.std = {0.5f, 0.25f, 2.0f};
    const RowMatrix<float> x = ImagePreprocessor(o)(img);
    cv::Mat ref;
    cv::resize(img, ref, cv::Size(32, 32), 0, 0, gea::detail::cv_interpolation(interp));
    double worst = 0;
    for (int r = 0; r < 32; ++r)
      for (int c = 0; c < 32; ++c)
        for (int ch = 0; ch < 3; ++ch) {
          const int v = ref.at<cv::Vec3b>(r, c)[2 - ch];
          const double want = (v / 255.0 - o.mean[std::size_t(ch)]) / o.std[std::size_t(ch)];
          worst = std::max(worst, std::abs(x(ch, r * 32 + c) - want));
        }
    REQUIRE(worst < 1e-6);
  }
}

TEST_CASE("nearest resize of a 2 x 2 image gives 2 x 2 blocks, row-major per channel", "[vision]") {
  cv::Mat img(2, 2, CV_8UC1);
  img.at<unsigned char>(0, 0) = 0;
  img.at<unsigned char>(0, 1) = 51;
  img.at<unsigned char>(1, 0) = 102;
  img.at<unsigned char>(1, 1) = 255;
  PreprocessOptions o = with_size(4);
  o.interpolation = Interpolation::nearest;
  o.mean = {0, 0, 0};
  o.std = {1, 1, 1};
  const RowMatrix<float> x = ImagePreprocessor(o)(img);
  const float want[4][4] = {{0, 0, 0.2f, 0.2f}, {0, 0, 0.2f, 0.2f}, {0.4f, 0.4f, 1, 1}, {0.4f, 0.4f, 1, 1}};
  for (int ch = 0; ch < 3; ++ch)  // a gray image feeds all three channels
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) REQUIRE(x(ch, r * 4 + c) == Approx(want[r][c]).margin(1e-6));
}

TEST_CASE("1-, 3- and 4-channel 8-bit images are accepted", "[vision]") {
  const cv::Mat gray(40, 30, CV_8UC1, cv::Scalar(200));
  const RowMatrix<float> g = gea::preprocess_image(gray, with_size(16));
  for (int ch = 0; ch < 3; ++ch) REQUIRE((g.row(ch).array() - siglip(200)).abs().maxCoeff() < 1e-6f);

  const cv::Mat bgra(40, 30, CV_8UC4, cv::Scalar(10, 20, 30, 0));  // alpha is dropped
  const cv::Mat bgr(40, 30, CV_8UC3, cv::Scalar(10, 20, 30));
  REQUIRE(gea::preprocess_image(bgra, with_size(16)) == gea::preprocess_image(bgr, with_size(16)));

  // A view into a larger image (rows not contiguous) reads only the view.
  const cv::Mat big = random_image(100, 100, CV_8UC3, 2);
  const cv::Mat roi = big(cv::Rect(10, 20, 30, 40));
  REQUIRE(gea::preprocess_image(roi, with_size(12)) == gea::preprocess_image(roi.clone(), with_size(12)));
}

TEST_CASE("letterboxing keeps the aspect ratio and pads with the mean colour", "[vision]") {
  const cv::Mat wide(100, 200, CV_8UC3, cv::Scalar(255, 255, 255));  // 200 wide, 100 tall
  PreprocessOptions o = with_size(100);
  o.resize = ResizeMode::letterbox;
  const RowMatrix<float> x = ImagePreprocessor(o)(wide);
  // The image is resized to 100 x 50 and centred: rows 25..74 are white.
  for (int ch = 0; ch < 3; ++ch)
    for (int r = 0; r < 100; ++r) {
      const float want = (r >= 25 && r < 75) ? 1.0f : 0.0f;  // the pad 0.5 normalises to 0
      REQUIRE((x.row(ch).segment(r * 100, 100).array() - want).abs().maxCoeff() < 1e-6f);
    }
  // A tall screen is padded left and right, with a chosen colour.
  const cv::Mat tall(1920, 1080, CV_8UC3, cv::Scalar(0, 0, 0));
  o.size = 64;
  o.pad = {1.0f, 0.0f, 0.5f};
  const RowMatrix<float> y = ImagePreprocessor(o)(tall);
  // 1080 * 64 / 1920 = 36 columns of image, 14 of pad on each side.
  REQUIRE(y(0, 0) == Approx(1.0));
  REQUIRE(y(1, 0) == Approx(-1.0));
  REQUIRE(y(2, 0) == Approx(0.0).margin(1e-7));
  REQUIRE(y(0, 13) == Approx(1.0));
  REQUIRE(y(0, 14) == Approx(-1.0));
  REQUIRE(y(0, 49) == Approx(-1.0));
  REQUIRE(y(0, 50) == Approx(1.0));
  REQUIRE(y(0, 63 * 64 + 63) == Approx(1.0));
  // A square image is not padded at all.
  const cv::Mat square(30, 30, CV_8UC3, cv::Scalar(0, 0, 0));
  REQUIRE((ImagePreprocessor(o)(square).array() + 1.0f).abs().maxCoeff() < 1e-6f);
}

TEST_CASE("batches and outputs into existing storage", "[vision]") {
  ImagePreprocessor pre(with_size(24));
  const std::vector<cv::Mat> images = {random_image(30, 40, CV_8UC3, 3), random_image(64, 20, CV_8UC1, 4),
                                       random_image(24, 24, CV_8UC4, 5)};
  const RowMatrix<float> b = pre.batch(images);
  REQUIRE(b.rows() == 3);
  REQUIRE(b.cols() == 3 * 24 * 24);
  for (std::size_t i = 0; i < images.size(); ++i) {
    const RowMatrix<float> one = pre(images[i]);
    REQUIRE(b.row(Index(i)) == Eigen::Map<const Eigen::RowVectorXf>(one.data(), one.size()));
  }
  RowMatrix<float> out(3, 24 * 24);
  ImagePreprocessor::Workspace ws;
  pre.preprocess_into(images[0], out, ws);
  REQUIRE(out == pre(images[0]));
  RowMatrix<float> wide = RowMatrix<float>::Zero(3, 24 * 24 + 5);  // a strided block
  pre.preprocess_into(images[1], wide.leftCols(24 * 24), ws);
  REQUIRE(wide.leftCols(24 * 24) == pre(images[1]));
  REQUIRE(wide.rightCols(5).isZero());
  PreprocessOptions lb = with_size(24);
  lb.resize = ResizeMode::letterbox;
  const ImagePreprocessor boxed(lb);  // const: the scratch is the caller's
  wide.setZero();
  boxed.preprocess_into(images[1], wide.leftCols(24 * 24), ws);  // the padding lands in each strided plane
  REQUIRE(wide.leftCols(24 * 24) == boxed(images[1]));
  REQUIRE(wide.rightCols(5).isZero());
  RowMatrix<float> wrong(3, 10);
  GEA_REQUIRE_THROWS(pre.preprocess_into(images[0], wrong, ws), gea::shape_error,
                     Contains("gea::ImagePreprocessor::preprocess_into(): out must be 3 x 576, got 3 x 10"));
}

TEST_CASE("preprocessing rejects images it cannot read and bad options", "[vision]") {
  ImagePreprocessor pre(with_size(8));
  GEA_REQUIRE_THROWS(pre(cv::Mat()), gea::shape_error, Contains("gea::ImagePreprocessor::operator(): the image is empty"));
  GEA_REQUIRE_THROWS(pre(cv::Mat(4, 4, CV_16UC3, cv::Scalar(0))), gea::value_error,
                     Contains("expected an 8-bit image (CV_8U), got depth 2 (CV_16UC3)"));
  GEA_REQUIRE_THROWS(pre(cv::Mat(4, 4, CV_32FC1, cv::Scalar(0))), gea::value_error, Contains("CV_32FC1"));
  GEA_REQUIRE_THROWS(pre(cv::Mat(4, 4, CV_8UC2, cv::Scalar(0))), gea::shape_error,
                     Contains("expected 1, 3 or 4 channels, got 2"));
  GEA_REQUIRE_THROWS(pre(cv::Mat(4, 4, CV_8UC(5), cv::Scalar(0))), gea::shape_error, Contains("got 5"));
  GEA_REQUIRE_THROWS(pre.batch({cv::Mat(4, 4, CV_8UC3), cv::Mat()}), gea::shape_error,
                     Contains("gea::ImagePreprocessor::batch(): the image is empty"));

  GEA_REQUIRE_THROWS(ImagePreprocessor(with_size(0)), gea::value_error,
                     Contains("gea::PreprocessOptions::validate(): size must be in [1, 16384], got 0"));
  PreprocessOptions o;
  o.std = {0.5f, 0.0f, 0.5f};
  GEA_REQUIRE_THROWS(ImagePreprocessor{o}, gea::value_error,
                     Contains("gea::PreprocessOptions::validate(): std[1] must be finite and non-zero, got 0"));
  o = PreprocessOptions{};
  o.mean[2] = NAN;
  GEA_REQUIRE_THROWS(ImagePreprocessor{o}, gea::value_error, Contains("mean[2] must be finite, got nan"));
  o = PreprocessOptions{};
  o.pad[0] = 1.5f;
  GEA_REQUIRE_THROWS(ImagePreprocessor{o}, gea::value_error, Contains("pad[0] must be in [0, 1], got 1.5"));
  o = PreprocessOptions{};
  o.resize = static_cast<gea::ResizeMode>(5);
  GEA_REQUIRE_THROWS(o.validate(), gea::value_error,
                     Contains("gea::PreprocessOptions::validate(): resize must be one of stretch, letterbox, got 5"));
}

TEST_CASE("image files: round trip, and OpenCV failures as gea errors", "[vision]") {
  const std::string png = gea_test::temp_path("screen.png");
  const cv::Mat img = random_image(20, 30, CV_8UC3, 6);
  gea::save_image(png, img);
  const cv::Mat back = gea::load_image(png);
  REQUIRE(back.type() == CV_8UC3);
  REQUIRE(cv::norm(back, img, cv::NORM_INF) == 0);
  std::remove(png.c_str());

  GEA_REQUIRE_THROWS(gea::load_image("/nonexistent/screen.png"), gea::io_error,
                     Contains("gea::load_image('/nonexistent/screen.png'): cannot open the file"));
  const std::string junk = gea_test::temp_path("junk.png");
  std::FILE* f = std::fopen(junk.c_str(), "wb");
  REQUIRE(f != nullptr);
  std::fputs("not an image", f);
  std::fclose(f);
  GEA_REQUIRE_THROWS(gea::load_image(junk), gea::io_error, Contains("cannot read an image from the file"));
  std::remove(junk.c_str());
  // OpenCV throws a cv::Exception for an extension it has no writer for.
  GEA_REQUIRE_THROWS(gea::save_image(gea_test::temp_path("screen.nosuchformat"), img), gea::io_error,
                     Contains("OpenCV error in"));
  GEA_REQUIRE_THROWS(gea::save_image("/nonexistent/dir/screen.png", img), gea::io_error,
                     Contains("gea::save_image('/nonexistent/dir/screen.png')"));
  GEA_REQUIRE_THROWS(gea::save_image(png, cv::Mat()), gea::shape_error, Contains("the image is empty"));
  GEA_REQUIRE_THROWS(gea::save_image(gea_test::temp_path("noextension"), img), gea::io_error,
                     Contains("the file name has no extension"));
}

TEST_CASE("save_image writes atomically: a failed save leaves the old file", "[vision][errors]") {
  const std::string png = gea_test::temp_path("atomic.png");
  const cv::Mat img = random_image(20, 30, CV_8UC3, 6);
  gea::save_image(png, img);
  // An extension OpenCV cannot encode fails before the file is touched.
  GEA_REQUIRE_THROWS(gea::save_image(png + ".nosuchformat", img), gea::io_error, Contains("OpenCV error in"));
  const std::string dir = gea_test::temp_path("atomic_dir.png");
  std::filesystem::create_directories(dir);
  GEA_REQUIRE_THROWS(gea::save_image(dir, img), gea::io_error, Contains("cannot replace '" + dir + "'"));
  REQUIRE(std::filesystem::is_empty(dir));
  std::filesystem::remove(dir);
  REQUIRE(cv::norm(gea::load_image(png), img, cv::NORM_INF) == 0);
  std::remove(png.c_str());
}

TEST_CASE("cv::Exception is wrapped with the entry point", "[vision]") {
  const auto throws_cv = [] {
    cv::Mat a(2, 2, CV_8UC1), b(3, 3, CV_8UC1), c;
    cv::add(a, b, c);  // sizes differ: OpenCV throws
    return 0;
  };
  REQUIRE_THROWS_AS(throws_cv(), cv::Exception);
  GEA_REQUIRE_THROWS(gea::detail::with_opencv("gea::test()", throws_cv), gea::error,
                     Contains("gea::test(): OpenCV error in"));
  GEA_REQUIRE_THROWS(gea::detail::with_opencv<gea::value_error>("gea::test()", throws_cv), gea::value_error,
                     Contains("(code -209)"));
  REQUIRE(gea::detail::with_opencv("gea::test()", [] { return 7; }) == 7);
}

TEST_CASE("interpolation and resize mode have string forms", "[vision]") {
  for (auto v : {gea::Interpolation::nearest, gea::Interpolation::bilinear, gea::Interpolation::bicubic,
                 gea::Interpolation::area, gea::Interpolation::lanczos})
    REQUIRE(gea::from_string<gea::Interpolation>(gea::to_string(v)) == v);
  for (auto v : {gea::ResizeMode::stretch, gea::ResizeMode::letterbox})
    REQUIRE(gea::from_string<gea::ResizeMode>(gea::to_string(v)) == v);
  GEA_REQUIRE_THROWS(gea::from_string<gea::Interpolation>("cubic"), gea::value_error,
                     Catch::Contains("gea::from_string<gea::Interpolation>(): 'cubic' is not one of nearest, bilinear, bicubic, area, lanczos"));
  REQUIRE_THROWS_AS(gea::from_string<gea::ResizeMode>("crop"), gea::value_error);
}
