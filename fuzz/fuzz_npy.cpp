// libFuzzer target npy: arbitrary bytes as a .npy file (io::parse_npy, the parser behind read_npy).
// See fuzz_entry.hpp for what one input goes through; scripts/fuzz.sh builds and runs it.
#include "fuzz_entry.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  psmnet::fuzz::run_npy(data, size);
  return 0;
}
