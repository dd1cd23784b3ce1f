// The one reader of Middlebury calib.txt (2014 / 2021 stereo datasets), shared by psmnet-cl eval
// (eval::read_middlebury_calib: ndisp, image size) and psmnet-cl infer --calib (io::read_middlebury_calib:
// depth and PLY geometry). No OpenCV, so the fuzz target (fuzz/fuzz_calib.cpp) builds it on its own.
//
//   cam0=[3979.911 0 1244.772; 0 3979.911 1019.507; 0 0 1]
//   cam1=[3979.911 0 1369.115; 0 3979.911 1019.507; 0 0 1]
//   doffs=124.343
//   baseline=193.001
//   width=2964
//   height=1988
//   ndisp=270
//   isint=0 ...
//
// Every non-blank line must be key=value (spaces around either are ignored, so are CR line ends); a key
// may appear once. cam0 and baseline are required; doffs, width, height and ndisp are optional here and
// checked when present; other keys (cam1, isint, vmin, vmax, dyavg, dymax, ...) are not interpreted.
#pragma once
#include <cstddef>
#include <optional>
#include <string>

namespace psmnet::io {

// The values as written in the file (baseline in millimetres).
struct MiddleburyCalib {
  double focal = 0;           // cam0 f, pixels, > 0
  double cx = 0, cy = 0;      // cam0 principal point, pixels
  double baseline_mm = 0;     // > 0
  std::optional<double> doffs;                     // x-difference of the principal points, pixels
  std::optional<int> width, height, ndisp;         // 1 .. 2^20 when present
};

// Larger inputs are refused before parsing (a real calib.txt is a few hundred bytes).
constexpr std::size_t kMaxCalibBytes = 1 << 20;

// text: the whole file; name: what errors call it (the path). Throws Error(InvalidArgument)
// "calibration 'NAME': ..." naming the key ("key 'baseline' is not a number: 'abc'") or the line.
MiddleburyCalib parse_middlebury_calib(const std::string& text, const std::string& name);

// Reads path and parses it. Error(Io) "cannot open calibration 'PATH'" when unreadable, otherwise
// parse_middlebury_calib's errors with name = path.
MiddleburyCalib read_middlebury_calib_file(const std::string& path);

// Error(InvalidArgument) "calibration 'NAME': key 'KEY' WHY", the format of every parse error, for callers
// that need a key this reader leaves optional ("is missing").
[[noreturn]] void throw_calib_error(const std::string& name, const std::string& key, const std::string& why);

}  // namespace psmnet::io
