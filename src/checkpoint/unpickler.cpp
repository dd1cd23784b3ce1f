#include "checkpoint/unpickler.hpp"

#include <cstring>

#include "psmnet/error.hpp"

namespace psmnet::pickle {

namespace {

// Strings longer than this are not indexed as dict keys (a dict never needs them for lookups here, and
// hashing a long memoised key again and again would let a small pickle burn a lot of time).
constexpr std::size_t kMaxIndexedKey = 256;
constexpr std::size_t kMaxGlobalName = 256;
constexpr std::size_t kMaxDims = 64;

}  // namespace

Unpickler::Unpickler(const std::uint8_t* data, std::size_t size, std::string error_prefix, std::string section)
    : data_(data), size_(size), prefix_(std::move(error_prefix)), section_(std::move(section)) {}

void Unpickler::fail(const std::string& msg) const {
  throw Error(ErrorCode::BadCheckpoint,
              prefix_ + (section_.empty() ? "pickle" : section_) + " at byte " + std::to_string(op_pos_) + ": " + msg);
}


const std::uint8_t* Unpickler::read(std::uint64_t n) {
  if (n > size_ - pos_) {
    const OpInfo info = op_info(data_[op_pos_]);
    fail(std::string("truncated: ") + (info.name ? info.name : "opcode") + " needs " + std::to_string(n) +
         " bytes but only " + std::to_string(size_ - pos_) + " remain");
  }
  const std::uint8_t* p = data_ + pos_;
  pos_ += std::size_t(n);
  return p;
}

std::uint16_t Unpickler::u16() {
  const std::uint8_t* p = read(2);
  return std::uint16_t(p[0] | (p[1] << 8));
}

std::uint32_t Unpickler::u32() {
  const std::uint8_t* p = read(4);
  return std::uint32_t(p[0]) | (std::uint32_t(p[1]) << 8) | (std::uint32_t(p[2]) << 16) | (std::uint32_t(p[3]) << 24);
}

std::uint64_t Unpickler::u64() {
  const std::uint8_t* p = read(8);
  std::uint64_t v = 0;
  for (int k = 7; k >= 0; --k) v = (v << 8) | p[k];
  return v;
}

std::string Unpickler::read_line() {
  const void* nl = std::memchr(data_ + pos_, '\n', size_ - pos_);
  if (!nl) fail("truncated: GLOBAL operand has no terminating newline");
  const std::size_t n = static_cast<const std::uint8_t*>(nl) - (data_ + pos_);
  std::string s(reinterpret_cast<const char*>(data_ + pos_), n);
  pos_ += n + 1;
  return s;
}

void Unpickler::push(Value v) {
  if (stack_.size() >= kMaxStack) fail("pickle stack exceeds " + std::to_string(kMaxStack) + " values");
  stack_.push_back(v);
}

Value Unpickler::pop() {
  const std::size_t floor = marks_.empty() ? 0 : marks_.back();
  if (stack_.size() <= floor) fail("pickle stack underflow");
  Value v = stack_.back();
  stack_.pop_back();
  return v;
}

Value& Unpickler::top() {
  const std::size_t floor = marks_.empty() ? 0 : marks_.back();
  if (stack_.size() <= floor) fail("pickle stack underflow");
  return stack_.back();
}

std::size_t Unpickler::pop_mark() {
  if (marks_.empty()) fail("pickle stack underflow (no MARK)");
  const std::size_t m = marks_.back();
  marks_.pop_back();
  return m;
}

void Unpickler::count_object() {
  if (++objects_ > kMaxObjects) fail("pickle builds more than " + std::to_string(kMaxObjects) + " objects");
}

void Unpickler::count_elements(std::size_t n) {
  elements_ += n;
  if (elements_ > kMaxElements)
    fail("pickle containers hold more than " + std::to_string(kMaxElements) + " values in all");
}

void Unpickler::memo_put(std::uint32_t index, const Value& v) {
  if (memo_.size() >= kMaxMemo && memo_.find(index) == memo_.end())
    fail("pickle memo exceeds " + std::to_string(kMaxMemo) + " entries");
  memo_[index] = v;
}

Value Unpickler::make_string(Kind k, const std::uint8_t* p, std::size_t n) {
  count_object();
  strings_.emplace_back(reinterpret_cast<const char*>(p), n);
  return Value{k, std::int64_t(strings_.size() - 1)};
}

Value Unpickler::make_int_from_le(const std::uint8_t* p, std::size_t n) {
  if (n == 0) return Value{Kind::Int, 0};
  const bool negative = (p[n - 1] & 0x80) != 0;
  // Drop redundant sign-extension bytes so that only genuinely large values become BigInt.
  std::size_t len = n;
  const std::uint8_t ext = negative ? 0xff : 0x00;
  while (len > 1 && p[len - 1] == ext && ((p[len - 2] & 0x80) != 0) == negative) --len;
  if (len <= 8) {
    std::uint64_t u = negative ? ~std::uint64_t(0) : 0;
    for (std::size_t k = 0; k < len; ++k) {
      u &= ~(std::uint64_t(0xff) << (8 * k));
      u |= std::uint64_t(p[k]) << (8 * k);
    }
    std::int64_t v;
    std::memcpy(&v, &u, sizeof v);
    return Value{Kind::Int, v};
  }
  return make_string(Kind::BigInt, p, len);
}

Value Unpickler::make_seq(Kind k, std::vector<Value> items) {
  count_object();
  count_elements(items.size());
  seqs_.push_back(std::move(items));
  return Value{k, std::int64_t(seqs_.size() - 1)};
}

Value Unpickler::make_dict() {
  count_object();
  dicts_.emplace_back();
  return Value{Kind::Dict, std::int64_t(dicts_.size() - 1)};
}

void Unpickler::dict_set(const Value& d, const Value& key, const Value& value) {
  if (d.kind != Kind::Dict) fail(std::string("SETITEM on a ") + kind_name(d.kind) + ", not a dict");
  Dict& dict = dicts_[std::size_t(d.i)];
  if (key.kind == Kind::String && strings_[std::size_t(key.i)].size() <= kMaxIndexedKey) {
    const std::string& k = strings_[std::size_t(key.i)];
    if (!dict.string_index) dict.string_index = std::make_unique<std::unordered_map<std::string, std::size_t>>();
    auto it = dict.string_index->find(k);
    if (it != dict.string_index->end()) {
      dict.items[it->second].second = value;
      return;
    }
    dict.string_index->emplace(k, dict.items.size());
  }
  count_elements(2);
  dict.items.emplace_back(key, value);
}

const std::string& Unpickler::str(const Value& v) const { return strings_[std::size_t(v.i)]; }
const std::vector<Value>& Unpickler::seq(const Value& v) const { return seqs_[std::size_t(v.i)]; }
const Dict& Unpickler::dict(const Value& v) const { return dicts_[std::size_t(v.i)]; }
const StorageRef& Unpickler::storage(const Value& v) const { return storages_[std::size_t(v.i)]; }
const TensorRef& Unpickler::tensor(const Value& v) const { return tensors_[std::size_t(v.i)]; }

const Value* Unpickler::dict_get(const Value& d, std::string_view key) const {
  if (d.kind != Kind::Dict) return nullptr;
  const Dict& dict = dicts_[std::size_t(d.i)];
  if (!dict.string_index) return nullptr;
  auto it = dict.string_index->find(std::string(key));
  return it == dict.string_index->end() ? nullptr : &dict.items[it->second].second;
}

bool Unpickler::int_equals(const Value& v, const std::vector<std::uint8_t>& le) const {
  if (v.kind == Kind::BigInt) {
    const std::string& s = strings_[std::size_t(v.i)];
    return s.size() == le.size() && std::memcmp(s.data(), le.data(), le.size()) == 0;
  }
  if (v.kind == Kind::Int && le.size() <= 8) {
    std::int64_t want = 0;
    for (std::size_t k = le.size(); k-- > 0;) want = std::int64_t((std::uint64_t(want) << 8) | le[k]);
    return v.i == want;
  }
  return false;
}

Value Unpickler::add_storage(StorageRef s) {
  count_object();
  storages_.push_back(std::move(s));
  return Value{Kind::Storage, std::int64_t(storages_.size() - 1)};
}

Value Unpickler::resolve_global(const std::string& module, const std::string& name) {
  if (const GlobalId* id = allowed_global(module, name)) return Value{Kind::Global, std::int64_t(*id)};
  std::string full = module.size() <= kMaxGlobalName && name.size() <= kMaxGlobalName
                         ? module + "." + name
                         : module.substr(0, kMaxGlobalName) + "." + name.substr(0, kMaxGlobalName);
  fail("refused pickle global " + quote(full) + " (only a PyTorch state_dict is accepted)");
}

std::vector<std::int64_t> Unpickler::int_tuple(const Value& v, const char* what) {
  if (v.kind != Kind::Tuple && v.kind != Kind::List)
    fail(std::string("tensor ") + what + " is a " + kind_name(v.kind) + ", not a tuple");
  const std::vector<Value>& items = seqs_[std::size_t(v.i)];
  if (items.size() > kMaxDims)
    fail(std::string("tensor ") + what + " has " + std::to_string(items.size()) + " dimensions (at most " +
         std::to_string(kMaxDims) + " supported)");
  std::vector<std::int64_t> out;
  out.reserve(items.size());
  for (const Value& x : items) {
    if (x.kind != Kind::Int) fail(std::string("tensor ") + what + " holds a " + kind_name(x.kind) + ", not an int");
    out.push_back(x.i);
  }
  return out;
}

Value Unpickler::rebuild_tensor(const std::vector<Value>& args, bool v2) {
  // _rebuild_tensor_v2(storage, storage_offset, size, stride, requires_grad, backward_hooks[, metadata])
  // _rebuild_tensor(storage, storage_offset, size, stride)
  const char* fn = v2 ? "_rebuild_tensor_v2" : "_rebuild_tensor";
  const bool arity_ok = v2 ? (args.size() == 6 || args.size() == 7) : args.size() == 4;
  if (!arity_ok) fail(std::string(fn) + " called with " + std::to_string(args.size()) + " arguments");
  if (args[0].kind != Kind::Storage)
    fail(std::string(fn) + " expects a storage, got a " + kind_name(args[0].kind));
  if (args[1].kind != Kind::Int) fail(std::string(fn) + " storage offset is a " + kind_name(args[1].kind));
  TensorRef t;
  t.storage = args[0].i;
  t.offset = args[1].i;
  t.shape = int_tuple(args[2], "size");
  t.stride = int_tuple(args[3], "stride");
  if (t.shape.size() != t.stride.size())
    fail(std::string(fn) + " size has " + std::to_string(t.shape.size()) + " dimensions but stride has " +
         std::to_string(t.stride.size()));
  count_object();
  tensors_.push_back(std::move(t));
  return Value{Kind::Tensor, std::int64_t(tensors_.size() - 1)};
}

Value Unpickler::call(const Value& callable, const Value& args_v, const char* opname) {
  if (callable.kind != Kind::Global)
    fail(std::string(opname) + " on a " + kind_name(callable.kind) + " (only allow-listed globals can be called)");
  if (args_v.kind != Kind::Tuple) fail(std::string(opname) + " arguments are a " + kind_name(args_v.kind) + ", not a tuple");
  const auto id = static_cast<GlobalId>(callable.i);
  const std::vector<Value>& args = seqs_[std::size_t(args_v.i)];
  switch (id) {
    case GlobalId::OrderedDict: {
      Value d = make_dict();
      if (args.empty()) return d;
      // Python 2's OrderedDict.__reduce__ passes the items as a list of [key, value] pairs.
      if (args.size() == 1 && (args[0].kind == Kind::List || args[0].kind == Kind::Tuple)) {
        const std::vector<Value>& pairs = seqs_[std::size_t(args[0].i)];  // dict_set only touches dicts_
        work_ += pairs.size();
        if (work_ > work_budget()) fail("pickle does too much work for its size (repeated OrderedDict construction)");
        for (const Value& p : pairs) {
          if ((p.kind != Kind::List && p.kind != Kind::Tuple) || seqs_[std::size_t(p.i)].size() != 2)
            fail("OrderedDict item is not a (key, value) pair");
          const Value k = seqs_[std::size_t(p.i)][0], v = seqs_[std::size_t(p.i)][1];
          dict_set(d, k, v);
        }
        return d;
      }
      fail("collections.OrderedDict called with unsupported arguments");
    }
    case GlobalId::RebuildTensorV2: return rebuild_tensor(args, true);
    case GlobalId::RebuildTensor: return rebuild_tensor(args, false);
    case GlobalId::RebuildParameter:
      // _rebuild_parameter(data, requires_grad, backward_hooks): the tensor is all we need.
      if (args.size() != 3) fail("_rebuild_parameter called with " + std::to_string(args.size()) + " arguments");
      if (args[0].kind != Kind::Tensor) fail(std::string("_rebuild_parameter expects a tensor, got a ") + kind_name(args[0].kind));
      return args[0];
    default:
      fail(std::string(opname) + " on " + global_name(id) + " is not allowed");
  }
}

Value Unpickler::load() {
  stack_.clear();
  marks_.clear();
  memo_.clear();
  // The operand of a length-prefixed opcode (its bytes and their count).
  auto counted = [&](std::uint8_t op) -> std::pair<const std::uint8_t*, std::size_t> {
    std::uint64_t n = 0;
    if (op == 'U' || op == 'C' || op == 0x8c || op == 0x8a)
      n = u8();
    else if (op == 0x8d || op == 0x8e)
      n = u64();
    else
      n = u32();
    if ((op == 'T' || op == 0x8b) && n > 0x7fffffffu)  // BINSTRING and LONG4 have a signed length
      fail(std::string(op == 'T' ? "BINSTRING" : "LONG4") + " with negative length");
    const std::uint8_t* p = read(n);
    return {p, std::size_t(n)};
  };
  for (;;) {
    op_pos_ = pos_;
    if (pos_ >= size_) fail("truncated: pickle ends without STOP");
    const std::uint8_t op = data_[pos_++];
    switch (op) {
      case 0x80: {  // PROTO
        const std::uint8_t proto = u8();
        if (proto > 5) fail("unsupported pickle protocol " + std::to_string(proto));
        break;
      }
      case 0x95: {  // FRAME: a length hint only; the frame must fit in what is left
        const std::uint64_t n = u64();
        if (n > size_ - pos_) fail("truncated: FRAME of " + std::to_string(n) + " bytes but only " + std::to_string(size_ - pos_) + " remain");
        break;
      }
      case '.': {  // STOP
        Value v = pop();
        stack_.clear();
        marks_.clear();
        memo_.clear();
        return v;
      }
      case '(':  // MARK
        if (marks_.size() >= kMaxMarks) fail("pickle nesting deeper than " + std::to_string(kMaxMarks) + " MARKs");
        marks_.push_back(stack_.size());
        break;
      case '0': pop(); break;  // POP
      case '1': {              // POP_MARK
        const std::size_t m = pop_mark();
        stack_.resize(m);
        break;
      }
      case '2': push(top()); break;  // DUP
      case 'N': push(Value{Kind::None, 0}); break;
      case 0x88: push(Value{Kind::Bool, 1}); break;
      case 0x89: push(Value{Kind::Bool, 0}); break;
      case 'J': {
        const std::uint32_t u = u32();
        std::int32_t v;
        std::memcpy(&v, &u, sizeof v);
        push(Value{Kind::Int, v});
        break;
      }
      case 'K': push(Value{Kind::Int, u8()}); break;
      case 'M': push(Value{Kind::Int, u16()}); break;
      case 'G': {  // BINFLOAT: big-endian IEEE double
        const std::uint8_t* p = read(8);
        std::uint64_t u = 0;
        for (int k = 0; k < 8; ++k) u = (u << 8) | p[k];
        push(Value{Kind::Float, std::int64_t(u)});  // the double's bits; see Value::as_float
        break;
      }
      // Length-prefixed operands: 1-, 4- or 8-byte little-endian length, then the bytes.
      case 'U': case 0x8c: case 'T': case 'X': case 0x8d: case 'C': case 'B': case 0x8e: {
        const auto [p, n] = counted(op);
        const bool bytes = op == 'C' || op == 'B' || op == 0x8e;
        push(make_string(bytes ? Kind::Bytes : Kind::String, p, n));
        break;
      }
      case 0x8a: case 0x8b: {  // LONG1, LONG4
        const auto [p, n] = counted(op);
        push(make_int_from_le(p, n));
        break;
      }
      case '}': push(make_dict()); break;
      case ']': push(make_seq(Kind::List, {})); break;
      case ')': push(make_seq(Kind::Tuple, {})); break;
      case 't':
      case 'l': {  // TUPLE / LIST from the items above the innermost MARK
        const std::size_t m = pop_mark();
        std::vector<Value> items(stack_.begin() + std::ptrdiff_t(m), stack_.end());
        stack_.resize(m);
        push(make_seq(op == 't' ? Kind::Tuple : Kind::List, std::move(items)));
        break;
      }
      case 0x85:
      case 0x86:
      case 0x87: {  // TUPLE1..3
        const std::size_t n = std::size_t(op - 0x84);
        std::vector<Value> items(n);
        for (std::size_t k = n; k-- > 0;) items[k] = pop();
        push(make_seq(Kind::Tuple, std::move(items)));
        break;
      }
      case 'd': {  // DICT from key/value pairs above the MARK
        const std::size_t m = pop_mark();
        if ((stack_.size() - m) % 2) fail("DICT with an odd number of items");
        Value d = make_dict();
        for (std::size_t k = m; k < stack_.size(); k += 2) dict_set(d, stack_[k], stack_[k + 1]);
        stack_.resize(m);
        push(d);
        break;
      }
      case 'q': {  // BINPUT
        const std::uint32_t idx = u8();
        memo_put(idx, top());
        break;
      }
      case 'r': {  // LONG_BINPUT
        const std::uint32_t idx = u32();
        memo_put(idx, top());
        break;
      }
      case 0x94: {  // MEMOIZE
        const Value v = top();
        memo_put(std::uint32_t(memo_.size()), v);
        break;
      }
      case 'h':
      case 'j': {  // BINGET / LONG_BINGET
        const std::uint32_t idx = op == 'h' ? u8() : u32();
        auto it = memo_.find(idx);
        if (it == memo_.end())
          fail("pickle memo get of unknown index " + std::to_string(idx) + " (memo out of range)");
        push(it->second);
        break;
      }
      case 's': {  // SETITEM
        const Value v = pop();
        const Value k = pop();
        dict_set(top(), k, v);
        break;
      }
      case 'u': {  // SETITEMS
        const std::size_t m = pop_mark();
        if (m == 0 || stack_.size() < m) fail("pickle stack underflow (SETITEMS without a dict)");
        if ((stack_.size() - m) % 2) fail("SETITEMS with an odd number of items");
        Value d = stack_[m - 1];
        if (!marks_.empty() && m - 1 < marks_.back()) fail("pickle stack underflow (SETITEMS without a dict)");
        for (std::size_t k = m; k < stack_.size(); k += 2) dict_set(d, stack_[k], stack_[k + 1]);
        stack_.resize(m);
        break;
      }
      case 'a': {  // APPEND
        const Value v = pop();
        const Value& l = top();
        if (l.kind != Kind::List) fail(std::string("APPEND to a ") + kind_name(l.kind) + ", not a list");
        count_elements(1);
        seqs_[std::size_t(l.i)].push_back(v);
        break;
      }
      case 'e': {  // APPENDS
        const std::size_t m = pop_mark();
        if (m == 0 || (!marks_.empty() && m - 1 < marks_.back()))
          fail("pickle stack underflow (APPENDS without a list)");
        const Value l = stack_[m - 1];
        if (l.kind != Kind::List) fail(std::string("APPENDS to a ") + kind_name(l.kind) + ", not a list");
        count_elements(stack_.size() - m);
        std::vector<Value>& dst = seqs_[std::size_t(l.i)];
        dst.insert(dst.end(), stack_.begin() + std::ptrdiff_t(m), stack_.end());
        stack_.resize(m);
        break;
      }
      case 'c': {  // GLOBAL "module\nname\n": checked against the allow-list right here
        const std::string module = read_line();
        const std::string name = read_line();
        push(resolve_global(module, name));
        break;
      }
      case 0x93: {  // STACK_GLOBAL
        const Value name = pop();
        const Value module = pop();
        if (module.kind != Kind::String || name.kind != Kind::String) fail("STACK_GLOBAL operands are not strings");
        push(resolve_global(str(module), str(name)));
        break;
      }
      case 'R': {  // REDUCE
        const Value args = pop();
        const Value fn = pop();
        push(call(fn, args, "REDUCE"));
        break;
      }
      case 0x81: {  // NEWOBJ: cls.__new__(cls, *args); only OrderedDict makes sense here
        const Value args = pop();
        const Value cls = pop();
        if (cls.kind != Kind::Global || static_cast<GlobalId>(cls.i) != GlobalId::OrderedDict)
          fail(std::string("NEWOBJ on a ") + (cls.kind == Kind::Global ? global_name(static_cast<GlobalId>(cls.i)) : kind_name(cls.kind)) +
               " is not allowed");
        push(call(cls, args, "NEWOBJ"));
        break;
      }
      case 'b': {  // BUILD: only dicts (OrderedDict state such as _metadata), and the state is ignored
        pop();
        const Value& target = top();
        if (target.kind != Kind::Dict) fail(std::string("BUILD on a ") + kind_name(target.kind) + " is not allowed");
        break;
      }
      case 'Q': {  // BINPERSID
        const Value pid = pop();
        if (!persistent_load_) fail("unexpected persistent id in this pickle");
        push(persistent_load_(*this, pid));
        break;
      }
      default: {
        const OpInfo info = op_info(op);
        std::string msg = "unsupported pickle opcode " + hex_byte(op);
        if (info.name) msg += std::string(" (") + info.name + ")";
        fail(msg);
      }
    }
  }
}

}  // namespace psmnet::pickle
