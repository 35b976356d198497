// gea/data/android_control_images.hpp: Android Control's screenshots as images.
//
// The screenshots of an AndroidControlEpisode are encoded images (PNG in the
// released data); this header decodes them with OpenCV and checks that each
// has the width and height the record gives it. It is apart from
// <gea/data/android_control.hpp> because it includes OpenCV: link
// gea::tfrecord and gea::vision.
#pragma once

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>

#include "gea/data/android_control.hpp"
#include "gea/error.hpp"
#include "gea/vision/preprocess.hpp"

namespace gea {

/// Screenshot i of `episode` as 8-bit BGR (cv::IMREAD_COLOR, as gea::load_image).
/// Undecodable bytes or a size other than the record's is a format_error.
inline cv::Mat decode_screenshot(const AndroidControlEpisode& episode, std::size_t i) {
  const std::string where = detail::cat("gea::decode_screenshot(): ", episode.source, " (episode ",
                                        episode.episode_id, ") screenshot ", i);
  if (i >= episode.screenshots.size())
    detail::fail<value_error>(where, ": the episode holds ", episode.screenshots.size(),
                              " screenshots (kept only with AndroidControlOptions::keep_screenshots)");
  if (i >= episode.screens.size())  // the fields are public: a built episode may disagree with itself
    detail::fail<value_error>(where, ": the episode holds ", episode.screens.size(), " screen sizes");
  const std::string& bytes = episode.screenshots[i];
  if (bytes.empty()) detail::fail<format_error>(where, ": the image is empty");
  const cv::Mat raw(1, int(bytes.size()), CV_8U, const_cast<char*>(bytes.data()));
  const cv::Mat image = detail::with_opencv<format_error>(where, [&] { return cv::imdecode(raw, cv::IMREAD_COLOR); });
  if (image.empty()) detail::fail<format_error>(where, ": the bytes are not an image OpenCV can decode");
  const TapGrid& s = episode.screens[i];
  if (image.cols != s.width || image.rows != s.height)
    detail::fail<format_error>(where, ": the image is ", image.cols, " x ", image.rows, ", the record says ", s.width,
                               " x ", s.height);
  return image;
}

}  // namespace gea
