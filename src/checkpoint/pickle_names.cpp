// The pickle vocabulary: opcode names (for messages), the allow-list of globals, value kind and storage
// type names, and quoting of untrusted text for messages.
#include <string>

#include "checkpoint/unpickler.hpp"

namespace psmnet::pickle {

namespace {

// Names of all pickle opcodes (protocols 0..5), for messages; `supported` marks the ones implemented.
constexpr struct {
  std::uint8_t op;
  OpInfo info;
} kOpcodes[] = {
    {'(', "MARK", true}, {'.', "STOP", true}, {'0', "POP", true}, {'1', "POP_MARK", true}, {'2', "DUP", true},
    {'F', "FLOAT", false}, {'I', "INT", false}, {'J', "BININT", true}, {'K', "BININT1", true}, {'L', "LONG", false},
    {'M', "BININT2", true}, {'N', "NONE", true}, {'P', "PERSID", false}, {'Q', "BINPERSID", true},
    {'R', "REDUCE", true}, {'S', "STRING", false}, {'T', "BINSTRING", true}, {'U', "SHORT_BINSTRING", true},
    {'V', "UNICODE", false}, {'X', "BINUNICODE", true}, {'a', "APPEND", true}, {'b', "BUILD", true},
    {'c', "GLOBAL", true}, {'d', "DICT", true}, {'}', "EMPTY_DICT", true}, {'e', "APPENDS", true},
    {'g', "GET", false}, {'h', "BINGET", true}, {'i', "INST", false}, {'j', "LONG_BINGET", true}, {'l', "LIST", true},
    {']', "EMPTY_LIST", true}, {'o', "OBJ", false}, {'p', "PUT", false}, {'q', "BINPUT", true},
    {'r', "LONG_BINPUT", true}, {'s', "SETITEM", true}, {'t', "TUPLE", true}, {')', "EMPTY_TUPLE", true},
    {'u', "SETITEMS", true}, {'G', "BINFLOAT", true}, {0x80, "PROTO", true}, {0x81, "NEWOBJ", true},
    {0x82, "EXT1", false}, {0x83, "EXT2", false}, {0x84, "EXT4", false}, {0x85, "TUPLE1", true},
    {0x86, "TUPLE2", true}, {0x87, "TUPLE3", true}, {0x88, "NEWTRUE", true}, {0x89, "NEWFALSE", true},
    {0x8a, "LONG1", true}, {0x8b, "LONG4", true}, {'B', "BINBYTES", true}, {'C', "SHORT_BINBYTES", true},
    {0x8c, "SHORT_BINUNICODE", true}, {0x8d, "BINUNICODE8", true}, {0x8e, "BINBYTES8", true},
    {0x8f, "EMPTY_SET", false}, {0x90, "ADDITEMS", false}, {0x91, "FROZENSET", false}, {0x92, "NEWOBJ_EX", false},
    {0x93, "STACK_GLOBAL", true}, {0x94, "MEMOIZE", true}, {0x95, "FRAME", true}, {0x96, "BYTEARRAY8", false},
    {0x97, "NEXT_BUFFER", false}, {0x98, "READONLY_BUFFER", false},
};

}  // namespace

OpInfo op_info(std::uint8_t op) {
  for (const auto& o : kOpcodes)
    if (o.op == op) return o.info;
  return {nullptr, false};
}

namespace {

struct GlobalEntry {
  const char* module;
  const char* name;
  GlobalId id;
};

constexpr GlobalEntry kAllowedGlobals[] = {
    {"collections", "OrderedDict", GlobalId::OrderedDict},
    {"torch._utils", "_rebuild_tensor_v2", GlobalId::RebuildTensorV2},
    {"torch._utils", "_rebuild_tensor", GlobalId::RebuildTensor},
    {"torch._utils", "_rebuild_parameter", GlobalId::RebuildParameter},
    {"torch", "FloatStorage", GlobalId::FloatStorage},
    {"torch", "DoubleStorage", GlobalId::DoubleStorage},
    {"torch", "HalfStorage", GlobalId::HalfStorage},
    {"torch", "LongStorage", GlobalId::LongStorage},
    {"torch", "IntStorage", GlobalId::IntStorage},
    {"torch", "ShortStorage", GlobalId::ShortStorage},
    {"torch", "CharStorage", GlobalId::CharStorage},
    {"torch", "ByteStorage", GlobalId::ByteStorage},
    {"torch", "BoolStorage", GlobalId::BoolStorage},
    // Checkpoints saved from a GPU (the published PSMNet releases) name the CUDA storage types; the
    // bytes are the same, and the location ('cuda:0') is ignored.
    {"torch.cuda", "FloatStorage", GlobalId::FloatStorage},
    {"torch.cuda", "DoubleStorage", GlobalId::DoubleStorage},
    {"torch.cuda", "HalfStorage", GlobalId::HalfStorage},
    {"torch.cuda", "LongStorage", GlobalId::LongStorage},
    {"torch.cuda", "IntStorage", GlobalId::IntStorage},
    {"torch.cuda", "ShortStorage", GlobalId::ShortStorage},
    {"torch.cuda", "CharStorage", GlobalId::CharStorage},
    {"torch.cuda", "ByteStorage", GlobalId::ByteStorage},
    {"torch.cuda", "BoolStorage", GlobalId::BoolStorage},
};

}  // namespace

std::string hex_byte(std::uint8_t b) {
  static const char* digits = "0123456789abcdef";
  std::string s = "0x";
  s += digits[b >> 4];
  s += digits[b & 15];
  return s;
}

const GlobalId* allowed_global(const std::string& module, const std::string& name) {
  for (const GlobalEntry& g : kAllowedGlobals)
    if (module == g.module && name == g.name) return &g.id;
  return nullptr;
}

const char* kind_name(Kind k) {
  switch (k) {
    case Kind::None: return "None";
    case Kind::Bool: return "bool";
    case Kind::Int: return "int";
    case Kind::BigInt: return "int";
    case Kind::Float: return "float";
    case Kind::String: return "str";
    case Kind::Bytes: return "bytes";
    case Kind::List: return "list";
    case Kind::Tuple: return "tuple";
    case Kind::Dict: return "dict";
    case Kind::Global: return "global";
    case Kind::Storage: return "storage";
    case Kind::Tensor: return "tensor";
  }
  return "?";
}

const char* global_name(GlobalId g) {
  switch (g) {
    case GlobalId::OrderedDict: return "collections.OrderedDict";
    case GlobalId::RebuildTensorV2: return "torch._utils._rebuild_tensor_v2";
    case GlobalId::RebuildTensor: return "torch._utils._rebuild_tensor";
    case GlobalId::RebuildParameter: return "torch._utils._rebuild_parameter";
    case GlobalId::FloatStorage: return "torch.FloatStorage";
    case GlobalId::DoubleStorage: return "torch.DoubleStorage";
    case GlobalId::HalfStorage: return "torch.HalfStorage";
    case GlobalId::LongStorage: return "torch.LongStorage";
    case GlobalId::IntStorage: return "torch.IntStorage";
    case GlobalId::ShortStorage: return "torch.ShortStorage";
    case GlobalId::CharStorage: return "torch.CharStorage";
    case GlobalId::ByteStorage: return "torch.ByteStorage";
    case GlobalId::BoolStorage: return "torch.BoolStorage";
  }
  return "?";
}

bool is_storage_type(GlobalId g) {
  return g != GlobalId::OrderedDict && g != GlobalId::RebuildTensorV2 && g != GlobalId::RebuildTensor &&
         g != GlobalId::RebuildParameter;
}

std::size_t element_size(GlobalId g) {
  switch (g) {
    case GlobalId::FloatStorage: return 4;
    case GlobalId::DoubleStorage: return 8;
    case GlobalId::HalfStorage: return 2;
    case GlobalId::LongStorage: return 8;
    case GlobalId::IntStorage: return 4;
    case GlobalId::ShortStorage: return 2;
    case GlobalId::CharStorage: return 1;
    case GlobalId::ByteStorage: return 1;
    case GlobalId::BoolStorage: return 1;
    default: return 0;
  }
}

std::string quote(std::string_view s) {
  constexpr std::size_t kMax = 120;
  std::string out = "'";
  for (std::size_t i = 0; i < s.size() && i < kMax; ++i) {
    auto c = static_cast<unsigned char>(s[i]);
    if (c == '\\' || c == '\'') {
      out += '\\';
      out += char(c);
    } else if (c >= 0x20 && c < 0x7f) {
      out += char(c);
    } else {
      out += "\\x";
      out += hex_byte(c).substr(2);
    }
  }
  if (s.size() > kMax) out += "...";
  out += "'";
  return out;
}

}  // namespace psmnet::pickle
