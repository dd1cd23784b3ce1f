// libFuzzer target checkpoint_zip: arbitrary bytes as a checkpoint file, seeded with zip-format
// checkpoints (torch.save >= 1.6).
// See fuzz_entry.hpp for what one input goes through; scripts/fuzz.sh builds and runs it.
#include "fuzz_entry.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  psmnet::fuzz::run_checkpoint(data, size);
  return 0;
}
