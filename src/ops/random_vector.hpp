// Reproducible random tensor contents (uniform floats from a seeded mt19937): the one helper of the tests,
// the kernel benchmarks, `tune`'s scratch inputs and the selftest's inputs.
#pragma once
#include <cstddef>
#include <cstdint>
#include <random>
#include <vector>

namespace psmnet {

inline std::vector<float> random_vector(std::size_t n, std::uint32_t seed, float lo = -1.f, float hi = 1.f) {
  std::mt19937 gen(seed);
  std::uniform_real_distribution<float> dist(lo, hi);
  std::vector<float> v(n);
  for (auto& x : v) x = dist(gen);
  return v;
}

}  // namespace psmnet
