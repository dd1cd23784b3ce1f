// A restricted pickle VM for PyTorch checkpoints. It understands the opcodes torch.save emits (protocols
// 2..5) over a small value type and never imports or calls anything: the only globals it accepts are the
// few PyTorch/collections callables a state_dict needs, and those are interpreted here. Any other global is
// refused at the GLOBAL / STACK_GLOBAL opcode, before anything could be called with it.
//
// Every problem (truncation, unknown opcode, stack underflow, bad memo index, oversized length, refused
// global, ...) throws psmnet::Error(ErrorCode::BadCheckpoint) with a one-line message.
//
// Objects live in arenas owned by the Unpickler and are referred to by index, so nothing is recursive:
// deep nesting or reference cycles built by a hostile pickle cannot overflow the C++ stack.
#pragma once
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <memory>
#include <functional>
#include <string>
#include <string_view>
#include <unordered_map>
#include <utility>
#include <vector>

namespace psmnet::pickle {

enum class Kind : std::uint8_t {
  None,
  Bool,
  Int,      // fits in int64
  BigInt,   // LONG1/LONG4 that does not fit in int64: little-endian two's complement bytes in strings
  Float,
  String,   // BINUNICODE*, BINSTRING* (Python 2 str)
  Bytes,
  List,
  Tuple,
  Dict,     // dict or collections.OrderedDict
  Global,   // one of the allow-listed callables / storage types
  Storage,  // a persistent-id storage reference (see StorageRef)
  Tensor,   // the result of torch._utils._rebuild_tensor[_v2] / _rebuild_parameter
};

const char* kind_name(Kind k);

// Allow-listed globals. Storage types double as the element types of storages.
enum class GlobalId : std::uint8_t {
  OrderedDict,
  RebuildTensorV2,
  RebuildTensor,
  RebuildParameter,
  FloatStorage,
  DoubleStorage,
  HalfStorage,
  LongStorage,
  IntStorage,
  ShortStorage,
  CharStorage,
  ByteStorage,
  BoolStorage,
};

const char* global_name(GlobalId g);  // "torch.FloatStorage", ...
bool is_storage_type(GlobalId g);
std::size_t element_size(GlobalId storage_type);  // bytes per element of a storage type

struct Value {
  Kind kind = Kind::None;
  std::int64_t i = 0;  // Bool (0/1), Int, Global (GlobalId), the bits of a Float, or an object's arena index

  double as_float() const {
    double d;
    std::memcpy(&d, &i, sizeof d);
    return d;
  }
};

// A storage referenced by a persistent id. `key` names the storage record; legacy files may reference a
// view of a storage (view_metadata), covering elements [offset, offset + numel) of the root storage.
struct StorageRef {
  GlobalId type = GlobalId::FloatStorage;
  std::string key;           // root storage key (zip: <archive>/data/<key>; legacy: the key list entry)
  std::string location;      // "cpu", "cuda:0", ... (informational)
  std::int64_t root_numel = 0;
  std::int64_t offset = 0;   // element offset of this view inside the root storage (0 without a view)
  std::int64_t numel = 0;    // elements of this view (== root_numel without a view)
};

// Arguments of _rebuild_tensor(_v2), checked for type only: sizes/strides/offset are validated against
// the storage when the tensor is materialised (where the state_dict key can be named).
struct TensorRef {
  std::int64_t storage = 0;  // index into storages
  std::int64_t offset = 0;
  std::vector<std::int64_t> shape, stride;
};

struct Dict {
  std::vector<std::pair<Value, Value>> items;  // insertion order
  // String key -> position in items; allocated on the first string key so that empty dicts stay small.
  std::unique_ptr<std::unordered_map<std::string, std::size_t>> string_index;
};

class Unpickler {
 public:
  // Called for BINPERSID with the persistent id; returns the value it stands for (normally from
  // add_storage). Without a handler, persistent ids are refused.
  using PersistentLoad = std::function<Value(Unpickler&, const Value& pid)>;

  // Resource caps. Each is far above what a real checkpoint needs (the stackhourglass data.pkl builds
  // ~4k objects) and keeps what a hostile pickle can make us allocate to roughly 100 MB.
  static constexpr std::size_t kMaxStack = 100000;       // values on the stack at once
  static constexpr std::size_t kMaxMarks = 1000;         // open MARKs (container nesting while building)
  static constexpr std::size_t kMaxObjects = 1u << 20;   // strings, containers, storages, tensors in all
  static constexpr std::size_t kMaxElements = 1u << 22;  // values held by lists, tuples and dicts in all
  static constexpr std::size_t kMaxMemo = 1u << 20;      // memo entries of one pickle

