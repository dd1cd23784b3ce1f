#include "checkpoint/zip_reader.hpp"

namespace psmnet {

using pickle::quote;

ZipReader::ZipReader(const std::uint8_t* data, std::size_t size, const std::string& prefix) : prefix_(prefix), file_size_(size) {
  zip_error_t err;
  zip_error_init(&err);
  zip_source_t* src = zip_source_buffer_create(data, size, 0, &err);
  if (!src) {
    std::string msg = zip_error_strerror(&err);
    zip_error_fini(&err);
    fail("cannot read zip archive (libzip: " + msg + ")");
  }
  zip_t* z = zip_open_from_source(src, ZIP_RDONLY | ZIP_CHECKCONS, &err);
  if (!z) {
    std::string msg = zip_error_strerror(&err);
    zip_source_free(src);
    zip_error_fini(&err);
    fail("truncated or corrupt zip archive (libzip: " + msg + ")");
  }
  zip_error_fini(&err);
  zip_.reset(z);
}

zip_uint64_t ZipReader::entry_size(zip_int64_t index, const std::string& name) const {
  zip_stat_t st;
  zip_stat_init(&st);
  if (zip_stat_index(zip_.get(), zip_uint64_t(index), ZIP_FL_ENC_RAW, &st) != 0 || !(st.valid & ZIP_STAT_SIZE) ||
      !(st.valid & ZIP_STAT_COMP_SIZE) || !(st.valid & ZIP_STAT_COMP_METHOD))
    fail("cannot stat zip entry " + quote(name));
  // torch.save stores every record uncompressed. Refusing compression keeps what an entry may claim
  // bounded by the file itself (a deflated record could expand ~1000x) before anything is allocated.
  if (st.comp_method != ZIP_CM_STORE)
    fail("zip entry " + quote(name) + " is compressed (method " + std::to_string(st.comp_method) +
                     "); PyTorch checkpoints store their records uncompressed");
  if (st.size != st.comp_size || st.size > file_size_)
    fail("zip entry " + quote(name) + " declares an impossible size " + std::to_string(st.size));
  return st.size;
}

std::vector<std::uint8_t> ZipReader::read(zip_int64_t index, const std::string& name, zip_uint64_t size) const {
  std::vector<std::uint8_t> buf(static_cast<std::size_t>(size));
  zip_file_t* f = zip_fopen_index(zip_.get(), zip_uint64_t(index), 0);
  if (!f) fail("cannot open zip entry " + quote(name) + " (libzip: " + zip_error_strerror(zip_get_error(zip_.get())) + ")");
  zip_uint64_t got = 0;
  std::string error;
  while (got < size) {
    const zip_int64_t n = zip_fread(f, buf.data() + got, size - got);
    if (n < 0) {
      error = zip_error_strerror(zip_file_get_error(f));
      break;
    }
    if (n == 0) break;
    got += zip_uint64_t(n);
  }
  if (error.empty() && got == size) {
    // Read to the end so that libzip verifies the CRC.
    std::uint8_t extra;
    const zip_int64_t n = zip_fread(f, &extra, 1);
    if (n < 0) error = zip_error_strerror(zip_file_get_error(f));
    else if (n > 0) error = "entry longer than declared";
  }
  zip_fclose(f);
  if (!error.empty()) fail("zip entry " + quote(name) + " is corrupt (libzip: " + error + ")");
  if (got != size) fail("zip entry " + quote(name) + " is truncated (" + std::to_string(got) + " of " + std::to_string(size) + " bytes)");
  return buf;
}

}  // namespace psmnet
