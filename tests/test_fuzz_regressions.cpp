// Replays inputs through the fuzz targets' own entry points (fuzz/fuzz_entry.hpp): every input that a
// fuzzer once crashed on (tests/data/fuzz_regressions/<target>/), the committed seed corpus (fuzz/seeds/)
// and the hostile fixtures. Each must load or be refused with a psmnet::Error: any other exception fails
// the test, a crash or (in the scripts/sanitize.sh build) a sanitizer report fails the run. No OpenCL.
#include <catch2/catch.hpp>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "../fuzz/fuzz_entry.hpp"

namespace fs = std::filesystem;

namespace {

using Entry = void (*)(const std::uint8_t*, std::size_t);

const std::string kData = PSMNET_TEST_DATA;
const std::string kSeeds = kData + "/../../fuzz/seeds";

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  REQUIRE(in);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

// Feeds every regular file in `dir` to `entry`; returns how many there were (0 if `dir` is absent).
std::size_t replay_dir(const std::string& dir, Entry entry) {
  std::size_t n = 0;
  if (!fs::is_directory(dir)) return 0;
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.is_regular_file()) files.push_back(e.path());
  std::sort(files.begin(), files.end());
  for (const fs::path& p : files) {
    INFO("input " << p.string());
    const std::string bytes = slurp(p);
    REQUIRE_NOTHROW(entry(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size()));
    ++n;
  }
  return n;
}

}  // namespace

TEST_CASE("fuzz regressions: every kept crashing input is refused or loaded, never crashes", "[fuzz_regressions]") {
  struct Target {
    const char* name;
    Entry entry;
  };
  const Target targets[] = {{"checkpoint_zip", psmnet::fuzz::run_checkpoint},
                            {"checkpoint_legacy", psmnet::fuzz::run_checkpoint},
                            {"unpickler", psmnet::fuzz::run_unpickler},
                            {"npy", psmnet::fuzz::run_npy},
                            {"pfm", psmnet::fuzz::run_pfm},
                            {"calib", psmnet::fuzz::run_calib}};
  std::size_t total = 0;
  for (const Target& t : targets) total += replay_dir(kData + "/fuzz_regressions/" + t.name, t.entry);
  CHECK(total > 0);
}

TEST_CASE("fuzz regressions: the seed corpus and the hostile fixtures go through every entry point", "[fuzz_regressions]") {
  // Every file through every entry point: a checkpoint handed to the npy parser must be refused as cleanly
  // as one handed to the checkpoint reader.
  const Entry entries[] = {psmnet::fuzz::run_checkpoint, psmnet::fuzz::run_unpickler, psmnet::fuzz::run_npy,
                           psmnet::fuzz::run_pfm, psmnet::fuzz::run_calib};
  std::size_t n = 0;
  for (Entry e : entries) {
    for (const char* t : {"unpickler", "npy", "pfm", "calib"}) n += replay_dir(kSeeds + "/" + t, e);
    n += replay_dir(kData + "/tiny", e);
    n += replay_dir(kData + "/hostile", e);
  }
  CHECK(n > 5 * 40);
}

TEST_CASE("fuzz regressions: a PFM that ends right after its scale is refused as truncated", "[fuzz_regressions]") {
  // The first fuzz_pfm finding (read before the buffer); the message is part of the fix.
  try {
    psmnet::io::parse_pfm(std::string("Pf\n1 3\n999919"), "x.pfm");
    FAIL("parse_pfm accepted a file without data");
  } catch (const psmnet::Error& e) {
    CHECK(e.code() == psmnet::ErrorCode::InvalidArgument);
    CHECK(std::string(e.what()).find("truncated") != std::string::npos);
  }
}
