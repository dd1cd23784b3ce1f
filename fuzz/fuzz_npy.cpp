// libFuzzer target: arbitrary bytes as a .npy file (io::parse_npy, the parser behind read_npy).
#include <cstddef>
#include <cstdint>
#include <string>

#include "io/array_io.hpp"
#include "psmnet/error.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  try {
    psmnet::io::parse_npy(std::string(reinterpret_cast<const char*>(data), size), "fuzz.npy");
  } catch (const psmnet::Error&) {
  }
  return 0;
}
