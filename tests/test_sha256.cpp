// io::Sha256 (eval records the checkpoint's digest) against the FIPS 180-2 examples and sha256sum.
#include <catch2/catch.hpp>
#include <algorithm>
#include <string>

#include "io/sha256.hpp"
#include "psmnet/error.hpp"

namespace {
std::string sha(const std::string& s, std::size_t chunk = 0) {
  psmnet::io::Sha256 h;
  if (chunk == 0) chunk = s.size() + 1;
  for (std::size_t i = 0; i < s.size(); i += chunk) h.update(s.data() + i, std::min(chunk, s.size() - i));
  return h.hex();
}
}  // namespace

TEST_CASE("sha256: the FIPS 180-2 examples, in one piece and in odd chunks", "[sha256]") {
  CHECK(sha("") == "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  CHECK(sha("abc") == "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  const std::string two_blocks = "abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq";  // 56 bytes: padding spills
  CHECK(sha(two_blocks) == "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
  CHECK(sha(two_blocks, 7) == "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
  const std::string million(1000000, 'a');
  CHECK(sha(million, 4099) == "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
}

TEST_CASE("sha256_file: the test checkpoint's digest as sha256sum gives it, and a folder is an Io error", "[sha256]") {
  const std::string data = PSMNET_TEST_DATA;
  CHECK(psmnet::io::sha256_file(data + "/psmnet_stackhourglass_seed1.tar") ==
        "b36a53f1dcc4d61023a323b67cf8a672671a593e4f0d87e08df344bbf7af25b8");
  try {
    psmnet::io::sha256_file(data);
    FAIL("a folder was hashed");
  } catch (const psmnet::Error& e) {
    CHECK(e.code() == psmnet::ErrorCode::Io);
  }
}
