// What each fuzz target does with one input, shared by the libFuzzer targets (fuzz_<target>.cpp) and
// the regression test (tests/test_fuzz_regressions.cpp), so that a kept input is replayed through exactly
// the code that found it. Each function returns normally on success or on psmnet::Error (the documented
// way to refuse bad input); anything else escaping it, or a crash, is a finding.
#pragma once
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>

#include "checkpoint/checkpoint.hpp"
#include "checkpoint/unpickler.hpp"
#include "io/array_io.hpp"
#include "io/calib.hpp"
#include "psmnet/error.hpp"

namespace psmnet::fuzz {

// checkpoint_zip and checkpoint_legacy: the whole file, through the same reader as load_checkpoint.
inline void run_checkpoint(const std::uint8_t* data, std::size_t size) {
  try {
    (void)load_checkpoint_from_memory(std::string(reinterpret_cast<const char*>(data), size), "fuzz.tar");
  } catch (const Error&) {
  }
}

// unpickler: raw pickle bytes, driven the way the checkpoint reader drives it: pickles loaded one after
// another (legacy files hold five), persistent ids answered with a registered storage (as the zip reader
// does, without the zip), and the root values walked through the accessors.
inline void run_unpickler(const std::uint8_t* data, std::size_t size) {
  using pickle::Kind;
  using pickle::Unpickler;
  using pickle::Value;
  try {
    Unpickler u(data, size, "fuzz: ", "pickle");
    u.set_persistent_load([](Unpickler& up, const Value& pid) {
      if (pid.kind != Kind::Tuple || up.seq(pid).size() < 3) up.fail("persistent id is not a tuple");
      pickle::StorageRef s;
      s.key = "0";
      s.root_numel = 4;
      s.numel = 4;
      return up.add_storage(s);
    });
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
        (void)pickle::quote(u.str(root));
      }
    }
  } catch (const Error&) {
  }
}

inline void run_npy(const std::uint8_t* data, std::size_t size) {
  try {
    (void)io::parse_npy(std::string(reinterpret_cast<const char*>(data), size), "fuzz.npy");
  } catch (const Error&) {
  }
}

inline void run_pfm(const std::uint8_t* data, std::size_t size) {
  try {
    (void)io::parse_pfm(std::string(reinterpret_cast<const char*>(data), size), "fuzz.pfm");
  } catch (const Error&) {
  }
}

// calib: arbitrary bytes as a Middlebury calib.txt (io::parse_middlebury_calib, the parser behind both
// eval's and infer --calib's readers); what it accepts must hold the documented invariants.
inline void run_calib(const std::uint8_t* data, std::size_t size) {
  try {
    const io::MiddleburyCalib c =
        io::parse_middlebury_calib(std::string(reinterpret_cast<const char*>(data), size), "fuzz.txt");
    if (!(c.focal > 0) || !(c.baseline_mm > 0) || !std::isfinite(c.focal) || !std::isfinite(c.baseline_mm) ||
        !std::isfinite(c.cx) || !std::isfinite(c.cy) || (c.doffs && !std::isfinite(*c.doffs)))
      __builtin_trap();
    for (const auto& v : {c.width, c.height, c.ndisp})
      if (v && (*v < 1 || *v > (1 << 20))) __builtin_trap();
  } catch (const Error&) {
  }
}

}  // namespace psmnet::fuzz
