// libFuzzer target: arbitrary bytes as a .pfm file (io::parse_pfm, the parser behind read_pfm).
#include <cstddef>
#include <cstdint>
#include <string>

#include "io/array_io.hpp"
#include "psmnet/error.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  try {
    psmnet::io::parse_pfm(std::string(reinterpret_cast<const char*>(data), size), "fuzz.pfm");
  } catch (const psmnet::Error&) {
  }
  return 0;
}
