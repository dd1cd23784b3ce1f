#include "checkpoint/checkpoint.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zip.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <limits>
#include <memory>
#include <unordered_map>
#include <unordered_set>

#include "checkpoint/unpickler.hpp"
#include "checkpoint/zip_reader.hpp"
#include "psmnet/error.hpp"

#if !defined(__BYTE_ORDER__) || __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "the checkpoint reader assumes a little-endian host (PyTorch storages are little-endian)"
#endif

namespace psmnet {

namespace {

using pickle::GlobalId;
using pickle::Kind;
using pickle::quote;
using pickle::StorageRef;
using pickle::TensorRef;
using pickle::Unpickler;
using pickle::Value;

constexpr std::size_t kMaxStorageKey = 256;
constexpr std::size_t kMaxStateDictKey = 1024;
// The float32 tensors produced may exceed the stored elements only through overlapping views (shared
// storages, tied weights); more than this factor is refused so that a small file cannot demand a huge
// allocation.
constexpr std::int64_t kMaxViewAmplification = 4;

// The torch.save legacy magic number 0x1950a86a20f9469cfc6c, little-endian.
const std::vector<std::uint8_t> kLegacyMagic = {0x6c, 0xfc, 0x9c, 0x46, 0xf9, 0x20, 0x6a, 0xa8, 0x50, 0x19};
constexpr std::int64_t kLegacyProtocol = 1001;

[[noreturn]] void bad(const std::string& prefix, const std::string& msg) {
  throw Error(ErrorCode::BadCheckpoint, prefix + msg);
}

std::vector<std::uint8_t> read_file(const std::string& path, const std::string& prefix) {
  // O_NONBLOCK: opening a FIFO with no writer returns at once (and is refused below) instead of waiting
  // for ever; it changes nothing for a regular file.
  const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_NOCTTY | O_CLOEXEC);
  if (fd < 0) throw Error(ErrorCode::Io, prefix + "cannot open (" + std::strerror(errno) + ")");
  struct FdCloser {
    int fd;
    ~FdCloser() { ::close(fd); }
  } closer{fd};
  struct stat st {};
  if (::fstat(fd, &st) != 0) throw Error(ErrorCode::Io, prefix + "cannot stat (" + std::strerror(errno) + ")");
  if (!S_ISREG(st.st_mode))
    throw Error(ErrorCode::Io, prefix + "is not a regular file" + (S_ISFIFO(st.st_mode) ? " (a FIFO)" : ""));
  std::vector<std::uint8_t> data(static_cast<std::size_t>(st.st_size));
  std::size_t got = 0;
  while (got < data.size()) {
    const ssize_t n = ::read(fd, data.data() + got, data.size() - got);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw Error(ErrorCode::Io, prefix + "read failed (" + std::strerror(errno) + ")");
    }
    if (n == 0) break;  // the file shrank while reading: parse what is there (it will read as truncated)
    got += static_cast<std::size_t>(n);
  }
  data.resize(got);
  return data;
}

// A non-owning view of the checkpoint bytes (a file read into memory, or the caller's buffer).
struct Bytes {
  const std::uint8_t* ptr;
  std::size_t len;
  const std::uint8_t* data() const { return ptr; }
  std::size_t size() const { return len; }
};

// ---- storages --------------------------------------------------------------------------------------

struct StorageInfo {
  GlobalId type;
  std::int64_t numel;
};

