// libFuzzer target: arbitrary bytes as a whole checkpoint file, seeded with zip-format checkpoints
// (torch.save >= 1.6). Every input must end in a Checkpoint or a psmnet::Error; anything else (a crash,
// a sanitizer report, another exception type) is a finding.
#include <cstddef>
#include <cstdint>
#include <string>

#include "checkpoint/checkpoint.hpp"
#include "psmnet/error.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  try {
    psmnet::load_checkpoint_from_memory(std::string(reinterpret_cast<const char*>(data), size), "fuzz.tar");
  } catch (const psmnet::Error&) {
  }
  return 0;
}
