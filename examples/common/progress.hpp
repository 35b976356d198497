// examples/common/progress.hpp: a one-line progress bar on stderr for the
// examples. On a terminal the line is redrawn in place; otherwise (a log, CI)
// only every tenth of the way and the end are printed, one line each.
#pragma once

#include <cstdio>
#include <string>

#if defined(_WIN32)
#include <io.h>
#define GEA_EXAMPLE_ISATTY(f) _isatty(_fileno(f))
#elif defined(__unix__) || defined(__APPLE__)
#include <unistd.h>
#define GEA_EXAMPLE_ISATTY(f) isatty(fileno(f))
#else
#define GEA_EXAMPLE_ISATTY(f) 0
#endif

namespace gea_example {

inline bool stderr_is_terminal() { return GEA_EXAMPLE_ISATTY(stderr) != 0; }

class Progress {
 public:
  Progress(std::string label, long total) : label_(std::move(label)), total_(total < 1 ? 1 : total) {}

  /// Reports that `done` of the total are done, with `detail` after the bar.
  void update(long done, const std::string& detail = "") {
    const bool last = done >= total_;
    const bool milestone = last || done % (total_ / 10 > 0 ? total_ / 10 : 1) == 0;
    if (!tty_ && !milestone) return;
    constexpr int width = 30;
    const int filled = int(double(done) / double(total_) * width);
    std::fprintf(stderr, "%s%s [%.*s%*s] %ld/%ld %s%s", tty_ ? "\r" : "", label_.c_str(), filled,
                 "##############################", width - filled, "", done, total_, detail.c_str(),
                 tty_ && !last ? "" : "\n");
    std::fflush(stderr);
  }

 private:
  std::string label_;
  long total_;
  bool tty_ = stderr_is_terminal();
};

}  // namespace gea_example
