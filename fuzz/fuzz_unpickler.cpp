// libFuzzer target unpickler: raw pickle bytes straight into the restricted unpickler.
// See fuzz_entry.hpp for what one input goes through; scripts/fuzz.sh builds and runs it.
#include "fuzz_entry.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  psmnet::fuzz::run_unpickler(data, size);
  return 0;
}
