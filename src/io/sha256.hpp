// SHA-256 (FIPS 180-4), small and dependency-free: eval records the checkpoint's digest so that shards
// of different weights are never merged, whatever the files are called.
#pragma once
#include <cstddef>
#include <cstdint>
#include <string>

namespace psmnet::io {

class Sha256 {
 public:
  Sha256();
  void update(const void* data, std::size_t size);
  // The digest as 64 lower-case hex digits; the object must not be updated afterwards.
  std::string hex();

 private:
  void block(const std::uint8_t* p);
  std::uint32_t h_[8];
  std::uint8_t buf_[64];
  std::size_t used_ = 0;
  std::uint64_t bytes_ = 0;
};

// The SHA-256 of a file's bytes as hex. Throws psmnet::Error(Io) naming the file when it cannot be read
// (a FIFO or folder is refused before it is opened).
std::string sha256_file(const std::string& path);

}  // namespace psmnet::io
