#include "io/array_io.hpp"

#include <cerrno>
#include <cstdint>
#include <cstdlib>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <limits>
#include <sstream>

#include "io/files.hpp"
#include "psmnet/error.hpp"

namespace psmnet::io {
namespace {

std::string read_all(const std::string& path) {
  check_input_file(path, "input");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(ErrorCode::Io, "cannot open '" + path + "'");
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

[[noreturn]] void bad(const std::string& path, const std::string& what) {
  throw Error(ErrorCode::InvalidArgument, "'" + path + "' " + what);
}

std::size_t element_count(const std::vector<int>& shape, const std::string& path) {
  std::size_t n = 1;
  for (int d : shape) {
    if (d < 0 || (d > 0 && n > std::numeric_limits<std::size_t>::max() / 4 / std::size_t(d)))
      bad(path, "has an invalid shape");
    n *= std::size_t(d);
  }
  return n;
}

}  // namespace

FloatArray read_npy(const std::string& path) { return parse_npy(read_all(path), path); }

FloatArray parse_npy(const std::string& s, const std::string& path) {
  if (s.size() < 10 || s.compare(0, 6, "\x93NUMPY") != 0) bad(path, "is not a .npy file");
  std::size_t header_len = 0, start = 0;
  if (s[6] == 1) {
    header_len = std::uint8_t(s[8]) | (std::size_t(std::uint8_t(s[9])) << 8);
    start = 10;
  } else if (s[6] == 2 || s[6] == 3) {
    if (s.size() < 12) bad(path, "is a truncated .npy file");
    header_len = 0;
    for (int i = 0; i < 4; ++i) header_len |= std::size_t(std::uint8_t(s[8 + i])) << (8 * i);
    start = 12;
  } else {
    bad(path, "has an unsupported .npy version");
  }
  if (start + header_len > s.size()) bad(path, "is a truncated .npy file");
  std::string header = s.substr(start, header_len);
  if (header.find("'descr': '<f4'") == std::string::npos) bad(path, "is not a little-endian float32 .npy");
  if (header.find("'fortran_order': False") == std::string::npos) bad(path, "is not C-ordered");
  auto lp = header.find("'shape': (");
  if (lp == std::string::npos) bad(path, "has no shape in its .npy header");
  auto rp = header.find(')', lp);
  if (rp == std::string::npos) bad(path, "has a malformed .npy header");
  FloatArray a;
  std::string dims = header.substr(lp + 10, rp - lp - 10);
  std::stringstream ds(dims);
  std::string tok;
  while (std::getline(ds, tok, ',')) {
    if (tok.find_first_not_of(" ") == std::string::npos) continue;
    long v = std::strtol(tok.c_str(), nullptr, 10);
    if (v < 0 || v > std::numeric_limits<int>::max()) bad(path, "has an invalid shape");
    a.shape.push_back(int(v));
  }
  std::size_t n = element_count(a.shape, path);
  std::size_t data_start = start + header_len;
  if (s.size() - data_start != n * sizeof(float)) bad(path, "holds " + std::to_string(s.size() - data_start) +
                                                          " data bytes, its shape needs " + std::to_string(n * 4));
  a.data.resize(n);
  if (n) std::memcpy(a.data.data(), s.data() + data_start, n * sizeof(float));
  return a;
}

void write_npy(const std::string& path, const FloatArray& a) {
  std::string shape;
  for (int d : a.shape) shape += std::to_string(d) + ", ";
  if (a.shape.size() > 1) shape.erase(shape.size() - 2, 1);  // "(H, W)" but "(N,)" for one dimension
  if (!shape.empty() && shape.back() == ' ') shape.pop_back();
  std::string header = "{'descr': '<f4', 'fortran_order': False, 'shape': (" + shape + "), }";
  std::size_t total = 10 + header.size() + 1;
  header.append((64 - total % 64) % 64, ' ');
  header.push_back('\n');
  std::string out = std::string("\x93NUMPY\x01\x00", 8);
  out.push_back(char(header.size() & 0xff));
  out.push_back(char(header.size() >> 8));
  out += header;
  out.append(reinterpret_cast<const char*>(a.data.data()), a.data.size() * sizeof(float));
  write_file_atomic(path, out);
}

FloatArray read_pfm(const std::string& path) { return parse_pfm(read_all(path), path); }

FloatArray parse_pfm(const std::string& s, const std::string& path) {
  std::istringstream in(s);
  std::string magic;
  int w = 0, h = 0;
  double scale = 0;
  in >> magic >> w >> h >> scale;
  if (!in || magic != "Pf") bad(path, "is not a single-channel PFM file");
  if (w <= 0 || h <= 0 || w > (1 << 16) || h > (1 << 16)) bad(path, "declares an invalid PFM size");
  in.get();  // the single whitespace after the scale
  // A file that ends right after the scale leaves the stream failed and tellg() at -1; taken as a size_t
  // that start made `start + n * 4` wrap around and the rows be read from before the buffer (found by
  // fuzz/fuzz_pfm, tests/data/fuzz_regressions/pfm/). Check the position and compare without overflow.
  const std::streamoff pos = in.tellg();
  if (!in || pos < 0 || std::size_t(pos) > s.size()) bad(path, "is a truncated PFM file");
  const std::size_t start = std::size_t(pos);
  const std::size_t n = std::size_t(w) * std::size_t(h);
  if ((s.size() - start) / 4 < n) bad(path, "is a truncated PFM file");
  FloatArray a;
  a.shape = {h, w};
  a.data.resize(n);
  bool big_endian = scale > 0;
  for (int y = 0; y < h; ++y) {
    const char* row = s.data() + start + std::size_t(h - 1 - y) * w * 4;  // bottom row first on disk
    for (int x = 0; x < w; ++x) {
      std::uint8_t b[4];
      std::memcpy(b, row + x * 4, 4);
      if (big_endian) std::swap(b[0], b[3]), std::swap(b[1], b[2]);
      std::memcpy(&a.data[std::size_t(y) * w + x], b, 4);
    }
  }
  return a;
}

void write_pfm(const std::string& path, int height, int width, const float* data) {
  std::string out = "Pf\n" + std::to_string(width) + " " + std::to_string(height) + "\n-1\n";
  for (int y = height - 1; y >= 0; --y)
    out.append(reinterpret_cast<const char*>(data + std::size_t(y) * width), std::size_t(width) * sizeof(float));
  write_file_atomic(path, out);
}

}  // namespace psmnet::io