// Validates a persistent id ('storage', type, key, location, numel[, view_metadata]) and registers the
// storage. `legacy` selects the 6-tuple form.
Value persistent_storage(Unpickler& u, const Value& pid, bool legacy,
                         std::unordered_map<std::string, StorageInfo>& registry) {
  if (pid.kind != Kind::Tuple) u.fail(std::string("persistent id is a ") + kind_name(pid.kind) + ", not a tuple");
  const std::vector<Value>& t = u.seq(pid);
  const std::size_t want = legacy ? 6 : 5;
  if (t.empty() || t[0].kind != Kind::String || u.str(t[0]) != "storage")
    u.fail("persistent id is not a ('storage', ...) tuple");
  if (t.size() != want)
    u.fail("persistent id has " + std::to_string(t.size()) + " fields, expected " + std::to_string(want));
  if (t[1].kind != Kind::Global || !pickle::is_storage_type(static_cast<GlobalId>(t[1].i)))
    u.fail("persistent id does not name a storage type");
  if (t[2].kind != Kind::String) u.fail("persistent id storage key is not a string");
  if (t[3].kind != Kind::String) u.fail("persistent id storage location is not a string");
  if (t[4].kind != Kind::Int) u.fail("persistent id element count is not an int");
  StorageRef s;
  s.type = static_cast<GlobalId>(t[1].i);
  s.key = u.str(t[2]);
  s.location = u.str(t[3]);
  s.root_numel = t[4].i;
  if (s.key.empty() || s.key.size() > kMaxStorageKey || s.key.find('\0') != std::string::npos)
    u.fail("storage key " + quote(s.key) + " is empty, too long or contains NUL");
  const auto esize = static_cast<std::int64_t>(pickle::element_size(s.type));
  if (s.root_numel < 0 || s.root_numel > std::numeric_limits<std::int64_t>::max() / esize)
    u.fail("storage " + quote(s.key) + " declares an invalid element count " + std::to_string(s.root_numel));
  s.offset = 0;
  s.numel = s.root_numel;
  if (legacy && t[5].kind != Kind::None) {
    // view_metadata = (view_key, offset, view_size): elements [offset, offset + view_size) of the root.
    if (t[5].kind != Kind::Tuple || u.seq(t[5]).size() != 3) u.fail("storage view metadata is not a 3-tuple");
    const std::vector<Value>& v = u.seq(t[5]);
    if (v[1].kind != Kind::Int || v[2].kind != Kind::Int) u.fail("storage view offset/size are not ints");
    const std::int64_t off = v[1].i, n = v[2].i;
    if (off < 0 || n < 0 || off > s.root_numel || n > s.root_numel - off)
      u.fail("storage view [" + std::to_string(off) + ", +" + std::to_string(n) + ") of " + quote(s.key) +
             " lies outside its " + std::to_string(s.root_numel) + " elements");
    s.offset = off;
    s.numel = n;
  }
  auto it = registry.find(s.key);
  if (it == registry.end()) {
    registry.emplace(s.key, StorageInfo{s.type, s.root_numel});
  } else if (it->second.type != s.type || it->second.numel != s.root_numel) {
    u.fail("storage " + quote(s.key) + " is referenced with conflicting types or sizes");
  }
  return u.add_storage(std::move(s));
}

// ---- state_dict extraction and conversion ----------------------------------------------------------

struct PlannedTensor {
  std::string name;
  const TensorRef* tensor;
  const StorageRef* storage;
  std::int64_t numel;
};

std::string dims_string(const std::vector<std::int64_t>& v) {
  std::string s = "[";
  for (std::size_t k = 0; k < v.size(); ++k) s += (k ? ", " : "") + std::to_string(v[k]);
  return s + "]";
}

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

