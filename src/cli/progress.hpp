// A one-line progress bar with elapsed time and ETA on stderr, drawn only when stderr is a terminal
// (otherwise the commands' per-item lines on stdout are the progress). Used by eval and batch infer.
#pragma once
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <string>

namespace psmnet::cli {

inline std::string hms(double seconds) {
  long s = long(seconds + 0.5);
  char buf[32];
  std::snprintf(buf, sizeof buf, "%ld:%02ld:%02ld", s / 3600, s / 60 % 60, s % 60);
  return buf;
}

struct Progress {
  using Clock = std::chrono::steady_clock;
  bool on = isatty(2) != 0;
  std::size_t total;
  Clock::time_point start = Clock::now();
  explicit Progress(std::size_t n) : total(n) {}
  void clear() {
    if (on) std::fprintf(stderr, "\r\033[K");
  }
  void draw(std::size_t done) {
    if (!on) return;
    double el = std::chrono::duration<double>(Clock::now() - start).count();
    const int width = 30;
    int fill = total ? int(width * done / total) : width;
    std::string bar = std::string(fill, '#') + std::string(width - fill, '.');
    std::string eta = done ? hms(el / done * (total - done)) : "?";
    std::fprintf(stderr, "\r[%s] %zu/%zu  elapsed %s  ETA %s", bar.c_str(), done, total, hms(el).c_str(), eta.c_str());
    std::fflush(stderr);
  }
};

}  // namespace psmnet::cli
