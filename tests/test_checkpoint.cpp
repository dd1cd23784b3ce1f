// Tests for the PyTorch checkpoint reader: the fixture checkpoints (zip and legacy), the small synthetic
// checkpoints written by tests/data/make_hostile.py, and hostile or malformed inputs, all of which must be
// refused with ErrorCode::BadCheckpoint and a one-line message naming the problem and the path.
#include <catch2/catch.hpp>

#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "checkpoint/checkpoint.hpp"
#include "psmnet/error.hpp"

using namespace psmnet;
namespace fs = std::filesystem;

namespace {

const std::string kData = PSMNET_TEST_DATA;
const std::string kStackhourglass = kData + "/psmnet_stackhourglass_seed1.tar";
const std::string kBasic = kData + "/psmnet_basic_seed1.tar";
const std::string kBasicLegacy = kData + "/psmnet_basic_seed1_legacy.tar";
// The file the code-execution payloads in tests/data/hostile would create (see make_hostile.py).
const std::string kPwnedMarker = "/tmp/psmnet_pwned_5f1c9e0a7b3d";

std::string hostile(const std::string& name) { return kData + "/hostile/" + name; }
std::string tiny(const std::string& name) { return kData + "/tiny/" + name; }

std::vector<std::uint8_t> read_bytes(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  REQUIRE(f.good());
  return std::vector<std::uint8_t>(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

void write_bytes(const std::string& path, const std::uint8_t* data, std::size_t n) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f.write(reinterpret_cast<const char*>(data), std::streamsize(n));
  REQUIRE(f.good());
}

// A scratch directory removed at the end of the test case; in memory (/dev/shm) where there is one, as
// the truncation and corruption tests write thousands of small files.
struct TempDir {
  fs::path path;
  TempDir() {
    std::error_code ec;
    const fs::path base = fs::is_directory("/dev/shm", ec) && ::access("/dev/shm", W_OK) == 0 ? fs::path("/dev/shm")
                                                                                               : fs::temp_directory_path();
    path = base / ("psmnet_ckpt_test_" + std::to_string(::getpid()));
    fs::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
  std::string file(const std::string& name) const { return (path / name).string(); }
};

// Loads `path` expecting a BadCheckpoint whose message names the path and contains `phrase`; returns the
// message.
std::string expect_refused(const std::string& path, const std::string& phrase) {
  INFO("file: " << path);
  try {
    load_checkpoint(path);
  } catch (const Error& e) {
    const std::string msg = e.what();
    INFO("message: " << msg);
    CHECK(e.code() == ErrorCode::BadCheckpoint);
    CHECK_THAT(msg, Catch::Contains(phrase));
    CHECK_THAT(msg, Catch::Contains(path));
    CHECK(msg.find('\n') == std::string::npos);
    return msg;
  }
  FAIL_CHECK("load_checkpoint accepted a bad file");
  return "";
}

std::int64_t numel(const std::vector<std::int64_t>& shape) {
  std::int64_t n = 1;
  for (std::int64_t s : shape) n *= s;
  return n;
}

bool is_bn_statistic(const std::string& key) {
  return key.find("running_mean") != std::string::npos || key.find("running_var") != std::string::npos;
}

std::int64_t parameter_count(const Checkpoint& ck) {
  std::int64_t n = 0;
  for (const auto& [key, t] : ck.tensors) {
    const bool weight_or_bias = key.size() >= 6 && (key.compare(key.size() - 6, 6, "weight") == 0 ||
                                                    key.compare(key.size() - 4, 4, "bias") == 0);
    if (weight_or_bias && !is_bn_statistic(key)) n += std::int64_t(t.data.size());
  }
  return n;
}

void check_well_formed(const Checkpoint& ck) {
  for (const auto& [key, t] : ck.tensors) {
    INFO(key);
    CHECK(key.rfind("module.", 0) == std::string::npos);
    CHECK(key.find("num_batches_tracked") == std::string::npos);
    CHECK(std::int64_t(t.data.size()) == numel(t.shape));
  }
}

// Data bytes of a zip entry, found without libzip through the central directory (for the size and the
// local header offset; torch.save writes data descriptors, so local headers carry no sizes) and the
// local file header. STORED entries only, which is what torch.save writes.
std::vector<std::uint8_t> raw_zip_entry(const std::vector<std::uint8_t>& zip, const std::string& name) {
  auto u16 = [&](std::size_t p) { return std::size_t(zip[p] | (zip[p + 1] << 8)); };
  auto u32 = [&](std::size_t p) { return std::size_t(u16(p) | (u16(p + 2) << 16)); };
  for (std::size_t p = 0; p + 46 <= zip.size(); ++p) {
    if (zip[p] != 'P' || zip[p + 1] != 'K' || zip[p + 2] != 1 || zip[p + 3] != 2) continue;
    const std::size_t method = u16(p + 10), size = u32(p + 20), name_len = u16(p + 28);
    const std::size_t local = u32(p + 42);
    if (p + 46 + name_len > zip.size()) break;
    if (std::string(zip.begin() + std::ptrdiff_t(p + 46), zip.begin() + std::ptrdiff_t(p + 46 + name_len)) != name) continue;
    REQUIRE(method == 0);
    REQUIRE(local + 30 <= zip.size());
    REQUIRE(u32(local) == 0x04034b50u);
    const std::size_t data = local + 30 + u16(local + 26) + u16(local + 28);
    REQUIRE(data + size <= zip.size());
    return std::vector<std::uint8_t>(zip.begin() + std::ptrdiff_t(data), zip.begin() + std::ptrdiff_t(data + size));
  }
  FAIL("zip entry " << name << " not found");
  return {};
}

std::uint32_t bits(float f) {
  std::uint32_t u;
  std::memcpy(&u, &f, sizeof u);
  return u;
}

}  // namespace

TEST_CASE("stackhourglass zip checkpoint: tensors, shapes and parameter count", "[checkpoint]") {
  const Checkpoint ck = load_checkpoint(kStackhourglass);
  CHECK(ck.format == "zip");
  // The state_dict holds 514 entries, 85 of them BatchNorm num_batches_tracked (dropped).
  CHECK(ck.tensors.size() == 514 - 85);
  check_well_formed(ck);
  CHECK(parameter_count(ck) == 5224768);
  CHECK(ck.tensors.at("feature_extraction.firstconv.0.0.weight").shape == std::vector<std::int64_t>{32, 3, 3, 3});
  CHECK(ck.tensors.at("classif3.2.weight").shape == std::vector<std::int64_t>{1, 32, 3, 3, 3});
  CHECK(ck.tensors.at("feature_extraction.firstconv.0.1.running_var").shape == std::vector<std::int64_t>{32});
  CHECK(ck.tensors.count("feature_extraction.firstconv.0.1.num_batches_tracked") == 0);
}

TEST_CASE("stackhourglass values match the raw storage bytes in the zip", "[checkpoint]") {
  const Checkpoint ck = load_checkpoint(kStackhourglass);
  const HostTensor& w = ck.tensors.at("feature_extraction.firstconv.0.0.weight");
  REQUIRE(w.data.size() == 864);
  // Storage key '0' holds this (contiguous) tensor: see `pickletools.dis` of data.pkl.
  const std::vector<std::uint8_t> raw =
      raw_zip_entry(read_bytes(kStackhourglass), "psmnet_stackhourglass_seed1/data/0");
  REQUIRE(raw.size() == 864 * sizeof(float));
  std::vector<float> expect(864);
  std::memcpy(expect.data(), raw.data(), raw.size());
  CHECK(std::memcmp(w.data.data(), expect.data(), raw.size()) == 0);
  // First and last elements, as printed by Python's struct.unpack('<f') on that entry.
  CHECK(w.data.front() == 0.04562149569392204f);
  CHECK(w.data.back() == 0.03624136000871658f);
  const HostTensor& last = ck.tensors.at("classif3.2.weight");
  CHECK(last.data.front() == 0.09294358640909195f);
  CHECK(last.data.back() == -0.07908354699611664f);
}

TEST_CASE("basic zip checkpoint: tensors and parameter count", "[checkpoint]") {
  const Checkpoint ck = load_checkpoint(kBasic);
  CHECK(ck.format == "zip");
  CHECK(ck.tensors.size() == 428 - 71);
  check_well_formed(ck);
  CHECK(parameter_count(ck) == 3672896);
  const HostTensor& w = ck.tensors.at("feature_extraction.firstconv.0.0.weight");
  CHECK(w.data.front() == 0.04207019507884979f);
  CHECK(w.data.back() == 0.07232502847909927f);
}

TEST_CASE("basic zip and legacy checkpoints give identical tensors", "[checkpoint]") {
  const Checkpoint zip = load_checkpoint(kBasic);
  const Checkpoint legacy = load_checkpoint(kBasicLegacy);
  CHECK(legacy.format == "legacy");
  REQUIRE(zip.tensors.size() == legacy.tensors.size());
  auto a = zip.tensors.begin();
  auto b = legacy.tensors.begin();
  for (; a != zip.tensors.end(); ++a, ++b) {
    INFO(a->first);
    REQUIRE(a->first == b->first);
    CHECK(a->second.shape == b->second.shape);
    REQUIRE(a->second.data.size() == b->second.data.size());
    CHECK(std::memcmp(a->second.data.data(), b->second.data.data(), a->second.data.size() * sizeof(float)) == 0);
  }
}

TEST_CASE("tiny checkpoints: every storage type, shared storages, offsets and strides", "[checkpoint]") {
  // Written by make_hostile.py; the same state_dict in four layouts.
  for (const std::string name : {"tiny_zip.tar", "tiny_proto4.tar", "tiny_legacy.tar", "tiny_bare_state_dict.tar"}) {
    INFO(name);
    const Checkpoint ck = load_checkpoint(tiny(name));
    CHECK(ck.format == (name == "tiny_legacy.tar" ? "legacy" : "zip"));
    check_well_formed(ck);
    const bool legacy = name == "tiny_legacy.tar";
    CHECK(ck.tensors.size() == (legacy ? 18u : 17u));  // bn.num_batches_tracked dropped
    auto t = [&](const std::string& key) -> const HostTensor& {
      INFO(key);
      REQUIRE(ck.tensors.count(key) == 1);
      return ck.tensors.at(key);
    };
    // Storage '0' = i * 0.5 - 3 (24 floats): a contiguous 2x3x2x2 weight and a bias at offset 20.
    const HostTensor& conv = t("conv.weight");
    CHECK(conv.shape == std::vector<std::int64_t>{2, 3, 2, 2});
    for (std::size_t i = 0; i < 24; ++i) CHECK(conv.data[i] == float(i) * 0.5f - 3.f);
    CHECK(t("conv.bias").data == std::vector<float>{7.f, 7.5f});
    // Storage '1' = i * i - 10 (12 floats): transposed 3x4 view (stride 1, 3), stride-0 view, odd stride.
    const HostTensor& fc = t("fc.weight");
    CHECK(fc.shape == std::vector<std::int64_t>{3, 4});
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c) {
        const int s = r + 3 * c;
        CHECK(fc.data[std::size_t(r * 4 + c)] == float(s * s - 10));
      }
    CHECK(t("fc.bias").data == std::vector<float>{-9.f, -9.f});
    CHECK(t("fc.row").shape == std::vector<std::int64_t>{1, 3});
    CHECK(t("fc.row").data == std::vector<float>{-1.f, 6.f, 15.f});
    // Other element types, converted to float32.
    CHECK(t("bn.running_mean").data == std::vector<float>{float(1.0 / 3.0), -2.5f, 0.f, 3.f});
    CHECK(t("bn.running_var").data == std::vector<float>{0.25f, 4.f});  // via _rebuild_tensor (v1)
    const std::vector<float>& half = t("half.weight").data;
    REQUIRE(half.size() == 7);
    CHECK(half[0] == 0.5f);
    CHECK(half[1] == -2.f);
    CHECK(half[2] == 65504.f);
    CHECK(half[3] == std::ldexp(1.f, -24));  // smallest half subnormal
    CHECK(std::isinf(half[4]));
    CHECK(bits(half[5]) == 0x80000000u);  // -0
    CHECK(half[6] == 0.333251953125f);     // 1/3 rounded to half
    CHECK(t("int.buf").data == std::vector<float>{-5.f, 7.f, 123456.f});
    CHECK(t("long.buf").data == std::vector<float>{-1099511627776.f, 3.f});
    CHECK(t("short.buf").data == std::vector<float>{-32768.f, 1234.f});
    CHECK(t("char.buf").data == std::vector<float>{-128.f, 127.f});
    CHECK(t("byte.buf").data == std::vector<float>{255.f, 0.f, 7.f});
    CHECK(t("bool.mask").data == std::vector<float>{1.f, 0.f, 1.f});
    // Degenerate shapes and a _rebuild_parameter wrapper.
    CHECK(t("empty").shape == std::vector<std::int64_t>{0, 3});
    CHECK(t("empty").data.empty());
    CHECK(t("scalar").shape.empty());
    CHECK(t("scalar").data == std::vector<float>{42.5f});
    CHECK(t("param").data == std::vector<float>{1.f, 2.f});
    if (legacy) {
      // A legacy storage view: elements [4, 12) of storage '0', tensor at offset 1 of the view.
      CHECK(t("view.weight").shape == std::vector<std::int64_t>{2, 3});
      CHECK(t("view.weight").data == std::vector<float>{-0.5f, 0.f, 0.5f, 1.f, 1.5f, 2.f});
    }
  }
}

TEST_CASE("code-execution payloads are refused at the GLOBAL opcode and never run", "[checkpoint]") {
  std::remove(kPwnedMarker.c_str());
  struct Case {
    const char* file;
    const char* global;
    int opcode;  // byte at the reported offset (GLOBAL 'c' or STACK_GLOBAL 0x93); -1: offset is in data.pkl
  };
  const Case cases[] = {
      {"os_system.pkl", "os.system", 'c'},
      {"os_system_legacy.tar", "os.system", 'c'},  // after a valid legacy header
      {"builtins_eval.pkl", "builtins.eval", 0x93},
      {"subprocess_popen.pkl", "subprocess.Popen", 'c'},
      {"posix_system.tar", "posix.system", -1},  // zip: the payload is inside data.pkl
      {"torch_load_from_bytes.pkl", "torch.storage._load_from_bytes", 'c'},
  };
  for (const Case& c : cases) {
    const std::string path = hostile(c.file);
    const std::string msg = expect_refused(path, std::string("refused pickle global '") + c.global + "'");
    CHECK_THAT(msg, Catch::Contains("only a PyTorch state_dict is accepted"));
    if (c.opcode >= 0) {
      // The reported position is the GLOBAL opcode itself: refused before any REDUCE.
      const std::size_t at = msg.find("at byte ");
      REQUIRE(at != std::string::npos);
      const std::size_t offset = std::stoul(msg.substr(at + 8));
      const std::vector<std::uint8_t> bytes = read_bytes(path);
      REQUIRE(offset < bytes.size());
      CHECK(int(bytes[offset]) == c.opcode);
    }
    CHECK_FALSE(fs::exists(kPwnedMarker));
  }
  // Opcodes that import and call on their own are not implemented at all; storage types cannot be called.
  expect_refused(hostile("inst_opcode.pkl"), "unsupported pickle opcode 0x69 (INST)");
  expect_refused(hostile("reduce_storage_type.pkl"), "REDUCE on torch.FloatStorage is not allowed");
  CHECK_FALSE(fs::exists(kPwnedMarker));
}

TEST_CASE("tensors that do not fit their storage are refused", "[checkpoint]") {
  expect_refused(hostile("numel_exceeds_entry.tar"), "declares 1000 elements (4000 bytes) but its zip entry holds only 16 bytes");
  expect_refused(hostile("negative_size.tar"), "tensor 'module.w' has a negative size [-1, 4]");
  expect_refused(hostile("negative_stride.tar"), "negative stride");
  expect_refused(hostile("negative_offset.tar"), "negative storage offset -2");
  expect_refused(hostile("stride_past_storage.tar"), "reaches past the end of its storage");
  expect_refused(hostile("size_overflow.tar"), "element count overflows");
  expect_refused(hostile("broadcast_view.tar"), "overlapping views are not supported");
  expect_refused(hostile("missing_storage.tar"), "storage '0' is referenced but missing from the zip");
  expect_refused(hostile("legacy_missing_storage.tar"), "storage '0' is referenced but missing from the file");
  expect_refused(hostile("legacy_bad_count.tar"), "holds 5 elements but 1 were declared");
  expect_refused(hostile("zip_bad_crc.tar"), "CRC error");
  expect_refused(hostile("zip_deflated.tar"), "is compressed (method 8)");
}

TEST_CASE("malformed pickles are refused with a named problem", "[checkpoint]") {
  expect_refused(hostile("deep_nesting.pkl"), "pickle nesting deeper than 1000 MARKs");
  expect_refused(hostile("memo_out_of_range.pkl"), "memo get of unknown index 5");
  expect_refused(hostile("huge_binunicode.pkl"), "truncated: BINUNICODE needs 4294967280 bytes but only 3 remain");
  expect_refused(hostile("huge_binbytes8.pkl"), "truncated: BINBYTES8 needs 9223372036854775808 bytes");
  CHECK_THAT(expect_refused(hostile("unknown_opcode.pkl"), "unsupported pickle opcode 0xff"), Catch::Contains("at byte 2:"));
  expect_refused(hostile("stack_underflow.pkl"), "pickle stack underflow");
  expect_refused(hostile("no_stop.pkl"), "pickle ends without STOP");
  expect_refused(hostile("cycle.pkl"), "'state_dict' is a list, not a dict");
  expect_refused(hostile("ordered_dict_work.pkl"), "too much work");
  expect_refused(hostile("no_magic.pkl"), "torch.save magic number");
}

TEST_CASE("pickles that would exhaust memory are refused by the resource caps", "[checkpoint]") {
  // Generated here rather than committed: megabytes of repeated opcodes.
  TempDir tmp;
  auto refused = [&](const std::string& name, const std::string& head, const std::string& unit, std::size_t repeat,
                     const std::string& phrase) {
    std::string bytes = "\x80\x02" + head;
    bytes.reserve(bytes.size() + unit.size() * repeat + 2);
    for (std::size_t k = 0; k < repeat; ++k) bytes += unit;
    bytes += "N.";
    const std::string path = tmp.file(name);
    write_bytes(path, reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size());
    expect_refused(path, phrase);
  };
  refused("dicts.pkl", "", "}0", 1100000, "pickle builds more than 1048576 objects");            // EMPTY_DICT POP
  refused("list.pkl", "]", "Na", 4200000, "pickle containers hold more than 4194304 values");    // NONE APPEND
  refused("memo.pkl", "N", "\x94", 1100000, "pickle memo exceeds 1048576 entries");              // MEMOIZE
  refused("stack.pkl", "", "N", 100001, "pickle stack exceeds 100000 values");                  // NONE
}

TEST_CASE("files that are not checkpoints are refused", "[checkpoint]") {
  const std::string neither = "is not a PyTorch checkpoint (neither zip nor legacy pickle format)";
  expect_refused(hostile("random.bin"), neither);
  expect_refused(hostile("image.png"), neither);
  expect_refused(kData + "/make_hostile.py", neither);
  expect_refused(hostile("empty.tar"), "file is empty");
  expect_refused(hostile("no_state_dict.tar"), "no 'state_dict' in the checkpoint (top-level keys: 'epoch', 'model')");
  expect_refused(hostile("not_a_dict.tar"), "top-level object is a list, not a dict");
  expect_refused(hostile("zip_no_folder.tar"), "not inside a top-level folder");
}

TEST_CASE("a missing file or a directory is an Io error naming the path", "[checkpoint]") {
  const std::string missing = kData + "/no_such_checkpoint.tar";
  try {
    load_checkpoint(missing);
    FAIL("loaded a missing file");
  } catch (const Error& e) {
    CHECK(e.code() == ErrorCode::Io);
    CHECK_THAT(e.what(), Catch::Contains(missing) && Catch::Contains("No such file or directory"));
  }
  try {
    load_checkpoint(kData);
    FAIL("loaded a directory");
  } catch (const Error& e) {
    CHECK(e.code() == ErrorCode::Io);
    CHECK_THAT(e.what(), Catch::Contains(kData));
  }
}

TEST_CASE("truncated checkpoints are refused", "[checkpoint]") {
  TempDir tmp;
  // First half of the real files.
  for (const std::string& src : {kBasic, kBasicLegacy}) {
    const std::vector<std::uint8_t> bytes = read_bytes(src);
    const std::string half = tmp.file("half.tar");
    write_bytes(half, bytes.data(), bytes.size() / 2);
    expect_refused(half, src == kBasic ? "truncated or corrupt zip archive" : "truncated");
  }
  // Every proper prefix of the small zip and legacy checkpoints: never accepted, never anything but
  // BadCheckpoint.
  for (const std::string name : {"tiny_zip.tar", "tiny_legacy.tar"}) {
    const std::vector<std::uint8_t> bytes = read_bytes(tiny(name));
    const std::string cut = tmp.file("cut.tar");
    std::size_t refused = 0;
    for (std::size_t n = 1; n < bytes.size(); ++n) {
      write_bytes(cut, bytes.data(), n);
      try {
        load_checkpoint(cut);
      } catch (const Error& e) {
        if (e.code() == ErrorCode::BadCheckpoint) ++refused;
      }
    }
    INFO(name);
    CHECK(refused == bytes.size() - 1);
  }
}

TEST_CASE("corrupted small checkpoints never crash", "[checkpoint]") {
  // Random byte flips in the small checkpoints: each load either succeeds or throws BadCheckpoint.
  TempDir tmp;
  std::mt19937 rng(20240611);
  const std::string out = tmp.file("mutant.tar");
  std::size_t loaded = 0, refused = 0;
  for (const std::string name : {"tiny_zip.tar", "tiny_legacy.tar", "tiny_proto4.tar"}) {
    const std::vector<std::uint8_t> original = read_bytes(tiny(name));
    for (int iter = 0; iter < 700; ++iter) {
      std::vector<std::uint8_t> bytes = original;
      const int flips = 1 + int(rng() % 3);
      for (int k = 0; k < flips; ++k) bytes[rng() % bytes.size()] = std::uint8_t(rng());
      write_bytes(out, bytes.data(), bytes.size());
      try {
        const Checkpoint ck = load_checkpoint(out);
        ++loaded;
      } catch (const Error& e) {
        INFO(e.what());
        CHECK(e.code() == ErrorCode::BadCheckpoint);
        ++refused;
      }
    }
  }
  CHECK(loaded + refused == 2100);
  CHECK(refused > 0);
}

TEST_CASE("checkpoints saved from a GPU (torch.cuda storages at cuda:0) load", "[checkpoint]") {
  for (const std::string name : {"tiny_cuda_legacy.tar", "tiny_cuda_zip.tar"}) {
    INFO(name);
    psmnet::Checkpoint ck = psmnet::load_checkpoint(std::string(PSMNET_TEST_DATA) + "/tiny/" + name);
    REQUIRE(ck.tensors.size() == 1);  // num_batches_tracked dropped
    const auto& w = ck.tensors.at("conv.weight");
    CHECK(w.shape == std::vector<int64_t>{2, 2});
    CHECK(w.data == std::vector<float>{0.5f, -1.5f, 2.0f, 4.0f});
  }
}