// Finds the state_dict, validates every tensor against its storage and returns the plan (sorted by root
// storage key, so each storage is read once).
std::vector<PlannedTensor> plan_state_dict(const Unpickler& u, const Value& root, const std::string& prefix) {
  if (root.kind != Kind::Dict) bad(prefix, std::string("top-level object is a ") + kind_name(root.kind) + ", not a dict");
  const pickle::Dict& top = u.dict(root);
  Value sd_value;
  if (const Value* sd = u.dict_get(root, "state_dict")) {
    if (sd->kind != Kind::Dict) bad(prefix, std::string("'state_dict' is a ") + kind_name(sd->kind) + ", not a dict");
    sd_value = *sd;
  } else {
    const bool all_tensors = !top.items.empty() && std::all_of(top.items.begin(), top.items.end(), [](const auto& kv) {
      return kv.second.kind == Kind::Tensor;
    });
    if (!all_tensors) {
      std::string keys;
      std::size_t shown = 0;
      for (const auto& kv : top.items) {
        if (shown == 8) {
          keys += ", ...";
          break;
        }
        keys += (shown++ ? ", " : "") + (kv.first.kind == Kind::String ? quote(u.str(kv.first)) : std::string(kind_name(kv.first.kind)));
      }
      bad(prefix, "no 'state_dict' in the checkpoint (top-level keys: " + (keys.empty() ? std::string("none") : keys) + ")");
    }
    sd_value = root;
  }

  std::vector<PlannedTensor> plan;
  std::unordered_set<std::string> names;
  std::unordered_map<std::string, std::int64_t> stored;  // root key -> root elements
  std::int64_t total = 0;
  for (const auto& [k, v] : u.dict(sd_value).items) {
    if (k.kind != Kind::String) bad(prefix, std::string("state_dict key is a ") + kind_name(k.kind) + ", not a string");
    std::string name = u.str(k);
    if (name.size() > kMaxStateDictKey) bad(prefix, "state_dict key " + quote(name) + " is longer than 1024 bytes");
    if (name == "num_batches_tracked" || ends_with(name, ".num_batches_tracked")) continue;
    if (v.kind != Kind::Tensor)
      bad(prefix, "state_dict entry " + quote(name) + " is a " + kind_name(v.kind) + ", not a tensor");
    if (name.compare(0, 7, "module.") == 0) name.erase(0, 7);
    if (!names.insert(name).second) bad(prefix, "state_dict has two entries named " + quote(name) + " (after stripping 'module.')");

    const TensorRef& t = u.tensor(v);
    const StorageRef& s = u.storage_at(t.storage);
    const std::string what = "tensor " + quote(u.str(k));
    if (t.offset < 0) bad(prefix, what + " has a negative storage offset " + std::to_string(t.offset));
    std::int64_t numel = 1;
    bool overflow = false;
    for (std::size_t d = 0; d < t.shape.size(); ++d) {
      if (t.shape[d] < 0) bad(prefix, what + " has a negative size " + dims_string(t.shape));
      if (t.stride[d] < 0) bad(prefix, what + " has a negative stride " + dims_string(t.stride));
      overflow = overflow || __builtin_mul_overflow(numel, t.shape[d], &numel);
    }
    if (std::find(t.shape.begin(), t.shape.end(), 0) != t.shape.end()) {
      numel = 0;
    } else if (overflow) {
      bad(prefix, what + " element count overflows (size " + dims_string(t.shape) + ")");
    }
    if (numel > 0) {
      // Last element reached: offset + sum((size - 1) * stride), which must lie inside the storage view.
      std::int64_t last = t.offset;
      bool past = false;
      for (std::size_t d = 0; d < t.shape.size() && !past; ++d) {
        std::int64_t step;
        past = __builtin_mul_overflow(t.shape[d] - 1, t.stride[d], &step) || __builtin_add_overflow(last, step, &last);
      }
      if (past || last >= s.numel)
        bad(prefix, what + " reaches past the end of its storage (size " + dims_string(t.shape) + ", stride " +
                        dims_string(t.stride) + ", offset " + std::to_string(t.offset) + ", storage " + quote(s.key) +
                        " has " + std::to_string(s.numel) + " elements)");
      if (numel > s.numel)
        bad(prefix, what + " has " + std::to_string(numel) + " elements but its storage only " + std::to_string(s.numel) +
                        " (overlapping views are not supported)");
    }
    total += numel;  // each numel <= its storage's elements, which fit the file: no overflow
    stored.emplace(s.key, s.root_numel);
    plan.push_back(PlannedTensor{std::move(name), &t, &s, numel});
  }
  std::int64_t stored_total = 0;
  for (const auto& kv : stored) stored_total += kv.second;
  if (total > kMaxViewAmplification * stored_total + 65536)
    bad(prefix, "state_dict tensors hold " + std::to_string(total) + " elements, far more than the " +
                    std::to_string(stored_total) + " stored (too many overlapping views)");
  std::sort(plan.begin(), plan.end(), [](const PlannedTensor& a, const PlannedTensor& b) { return a.storage->key < b.storage->key; });
  return plan;
}

