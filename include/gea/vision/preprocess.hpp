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
#include <filesystem>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "gea/detail/enum_names.hpp"
#include "gea/detail/file.hpp"
#include "gea/error.hpp"
#include "gea/limits.hpp"
#include "gea/matrix.hpp"

namespace gea {

/// How the image is resampled to S x S (OpenCV's INTER_* of the same names).
enum class Interpolation { nearest, bilinear, bicubic, area, lanczos };

template <>
struct enum_names<Interpolation> {
  static constexpr const char* type = "gea::Interpolation";
  static constexpr detail::EnumName<Interpolation> table[] = {
      {Interpolation::nearest, "nearest"}, {Interpolation::bilinear, "bilinear"},
      {Interpolation::bicubic, "bicubic"}, {Interpolation::area, "area"}, {Interpolation::lanczos, "lanczos"}
  };
};

/// stretch: resize to S x S whatever the aspect ratio. letterbox: resize the
/// longer side to S keeping the aspect ratio, and pad the rest (centred).
enum class ResizeMode { stretch, letterbox };

template <>
struct enum_names<ResizeMode> {
  static constexpr const char* type = "gea::ResizeMode";
  static constexpr detail::EnumName<ResizeMode> table[] = {
      {ResizeMode::stretch, "stretch"}, {ResizeMode::letterbox, "letterbox"}
  };
};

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

  void validate() const {
    static constexpr const char* where = "gea::PreprocessOptions::validate()";
    if (size <= 0 || size > max_image_side)
      detail::fail<value_error>(where, ": size must be in [1, ", max_image_side, "], got ", size, " (gea::max_image_side)");
    detail::require_named(interpolation, where, "interpolation");
    detail::require_named(resize, where, "resize");
    for (std::size_t c = 0; c < 3; ++c) {
      if (!std::isfinite(mean[c])) detail::fail<value_error>(where, ": mean[", c, "] must be finite, got ", mean[c]);
      if (!std::isfinite(std[c]) || std[c] == 0)
        detail::fail<value_error>(where, ": std[", c, "] must be finite and non-zero, got ", std[c]);
      if (!(pad[c] >= 0 && pad[c] <= 1))
        detail::fail<value_error>(where, ": pad[", c, "] must be in [0, 1], got ", pad[c]);
    }
  }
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
/// Const once built: threads can share one, each with its own Workspace for
/// preprocess_into().
class ImagePreprocessor {
 public:
  /// The resized image between calls, so that repeated sizes allocate nothing.
  struct Workspace {
    cv::Mat resized;
  };

  explicit ImagePreprocessor(PreprocessOptions options = {}) : options_(detail::validated(options)) {
    for (int c = 0; c < 3; ++c) {
      const double m = options_.mean[std::size_t(c)], s = options_.std[std::size_t(c)],
                   p = options_.pad[std::size_t(c)];
      // (v / 255 - mean) / std for every 8-bit value, computed once in double.
      for (int v = 0; v < 256; ++v) lut_[std::size_t(c)][std::size_t(v)] = float((v / 255.0 - m) / s);
      pad_value_[std::size_t(c)] = float((p - m) / s);
    }
  }

  const PreprocessOptions& options() const { return options_; }
  Index size() const { return options_.size; }

  /// image -> 3 x (S*S): channel-major (R, G, B), each channel row-major.
  RowMatrix<float> operator()(const cv::Mat& image) const {
    RowMatrix<float> out(3, size() * size());
    Workspace ws;
    run(image, out.data(), out.outerStride(), ws, "gea::ImagePreprocessor::operator()");
    return out;
  }

  /// The same into `out`, which must be 3 x (S*S) (a block of a wider buffer
  /// too), with the scratch in `ws`.
  void preprocess_into(const cv::Mat& image, Eigen::Ref<RowMatrix<float>> out, Workspace& ws) const {
    static constexpr const char* where = "gea::ImagePreprocessor::preprocess_into()";
    detail::require_shape(out, 3, size() * size(), where, "out");
    run(image, out.data(), out.outerStride(), ws, where);
  }

  /// N images -> N x (3*S*S), one CHW image per row.
  RowMatrix<float> batch(const std::vector<cv::Mat>& images) const {
    const Index per = 3 * size() * size();
    RowMatrix<float> out(Index(images.size()), per);
    Workspace ws;
    for (std::size_t i = 0; i < images.size(); ++i)
      run(images[i], out.row(Index(i)).data(), size() * size(), ws, "gea::ImagePreprocessor::batch()");
    return out;
  }

 private:
  // The R, G and B planes of S*S values start at chw, chw + stride, chw + 2 stride.
  void run(const cv::Mat& image, float* chw, Index stride, Workspace& ws, const char* where) const {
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
        cv::resize(image, ws.resized, cv::Size(w, h), 0, 0, detail::cv_interpolation(options_.interpolation));
      });
      src = &ws.resized;
    }
    // Which source channel feeds R, G and B.
    std::array<int, 3> from{0, 0, 0};
    if (ch >= 3) from = options_.input_is_bgr ? std::array<int, 3>{2, 1, 0} : std::array<int, 3>{0, 1, 2};
    const Index plane = Index(S) * S;
    if (w != S || h != S)
      for (int c = 0; c < 3; ++c) std::fill(chw + c * stride, chw + c * stride + plane, pad_value_[std::size_t(c)]);
    const int x0 = (S - w) / 2, y0 = (S - h) / 2;
    for (int y = 0; y < h; ++y) {
      const unsigned char* row = src->ptr<unsigned char>(y);
      for (int c = 0; c < 3; ++c) {
        const std::array<float, 256>& lut = lut_[std::size_t(c)];
        float* dst = chw + c * stride + Index(y + y0) * S + x0;
        const int k = from[std::size_t(c)];
        for (int x = 0; x < w; ++x) dst[x] = lut[row[x * ch + k]];
      }
    }
  }

  PreprocessOptions options_;
  std::array<std::array<float, 256>, 3> lut_{};
  std::array<float, 3> pad_value_{};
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

/// Writes `image` in the format its extension names (.png, .jpg, ...),
/// atomically; io_error if OpenCV cannot encode it or the file cannot be written.
inline void save_image(const std::string& path, const cv::Mat& image) {
  const std::string where = "gea::save_image('" + path + "')";
  if (image.empty()) detail::fail<shape_error>(where, ": the image is empty");
  const std::string ext = std::filesystem::path(path).extension().string();
  if (ext.empty()) detail::fail<io_error>(where, ": the file name has no extension to name a format");
  std::vector<unsigned char> bytes;
  const bool ok = detail::with_opencv<io_error>(where, [&] { return cv::imencode(ext, image, bytes); });
  if (!ok) detail::fail<io_error>(where, ": OpenCV could not encode the image as ", ext);
  detail::write_file_atomic(path, bytes.data(), bytes.size(), where.c_str());
}

}  // namespace gea
