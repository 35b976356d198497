// gea/vision/preprocess.hpp: observation images -> the float tensor a SigLIP encoder
// takes, with OpenCV (the only gea header that includes it; link gea::vision).
//
// LLaVA-OneVision's SigLIP encoder takes a 384 x 384 RGB image scaled to
// [0, 1] and normalised with mean 0.5 and std 0.5 per channel; GEA resizes
// every observation to that square, Android's 1080 x 1920 screens included,
// with no AnyRes tiling (docs/paper.md, "Observations"). The result is CHW:
// a 3 x (S*S) row-major matrix, one channel per row, which is the layout of a
// (3, S, S) torch tensor. Pooling the encoder's tokens needs no OpenCV and is
// in <gea/vision/visual_tokens.hpp>.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "gea/detail/enum_names.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"

namespace gea {

/// How the image is resampled to S x S (OpenCV's INTER_* of the same names).
enum class Interpolation { nearest, bilinear, bicubic, area, lanczos };

namespace detail {
inline constexpr EnumName<Interpolation> interpolation_names[] = {
    {Interpolation::nearest, "nearest"}, {Interpolation::bilinear, "bilinear"}, {Interpolation::bicubic, "bicubic"},
    {Interpolation::area, "area"}, {Interpolation::lanczos, "lanczos"}
};
}  // namespace detail

inline const char* to_string(Interpolation v) { return detail::enum_to_string(v, detail::interpolation_names); }

inline Interpolation interpolation_from_string(std::string_view s) {
  return detail::enum_from_string(s, detail::interpolation_names, "gea::interpolation_from_string()",
                                  "interpolation");
}

/// stretch: resize to S x S whatever the aspect ratio. letterbox: resize the
/// longer side to S keeping the aspect ratio, and pad the rest (centred).
enum class ResizeMode { stretch, letterbox };

namespace detail {
inline constexpr EnumName<ResizeMode> resize_mode_names[] = {{ResizeMode::stretch, "stretch"}, {ResizeMode::letterbox, "letterbox"}};
}  // namespace detail

inline const char* to_string(ResizeMode v) { return detail::enum_to_string(v, detail::resize_mode_names); }

inline ResizeMode resize_mode_from_string(std::string_view s) {
  return detail::enum_from_string(s, detail::resize_mode_names, "gea::resize_mode_from_string()", "resize mode");
}

struct PreprocessOptions {
  int size = 384;  ///< S, SigLIP's input side
  Interpolation interpolation = Interpolation::bicubic;
  ResizeMode resize = ResizeMode::stretch;
  std::array<float, 3> mean{0.5f, 0.5f, 0.5f};  ///< per RGB channel, on the [0, 1] scale
  std::array<float, 3> std{0.5f, 0.5f, 0.5f};
  /// Letterbox fill colour, RGB on the [0, 1] scale. The default is the mean,
  /// as LLaVA's expand2square pads, so padding becomes 0 after normalising.
  std::array<float, 3> pad{0.5f, 0.5f, 0.5f};
  /// OpenCV's images are BGR(A); false for an image that is already RGB(A).
  bool input_is_bgr = true;
};

namespace detail {

/// Runs f(), turning a cv::Exception into E naming `where`.
template <class E = error, class F>
decltype(auto) with_opencv(const std::string& where, F&& f) {
  try {
    return f();
  } catch (const cv::Exception& e) {
    fail<E>(where, ": OpenCV error in ", e.func.empty() ? std::string("?") : e.func, ": ", e.err,
            " (code ", e.code, ")");
  }
}

inline int cv_interpolation(Interpolation i) {
  switch (i) {
    case Interpolation::nearest: return cv::INTER_NEAREST;
    case Interpolation::bilinear: return cv::INTER_LINEAR;
    case Interpolation::bicubic: return cv::INTER_CUBIC;
    case Interpolation::area: return cv::INTER_AREA;
    case Interpolation::lanczos: return cv::INTER_LANCZOS4;
  }
  return cv::INTER_CUBIC;
}

}  // namespace detail

/// Turns 8-bit images (1, 3 or 4 channels) into normalised CHW float tensors.
/// Keeps its scratch images between calls, so one preprocessor per thread.
class ImagePreprocessor {
 public:
  explicit ImagePreprocessor(PreprocessOptions options = {}) : options_(options) {
    static constexpr const char* where = "gea::ImagePreprocessor";
    if (options_.size <= 0 || options_.size > 16384)
      detail::fail<value_error>(where, ": size must be in [1, 16384], got ", options_.size);
    for (int c = 0; c < 3; ++c) {
      const double m = options_.mean[std::size_t(c)], s = options_.std[std::size_t(c)],
                   p = options_.pad[std::size_t(c)];
      if (!std::isfinite(m) || !std::isfinite(s) || s == 0)
        detail::fail<value_error>(where, ": channel ", c, " needs a finite mean and a finite, "
                                  "non-zero std, got mean ", m, ", std ", s);
      if (!(p >= 0 && p <= 1))
        detail::fail<value_error>(where, ": pad must be in [0, 1], got ", p, " for channel ", c);
      // (v / 255 - mean) / std for every 8-bit value, computed once in double.
      for (int v = 0; v < 256; ++v) lut_[std::size_t(c)][std::size_t(v)] = float((v / 255.0 - m) / s);
      pad_value_[std::size_t(c)] = float((p - m) / s);
    }
  }