float half_to_float(std::uint16_t h) {
  const std::uint32_t sign = std::uint32_t(h & 0x8000u) << 16;
  const std::uint32_t exp = (h >> 10) & 0x1fu;
  std::uint32_t mant = h & 0x3ffu;
  std::uint32_t bits;
  if (exp == 0x1f) {
    bits = sign | 0x7f800000u | (mant << 13);  // inf / nan
  } else if (exp != 0) {
    bits = sign | ((exp + 112) << 23) | (mant << 13);
  } else if (mant == 0) {
    bits = sign;  // +-0
  } else {  // subnormal half: normalise
    std::uint32_t e = 113;
    while (!(mant & 0x400u)) {
      mant <<= 1;
      --e;
    }
    bits = sign | (e << 23) | ((mant & 0x3ffu) << 13);
  }
  float f;
  std::memcpy(&f, &bits, sizeof f);
  return f;
}

template <typename T>
float load_as_float(const std::uint8_t* p) {
  T v;
  std::memcpy(&v, p, sizeof v);
  return static_cast<float>(v);
}

float element(GlobalId type, const std::uint8_t* p) {
  switch (type) {
    case GlobalId::FloatStorage: return load_as_float<float>(p);
    case GlobalId::DoubleStorage: return load_as_float<double>(p);
    case GlobalId::HalfStorage: {
      std::uint16_t h;
      std::memcpy(&h, p, sizeof h);
      return half_to_float(h);
    }
    case GlobalId::LongStorage: return load_as_float<std::int64_t>(p);
    case GlobalId::IntStorage: return load_as_float<std::int32_t>(p);
    case GlobalId::ShortStorage: return load_as_float<std::int16_t>(p);
    case GlobalId::CharStorage: return load_as_float<std::int8_t>(p);
    case GlobalId::ByteStorage: return load_as_float<std::uint8_t>(p);
    case GlobalId::BoolStorage: return *p ? 1.f : 0.f;
    default: return 0.f;
  }
}

// `root` points at the first byte of the root storage (already validated to hold the whole view).
HostTensor materialise(const PlannedTensor& pt, const std::uint8_t* root) {
  const TensorRef& t = *pt.tensor;
  const StorageRef& s = *pt.storage;
  const std::size_t es = pickle::element_size(s.type);
  HostTensor out;
  out.shape = t.shape;
  out.data.resize(static_cast<std::size_t>(pt.numel));
  if (pt.numel == 0) return out;
  const std::uint8_t* base = root + static_cast<std::size_t>(s.offset + t.offset) * es;

  bool contiguous = true;
  std::int64_t expect = 1;
  for (std::size_t d = t.shape.size(); d-- > 0;) {
    if (t.shape[d] != 1 && t.stride[d] != expect) contiguous = false;
    expect *= t.shape[d];
  }
  float* dst = out.data.data();
  if (contiguous) {
    if (s.type == GlobalId::FloatStorage) {
      std::memcpy(dst, base, out.data.size() * sizeof(float));
    } else {
      for (std::size_t k = 0; k < out.data.size(); ++k) dst[k] = element(s.type, base + k * es);
    }
    return out;
  }
  // General strides: walk the index odometer in C order.
  const std::size_t nd = t.shape.size();
  std::vector<std::int64_t> idx(nd, 0);
  std::int64_t off = 0;
  for (std::size_t k = 0; k < out.data.size(); ++k) {
    dst[k] = element(s.type, base + static_cast<std::size_t>(off) * es);
    for (std::size_t d = nd; d-- > 0;) {
      if (++idx[d] < t.shape[d]) {
        off += t.stride[d];
        break;
      }
      off -= t.stride[d] * (t.shape[d] - 1);
      idx[d] = 0;
    }
  }
  return out;
}

// ---- zip format ------------------------------------------------------------------------------------

