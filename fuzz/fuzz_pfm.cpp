// libFuzzer target pfm: arbitrary bytes as a .pfm file (io::parse_pfm, the parser behind read_pfm).
// See fuzz_entry.hpp for what one input goes through; scripts/fuzz.sh builds and runs it.
#include "fuzz_entry.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  psmnet::fuzz::run_pfm(data, size);
  return 0;
}
