// libFuzzer target calib: arbitrary bytes as a Middlebury calib.txt (io::parse_middlebury_calib, the
// parser behind eval's and infer --calib's readers). See fuzz_entry.hpp for what one input goes through;
// scripts/fuzz.sh builds and runs it.
#include "fuzz_entry.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  psmnet::fuzz::run_calib(data, size);
  return 0;
}