Checkpoint load_zip(Bytes data, const std::string& prefix) {
  ZipReader zip(data.data(), data.size(), prefix);
  const zip_int64_t count = zip_get_num_entries(zip.get(), 0);
  if (count <= 0) bad(prefix, "zip archive has no entries (not a PyTorch checkpoint)");
  const char* first = zip_get_name(zip.get(), 0, ZIP_FL_ENC_RAW);
  const std::string first_name = first ? first : "";
  const std::size_t slash = first_name.find('/');
  if (slash == std::string::npos || slash == 0)
    bad(prefix, "zip entry " + quote(first_name) + " is not inside a top-level folder (not a PyTorch checkpoint)");
  const std::string archive = first_name.substr(0, slash);

  const std::string pkl_name = archive + "/data.pkl";
  const zip_int64_t pkl_index = zip.locate(pkl_name);
  if (pkl_index < 0) bad(prefix, "zip archive has no " + quote(pkl_name) + " (not a PyTorch checkpoint)");
  const std::string byteorder_name = archive + "/byteorder";
  const zip_int64_t bo_index = zip.locate(byteorder_name);
  if (bo_index >= 0) {
    const zip_uint64_t n = zip.entry_size(bo_index, byteorder_name);
    if (n > 16) bad(prefix, "zip entry " + quote(byteorder_name) + " is not 'little' or 'big'");
    const std::vector<std::uint8_t> bo = zip.read(bo_index, byteorder_name, n);
    const std::string order(bo.begin(), bo.end());
    if (order != "little") bad(prefix, "storages are stored in byte order " + quote(order) + " (only little-endian is supported)");
  }
  const std::vector<std::uint8_t> pkl = zip.read(pkl_index, pkl_name, zip.entry_size(pkl_index, pkl_name));

  Unpickler u(pkl.data(), pkl.size(), prefix, "data.pkl");
  std::unordered_map<std::string, StorageInfo> registry;
  u.set_persistent_load([&](Unpickler& up, const Value& pid) {
    Value v = persistent_storage(up, pid, /*legacy=*/false, registry);
    const StorageRef& s = up.storage(v);
    const std::string entry = archive + "/data/" + s.key;
    const zip_int64_t index = zip.locate(entry);
    if (index < 0) up.fail("storage " + quote(s.key) + " is referenced but missing from the zip (no " + quote(entry) + ")");
    const zip_uint64_t have = zip.entry_size(index, entry);
    const zip_uint64_t need = zip_uint64_t(s.root_numel) * pickle::element_size(s.type);
    if (have < need)
      up.fail("storage " + quote(s.key) + " declares " + std::to_string(s.root_numel) + " elements (" + std::to_string(need) +
              " bytes) but its zip entry holds only " + std::to_string(have) + " bytes");
    return v;
  });
  const Value root = u.load();
  const std::vector<PlannedTensor> plan = plan_state_dict(u, root, prefix);

  Checkpoint ck;
  ck.format = "zip";
  std::vector<std::uint8_t> buf;
  std::string loaded_key;
  for (const PlannedTensor& pt : plan) {
    if (pt.numel > 0 && (buf.empty() || loaded_key != pt.storage->key)) {
      const std::string entry = archive + "/data/" + pt.storage->key;
      const zip_int64_t index = zip.locate(entry);
      buf = zip.read(index, entry, zip.entry_size(index, entry));
      loaded_key = pt.storage->key;
    }
    ck.tensors.emplace(pt.name, materialise(pt, buf.data()));
  }
  return ck;
}

// ---- legacy format ---------------------------------------------------------------------------------

