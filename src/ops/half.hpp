// IEEE 754 binary16 ("half") on the host, for fp16 storage (kernels/storage.cl): float -> half rounds to
// nearest, ties to even, as the kernels' vstore_half*_rte do, so a tensor the host converts is bit for
// bit what a kernel would store; half -> float is exact.
#pragma once
#include <cstdint>
#include <cstring>
#include <vector>

namespace psmnet::ops {

inline std::uint16_t half_from_float(float f) {
  std::uint32_t x;
  std::memcpy(&x, &f, 4);
  const std::uint16_t sign = std::uint16_t((x >> 16) & 0x8000u);
  const std::uint32_t abs = x & 0x7fffffffu;
  if (abs >= 0x7f800000u)  // Inf stays Inf; NaN stays a (quiet) NaN
    return std::uint16_t(sign | 0x7c00u | (abs > 0x7f800000u ? 0x200u | ((abs >> 13) & 0x3ffu) : 0u));
  if (abs >= 0x477ff000u) return std::uint16_t(sign | 0x7c00u);  // rounds to >= 65520: overflow to Inf
  if (abs < 0x38800000u) {  // below the smallest normal half (2^-14): a subnormal half (or zero)
    // The value in units of 2^-24, rounded to nearest even: shift the 24-bit significand right.
    if (abs < 0x33000000u) return sign;  // below 2^-25: rounds to 0 (2^-25 itself ties to 0, even)
    const std::uint32_t mant = (abs & 0x7fffffu) | 0x800000u;
    const int shift = 126 - int(abs >> 23);  // 14..24 for exponents 2^-15 .. 2^-25
    const std::uint32_t q = mant >> shift, rest = mant & ((1u << shift) - 1), halfway = 1u << (shift - 1);
    const std::uint32_t r = q + (rest > halfway || (rest == halfway && (q & 1u)) ? 1u : 0u);
    return std::uint16_t(sign | r);
  }
  // Normal: rebias the exponent (127 -> 15) and round the 23-bit mantissa to 10 bits (a carry into the
  // exponent is the correct result, up to the largest finite half 65504).
  const std::uint32_t base = abs - 0x38000000u;  // exponent rebiased, mantissa still 23 bits
  const std::uint32_t q = base >> 13, rest = base & 0x1fffu;
  return std::uint16_t(sign | (q + (rest > 0x1000u || (rest == 0x1000u && (q & 1u)) ? 1u : 0u)));
}

inline float float_from_half(std::uint16_t h) {
  const std::uint32_t sign = std::uint32_t(h & 0x8000u) << 16;
  const std::uint32_t exp = (h >> 10) & 0x1fu, mant = h & 0x3ffu;
  std::uint32_t x;
  if (exp == 0x1f) {
    x = sign | 0x7f800000u | (mant << 13);
  } else if (exp != 0) {
    x = sign | ((exp + 112) << 23) | (mant << 13);
  } else {
    float v = float(mant) * (1.0f / 16777216.0f);  // mant x 2^-24, exact
    std::memcpy(&x, &v, 4);
    x |= sign;
  }
  float f;
  std::memcpy(&f, &x, 4);
  return f;
}

// The float nearest to f that a half holds (round to nearest even): what fp16 storage keeps of f.
inline float round_to_half(float f) { return float_from_half(half_from_float(f)); }

inline std::vector<std::uint16_t> halves_from_floats(const std::vector<float>& v) {
  std::vector<std::uint16_t> out(v.size());
  for (std::size_t i = 0; i < v.size(); ++i) out[i] = half_from_float(v[i]);
  return out;
}
inline std::vector<float> floats_from_halves(const std::vector<std::uint16_t>& v) {
  std::vector<float> out(v.size());
  for (std::size_t i = 0; i < v.size(); ++i) out[i] = float_from_half(v[i]);
  return out;
}

}  // namespace psmnet::ops
