// The zip container of torch.save's current format, read from memory through libzip: entries by name, each
// checked (stored uncompressed, as torch.save writes them, and no larger than the file) before anything is
// allocated, read to its end so that libzip verifies the CRC. Every problem is Error(BadCheckpoint) with
// the caller's prefix (the file name).
#pragma once
#include <zip.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "checkpoint/unpickler.hpp"
#include "psmnet/error.hpp"

namespace psmnet {

struct ZipCloser {
  void operator()(zip_t* z) const { zip_discard(z); }
};

class ZipReader {
 public:
  // The archive in data[0, size), which must outlive the reader; prefix starts every error message.
  ZipReader(const std::uint8_t* data, std::size_t size, const std::string& prefix);

  zip_t* get() const { return zip_.get(); }

  // Index of an entry, or -1.
  zip_int64_t locate(const std::string& name) const { return zip_name_locate(zip_.get(), name.c_str(), ZIP_FL_ENC_RAW); }

  // The size of entry `index` (named `name` in errors), checked as said above.
  zip_uint64_t entry_size(zip_int64_t index, const std::string& name) const;

  // The entry's bytes, CRC-checked.
  std::vector<std::uint8_t> read(zip_int64_t index, const std::string& name, zip_uint64_t size) const;

 private:
  [[noreturn]] void fail(const std::string& msg) const { throw Error(ErrorCode::BadCheckpoint, prefix_ + msg); }
  std::unique_ptr<zip_t, ZipCloser> zip_;
  std::string prefix_;
  std::size_t file_size_;
};

}  // namespace psmnet