Checkpoint load_legacy(Bytes data, const std::string& prefix) {
  Unpickler u(data.data(), data.size(), prefix, "legacy pickle");
  const Value magic = u.load();
  if (!u.int_equals(magic, kLegacyMagic))
    bad(prefix, "pickle does not start with the torch.save magic number (not a PyTorch checkpoint)");
  const Value proto = u.load();
  if (proto.kind != Kind::Int || proto.i != kLegacyProtocol)
    bad(prefix, "unsupported legacy checkpoint protocol " + (proto.kind == Kind::Int ? std::to_string(proto.i) : std::string(kind_name(proto.kind))));
  const Value sys_info = u.load();
  if (sys_info.kind != Kind::Dict) bad(prefix, "legacy sys_info is not a dict");
  if (const Value* le = u.dict_get(sys_info, "little_endian"); le && !(le->kind == Kind::Bool && le->i == 1))
    bad(prefix, "checkpoint was saved on a big-endian machine (only little-endian is supported)");

  std::unordered_map<std::string, StorageInfo> registry;
  u.set_persistent_load([&](Unpickler& up, const Value& pid) { return persistent_storage(up, pid, /*legacy=*/true, registry); });
  const Value root = u.load();
  u.set_persistent_load(nullptr);
  const Value keys = u.load();
  if (keys.kind != Kind::List && keys.kind != Kind::Tuple) bad(prefix, "legacy storage key list is not a list");

  // The raw storages follow in key-list order: int64 element count, then the bytes.
  std::unordered_map<std::string, const std::uint8_t*> where;
  std::size_t pos = u.position();
  for (const Value& k : u.seq(keys)) {
    if (k.kind != Kind::String) bad(prefix, "legacy storage key list holds a " + std::string(kind_name(k.kind)));
    const std::string& key = u.str(k);
    auto info = registry.find(key);
    if (info == registry.end()) bad(prefix, "legacy storage key list names " + quote(key) + ", which no tensor references");
    if (where.count(key)) bad(prefix, "legacy storage key list names " + quote(key) + " twice");
    if (data.size() - pos < 8) bad(prefix, "truncated: storage " + quote(key) + " is missing its element count at byte " + std::to_string(pos));
    std::int64_t n;
    std::memcpy(&n, data.data() + pos, 8);
    pos += 8;
    if (n != info->second.numel)
      bad(prefix, "storage " + quote(key) + " holds " + std::to_string(n) + " elements but " + std::to_string(info->second.numel) + " were declared");
    const std::size_t bytes = std::size_t(n) * pickle::element_size(info->second.type);  // numel validated against overflow
    if (data.size() - pos < bytes)
      bad(prefix, "truncated: storage " + quote(key) + " needs " + std::to_string(bytes) + " bytes at byte " + std::to_string(pos) +
                      " but only " + std::to_string(data.size() - pos) + " remain");
    where.emplace(key, data.data() + pos);
    pos += bytes;
  }
  for (const auto& kv : registry) {
    if (!where.count(kv.first)) bad(prefix, "storage " + quote(kv.first) + " is referenced but missing from the file");
  }

  const std::vector<PlannedTensor> plan = plan_state_dict(u, root, prefix);
  Checkpoint ck;
  ck.format = "legacy";
  for (const PlannedTensor& pt : plan) ck.tensors.emplace(pt.name, materialise(pt, where.at(pt.storage->key)));
  return ck;
}

Checkpoint load_bytes(Bytes data, const std::string& prefix) {
  if (data.size() == 0) bad(prefix, "file is empty");
  static const std::uint8_t kZipMagic[4] = {'P', 'K', 3, 4};
  if (data.size() >= 4 && std::memcmp(data.data(), kZipMagic, 4) == 0) return load_zip(data, prefix);
  if (data.data()[0] == 0x80) return load_legacy(data, prefix);
  bad(prefix, "is not a PyTorch checkpoint (neither zip nor legacy pickle format)");
}

}  // namespace

Checkpoint load_checkpoint(const std::string& path) {
  const std::string prefix = "checkpoint " + path + ": ";
  const std::vector<std::uint8_t> data = read_file(path, prefix);
  return load_bytes(Bytes{data.data(), data.size()}, prefix);
}

Checkpoint load_checkpoint_from_memory(const std::string& bytes, const std::string& name) {
  return load_bytes(Bytes{reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size()}, "checkpoint " + name + ": ");
}

}  // namespace psmnet