  // `data` must outlive the Unpickler. `error_prefix` starts every message ("checkpoint <path>: ");
  // `section` names the byte stream in messages ("data.pkl"), may be empty.
  Unpickler(const std::uint8_t* data, std::size_t size, std::string error_prefix, std::string section);

  void set_persistent_load(PersistentLoad fn) { persistent_load_ = std::move(fn); }

  // Runs one pickle from the current position up to and including STOP and returns its root value.
  // Memo, stack and marks are reset per pickle (like a fresh pickle.load); the arenas persist, so values
  // from earlier pickles stay valid. Afterwards position() is just past STOP.
  Value load();
  std::size_t position() const { return pos_; }

  // Accessors (the value must be of the matching kind).
  const std::string& str(const Value& v) const;  // String, Bytes, BigInt
  const std::vector<Value>& seq(const Value& v) const;  // List, Tuple
  const Dict& dict(const Value& v) const;
  const StorageRef& storage(const Value& v) const;
  const StorageRef& storage_at(std::int64_t index) const { return storages_[std::size_t(index)]; }
  const TensorRef& tensor(const Value& v) const;

  // Dict lookup by string key; nullptr if absent.
  const Value* dict_get(const Value& d, std::string_view key) const;

  // True if v is an integer equal to the (arbitrarily large) little-endian two's complement `le_bytes`,
  // given in its shortest form (no redundant sign bytes).
  bool int_equals(const Value& v, const std::vector<std::uint8_t>& le_bytes) const;

  Value add_storage(StorageRef s);

  // Throws BadCheckpoint: "<prefix><section> at byte N: <msg>".
  [[noreturn]] void fail(const std::string& msg) const;

 private:
  const std::uint8_t* read(std::uint64_t n);  // checked: throws "truncated" if fewer than n bytes remain
  std::uint8_t u8() { return *read(1); }
  std::uint16_t u16();
  std::uint32_t u32();
  std::uint64_t u64();
  std::string read_line();  // text up to '\n' (GLOBAL operands)

  void push(Value v);
  Value pop();
  Value& top();
  std::size_t pop_mark();  // returns the stack position of the innermost MARK

  Value make_string(Kind k, const std::uint8_t* p, std::size_t n);
  Value make_int_from_le(const std::uint8_t* p, std::size_t n);
  Value make_seq(Kind k, std::vector<Value> items);
  Value make_dict();
  void dict_set(const Value& d, const Value& key, const Value& value);
  Value resolve_global(const std::string& module, const std::string& name);
  Value call(const Value& callable, const Value& args, const char* opname);
  Value rebuild_tensor(const std::vector<Value>& args, bool v2);
  std::vector<std::int64_t> int_tuple(const Value& v, const char* what);
  // Work done beyond one step per opcode (OrderedDict items copied) is charged here and capped relative to
  // the input size, so memoised arguments cannot make a small pickle run for a long time.
  std::size_t work_budget() const { return 8 * size_ + 65536; }

  const std::uint8_t* data_;
  std::size_t size_;
  std::size_t pos_ = 0;
  std::size_t op_pos_ = 0;  // position of the opcode being executed (for messages)
  std::string prefix_, section_;
  PersistentLoad persistent_load_;

  std::vector<Value> stack_;
  std::vector<std::size_t> marks_;
  std::unordered_map<std::uint32_t, Value> memo_;
  std::size_t work_ = 0;
  std::size_t objects_ = 0, elements_ = 0;
  void count_object();
  void count_elements(std::size_t n);
  void memo_put(std::uint32_t index, const Value& v);

  std::vector<std::string> strings_;
  std::vector<std::vector<Value>> seqs_;
  std::vector<Dict> dicts_;
  std::vector<StorageRef> storages_;
  std::vector<TensorRef> tensors_;
};

// Printable, single-line, length-limited rendering of untrusted text for messages: 'os.system'.
std::string quote(std::string_view s);

// Internal to the unpickler (pickle_names.cpp).
struct OpInfo {
  const char* name;  // nullptr for bytes that are no opcode
  bool supported;
};
OpInfo op_info(std::uint8_t op);                                                // names of protocols 0..5
const GlobalId* allowed_global(const std::string& module, const std::string& name);  // nullptr: refused
std::string hex_byte(std::uint8_t b);                                           // "0x8c"

}  // namespace psmnet::pickle
