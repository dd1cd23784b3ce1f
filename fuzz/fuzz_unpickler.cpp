// libFuzzer target: raw pickle bytes straight into the restricted unpickler, the way load_checkpoint
// drives it: pickles are loaded one after another until the input is used up, persistent ids are
// answered with a registered storage (as the zip reader does, without the zip), and the root values are
// walked through the accessors. Only psmnet::Error may come out.
#include <cstddef>
#include <cstdint>
#include <string>

#include "checkpoint/unpickler.hpp"
#include "psmnet/error.hpp"

using psmnet::pickle::Kind;
using psmnet::pickle::Unpickler;
using psmnet::pickle::Value;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  try {
    Unpickler u(data, size, "fuzz: ", "pickle");
    u.set_persistent_load([](Unpickler& up, const Value& pid) {
      if (pid.kind != Kind::Tuple || up.seq(pid).size() < 3) up.fail("persistent id is not a tuple");
      psmnet::pickle::StorageRef s;
      s.key = "0";
      s.root_numel = 4;
      s.numel = 4;
      return up.add_storage(s);
    });
    // A few pickles at most: legacy checkpoints hold five.
    for (int k = 0; k < 8 && u.position() < size; ++k) {
      const Value root = u.load();
      if (root.kind == Kind::Dict) {
        for (const auto& kv : u.dict(root).items) {
          if (kv.first.kind == Kind::String) (void)u.dict_get(root, u.str(kv.first));
          if (kv.second.kind == Kind::Tensor) (void)u.storage_at(u.tensor(kv.second).storage);
        }
      } else if (root.kind == Kind::List || root.kind == Kind::Tuple) {
        (void)u.seq(root).size();
      } else if (root.kind == Kind::String || root.kind == Kind::Bytes || root.kind == Kind::BigInt) {
        (void)psmnet::pickle::quote(u.str(root));
      }
    }
  } catch (const psmnet::Error&) {
  }
  return 0;
}