  const PreprocessOptions& options() const { return options_; }
  Index size() const { return options_.size; }

  /// image -> 3 x (S*S): channel-major (R, G, B), each channel row-major.
  RowMatrix<float> operator()(const cv::Mat& image) {
    RowMatrix<float> out(3, size() * size());
    run(image, out.data(), "gea::ImagePreprocessor::operator()");
    return out;
  }

  /// The same into `out`, which must be 3 x (S*S).
  void operator()(const cv::Mat& image, Eigen::Ref<RowMatrix<float>> out) {
    static constexpr const char* where = "gea::ImagePreprocessor::operator()";
    detail::require_shape(out, 3, size() * size(), where, "out");
    if (out.outerStride() == out.cols()) {
      run(image, out.data(), where);
    } else {
      RowMatrix<float> dense(3, size() * size());
      run(image, dense.data(), where);
      out = dense;
    }
  }

  /// N images -> N x (3*S*S), one CHW image per row.
  RowMatrix<float> batch(const std::vector<cv::Mat>& images) {
    const Index per = 3 * size() * size();
    RowMatrix<float> out(Index(images.size()), per);
    for (std::size_t i = 0; i < images.size(); ++i)
      run(images[i], out.row(Index(i)).data(), "gea::ImagePreprocessor::batch()");
    return out;
  }

 private:
  void run(const cv::Mat& image, float* chw, const char* where) {
    if (image.empty()) detail::fail<shape_error>(where, ": the image is empty");
    if (image.depth() != CV_8U)
      detail::fail<value_error>(where, ": expected an 8-bit image (CV_8U), got depth ",
                                image.depth(), " (", cv::typeToString(image.type()), ")");
    const int ch = image.channels();
    if (ch != 1 && ch != 3 && ch != 4)
      detail::fail<shape_error>(where, ": expected 1, 3 or 4 channels, got ", ch);
    const int S = options_.size;
    int w = S, h = S;
    if (options_.resize == ResizeMode::letterbox) {
      const double scale = double(S) / std::max(image.cols, image.rows);
      w = std::max(1, std::min(S, int(std::lround(image.cols * scale))));
      h = std::max(1, std::min(S, int(std::lround(image.rows * scale))));
    }
    const cv::Mat* src = &image;
    if (image.cols != w || image.rows != h) {
      detail::with_opencv(where, [&] {
        cv::resize(image, resized_, cv::Size(w, h), 0, 0,
                   detail::cv_interpolation(options_.interpolation));
      });
      src = &resized_;
    }
    // Which source channel feeds R, G and B.
    std::array<int, 3> from{0, 0, 0};
    if (ch >= 3) from = options_.input_is_bgr ? std::array<int, 3>{2, 1, 0} : std::array<int, 3>{0, 1, 2};
    const Index plane = Index(S) * S;
    if (w != S || h != S)
      for (int c = 0; c < 3; ++c)
        std::fill(chw + c * plane, chw + (c + 1) * plane, pad_value_[std::size_t(c)]);
    const int x0 = (S - w) / 2, y0 = (S - h) / 2;
    for (int y = 0; y < h; ++y) {
      const unsigned char* row = src->ptr<unsigned char>(y);
      for (int c = 0; c < 3; ++c) {
        const std::array<float, 256>& lut = lut_[std::size_t(c)];
        float* dst = chw + c * plane + Index(y + y0) * S + x0;
        const int k = from[std::size_t(c)];
        for (int x = 0; x < w; ++x) dst[x] = lut[row[x * ch + k]];
      }
    }
  }

  PreprocessOptions options_;
  std::array<std::array<float, 256>, 3> lut_{};
  std::array<float, 3> pad_value_{};
  cv::Mat resized_;
};

/// One-off preprocessing; keep an ImagePreprocessor for many images.
inline RowMatrix<float> preprocess_image(const cv::Mat& image, const PreprocessOptions& options = {}) {
  return ImagePreprocessor(options)(image);
}

/// Reads an image file as 8-bit BGR (cv::IMREAD_COLOR); io_error if it cannot.
inline cv::Mat load_image(const std::string& path) {
  const std::string where = "gea::load_image('" + path + "')";
  if (!std::ifstream(path, std::ios::binary))  // before OpenCV, which would log a warning
    detail::fail<io_error>(where, ": cannot open the file");
  cv::Mat m = detail::with_opencv<io_error>(where, [&] { return cv::imread(path, cv::IMREAD_COLOR); });
  if (m.empty()) detail::fail<io_error>(where, ": cannot read an image from the file");
  return m;
}

/// Writes `image` in the format its extension names (.png, .jpg, ...);
/// io_error if OpenCV cannot.
inline void save_image(const std::string& path, const cv::Mat& image) {
  const std::string where = "gea::save_image('" + path + "')";
  if (image.empty()) detail::fail<shape_error>(where, ": the image is empty");
  const bool ok = detail::with_opencv<io_error>(where, [&] { return cv::imwrite(path, image); });
  if (!ok) detail::fail<io_error>(where, ": OpenCV could not write the file");
}

}  // namespace gea
