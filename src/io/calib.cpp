#include "io/calib.hpp"

#include <charconv>
#include <cmath>
#include <fstream>
#include <iterator>
#include <string_view>
#include <system_error>
#include <vector>

#include "io/files.hpp"
#include "psmnet/error.hpp"

namespace psmnet::io {
namespace {

std::string_view trim(std::string_view s) {
  const char* ws = " \t\r\f\v";
  std::size_t b = s.find_first_not_of(ws);
  if (b == std::string_view::npos) return {};
  return s.substr(b, s.find_last_not_of(ws) - b + 1);
}

// A piece of the input for an error message: at most 48 characters, control bytes as '?', so that the
// message stays one short line whatever the file holds.
std::string quote(std::string_view s) {
  constexpr std::size_t kMax = 48;
  std::string out = "'";
  for (std::size_t i = 0; i < s.size() && i < kMax; ++i) {
    unsigned char c = static_cast<unsigned char>(s[i]);
    out += (c < 0x20 || c == 0x7f) ? '?' : char(c);
  }
  if (s.size() > kMax) out += "...";
  return out + "'";
}

[[noreturn]] void fail(const std::string& name, const std::string& why) {
  throw Error(ErrorCode::InvalidArgument, "calibration '" + name + "': " + why);
}

// The whole (trimmed) string must be one finite decimal number: no hex, inf or nan. std::from_chars does
// not depend on the C locale.
bool parse_number(std::string_view s, double& out) {
  s = trim(s);
  if (!s.empty() && s.front() == '+') {
    s.remove_prefix(1);
    if (!s.empty() && (s.front() == '+' || s.front() == '-')) return false;
  }
  if (s.empty()) return false;
  const char* end = s.data() + s.size();
  auto [ptr, ec] = std::from_chars(s.data(), end, out, std::chars_format::general);
  return ec == std::errc() && ptr == end && std::isfinite(out);
}

}  // namespace

void throw_calib_error(const std::string& name, const std::string& key, const std::string& why) {
  fail(name, "key '" + key + "' " + why);
}

MiddleburyCalib parse_middlebury_calib(const std::string& text, const std::string& name) {
  if (text.size() > kMaxCalibBytes)
    fail(name, "is " + std::to_string(text.size()) + " bytes, more than a calib.txt can be (" +
                   std::to_string(kMaxCalibBytes) + ")");
  MiddleburyCalib c;
  bool have_cam0 = false, have_baseline = false;
  std::vector<std::string> seen;
  std::string_view all(text);
  std::size_t line_no = 0;
  for (std::size_t pos = 0; pos <= all.size();) {
    std::size_t nl = all.find('\n', pos);
    if (nl == std::string_view::npos) nl = all.size();
    std::string_view line = trim(all.substr(pos, nl - pos));
    pos = nl + 1;
    ++line_no;
    if (line.empty()) continue;
    std::size_t eq = line.find('=');
    std::string_view key_v = eq == std::string_view::npos ? std::string_view{} : trim(line.substr(0, eq));
    if (key_v.empty())
      fail(name, "line " + std::to_string(line_no) + " " + quote(line) + " is not key=value");
    const std::string key(key_v);
    const std::string_view value = trim(line.substr(eq + 1));
    for (const std::string& k : seen)
      if (k == key) throw_calib_error(name, k, "appears twice");
    seen.push_back(key);

    auto number = [&]() {
      double x;
      if (!parse_number(value, x)) throw_calib_error(name, key, "is not a number: " + quote(value));
      return x;
    };
    auto positive_int = [&]() {
      double x = number();
      if (x < 1 || x > double(1 << 20) || x != std::floor(x))
        throw_calib_error(name, key, "is not a positive integer: " + quote(value));
      return int(x);
    };

    if (key == "cam0") {
      // [f 0 cx; 0 f cy; 0 0 1]: three rows of three numbers
      const std::string shape = "is not a 3x3 matrix [f 0 cx; 0 f cy; 0 0 1]: " + quote(value);
      if (value.size() < 2 || value.front() != '[' || value.back() != ']') throw_calib_error(name, key, shape);
      std::string_view body = value.substr(1, value.size() - 2);
      double m[9];
      int n = 0, rows = 0;
      for (std::size_t rp = 0; rp <= body.size();) {
        std::size_t semi = body.find(';', rp);
        if (semi == std::string_view::npos) semi = body.size();
        std::string_view row = body.substr(rp, semi - rp);
        rp = semi + 1;
        if (++rows > 3) throw_calib_error(name, key, shape);
        int in_row = 0;
        for (std::size_t tp = 0;;) {
          tp = row.find_first_not_of(" \t\r\f\v", tp);
          if (tp == std::string_view::npos) break;
          std::size_t te = row.find_first_of(" \t\r\f\v", tp);
          if (te == std::string_view::npos) te = row.size();
          std::string_view tok = row.substr(tp, te - tp);
          tp = te;
          if (++in_row > 3) throw_calib_error(name, key, shape);
          if (!parse_number(tok, m[n])) throw_calib_error(name, key, "has a non-number " + quote(tok));
          ++n;
        }
        if (in_row != 3) throw_calib_error(name, key, shape);
      }
      if (rows != 3 || n != 9) throw_calib_error(name, key, shape);
      if (!(m[0] > 0)) throw_calib_error(name, key, "focal length must be positive: " + quote(value));
      // A subnormal focal length (1e-320) gives depths of 0 or inf in float for any baseline.
      if (!std::isnormal(m[0])) throw_calib_error(name, key, "focal length is too small to use: " + quote(value));
      c.focal = m[0], c.cx = m[2], c.cy = m[5];
      have_cam0 = true;
    } else if (key == "baseline") {
      c.baseline_mm = number();
      if (!(c.baseline_mm > 0)) throw_calib_error(name, key, "is not positive: " + quote(value));
      if (!std::isnormal(c.baseline_mm)) throw_calib_error(name, key, "is too small to use: " + quote(value));
      have_baseline = true;
    } else if (key == "doffs") {
      c.doffs = number();
    } else if (key == "width") {
      c.width = positive_int();
    } else if (key == "height") {
      c.height = positive_int();
    } else if (key == "ndisp") {
      c.ndisp = positive_int();
    }
  }
  if (!have_cam0) throw_calib_error(name, "cam0", "is missing (cam0=[f 0 cx; 0 f cy; 0 0 1])");
  if (!have_baseline) throw_calib_error(name, "baseline", "is missing (baseline=B in mm)");
  return c;
}

MiddleburyCalib read_middlebury_calib_file(const std::string& path) {
  check_input_file(path, "calibration");  // a FIFO would block; the size is capped below
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(ErrorCode::Io, "cannot open calibration '" + path + "'");
  std::string text;
  char buf[4096];
  while (in.read(buf, sizeof buf) || in.gcount() > 0) {
    text.append(buf, std::size_t(in.gcount()));
    if (text.size() > kMaxCalibBytes) break;  // parse refuses it by size; no need to read the rest
  }
  if (in.bad()) throw Error(ErrorCode::Io, "cannot read calibration '" + path + "'");
  return parse_middlebury_calib(text, path);
}

}  // namespace psmnet::io
