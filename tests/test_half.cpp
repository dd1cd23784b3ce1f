// The host's float <-> half conversion (ops/half.hpp) against IEEE 754 binary16 values written out by hand.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdint>
#include <limits>

#include "ops/half.hpp"
#include "test_util.hpp"

using namespace psmnet;
using ops::float_from_half;
using ops::half_from_float;

TEST_CASE("half_from_float rounds to nearest, ties to even, like vstore_half_rte", "[half][fp16]") {
  // Exact values.
  CHECK(half_from_float(0.0f) == 0x0000);
  CHECK(half_from_float(-0.0f) == 0x8000);
  CHECK(half_from_float(1.0f) == 0x3c00);
  CHECK(half_from_float(-2.0f) == 0xc000);
  CHECK(half_from_float(65504.0f) == 0x7bff);              // largest finite half
  CHECK(half_from_float(std::ldexp(1.0f, -14)) == 0x0400);  // smallest normal
  CHECK(half_from_float(std::ldexp(1.0f, -24)) == 0x0001);  // smallest subnormal
  // Ties: 1 + 2^-11 lies halfway between 1 (even) and 1 + 2^-10 (odd): to 1; 1 + 3 * 2^-11: to 1 + 2^-9 (even).
  CHECK(half_from_float(1.0f + std::ldexp(1.0f, -11)) == 0x3c00);
  CHECK(half_from_float(1.0f + 3 * std::ldexp(1.0f, -11)) == 0x3c02);
  // Just above a tie rounds up.
  CHECK(half_from_float(std::nextafter(1.0f + std::ldexp(1.0f, -11), 2.0f)) == 0x3c01);
  // A carry from the mantissa into the exponent: 2 - 2^-12 rounds to 2.
  CHECK(half_from_float(2.0f - std::ldexp(1.0f, -12)) == 0x4000);
  // Overflow: 65520 (halfway to 65536) ties away from the odd 65504 to Inf; just below stays 65504.
  CHECK(half_from_float(65520.0f) == 0x7c00);
  CHECK(half_from_float(std::nextafter(65520.0f, 0.0f)) == 0x7bff);
  CHECK(half_from_float(-1e9f) == 0xfc00);
  CHECK(half_from_float(std::numeric_limits<float>::infinity()) == 0x7c00);
  CHECK((half_from_float(std::nanf("")) & 0x7c00) == 0x7c00);
  CHECK((half_from_float(std::nanf("")) & 0x03ff) != 0);
  // Subnormals: 2^-25 ties to 0 (even), 3 * 2^-25 ties to 2 * 2^-24 (even), just above 2^-25 gives 2^-24.
  CHECK(half_from_float(std::ldexp(1.0f, -25)) == 0x0000);
  CHECK(half_from_float(3 * std::ldexp(1.0f, -25)) == 0x0002);
  CHECK(half_from_float(std::nextafter(std::ldexp(1.0f, -25), 1.0f)) == 0x0001);
  CHECK(half_from_float(std::ldexp(1.0f, -30)) == 0x0000);
  // Rounding up from the subnormal range into the smallest normal.
  CHECK(half_from_float(std::ldexp(1.0f, -14) - std::ldexp(1.0f, -26)) == 0x0400);
  // 0.1 = 0x2e66 (0.0999755859375).
  CHECK(half_from_float(0.1f) == 0x2e66);
}

TEST_CASE("float_from_half is exact and inverts half_from_float on every finite half", "[half][fp16]") {
  CHECK(float_from_half(0x3c00) == 1.0f);
  CHECK(float_from_half(0x0001) == std::ldexp(1.0f, -24));
  CHECK(float_from_half(0x7bff) == 65504.0f);
  CHECK(float_from_half(0x2e66) == 0.0999755859375f);
  CHECK(std::isinf(float_from_half(0xfc00)));
  CHECK(std::isnan(float_from_half(0x7e00)));
  int mismatches = 0;
  for (std::uint32_t h = 0; h < 0x10000; ++h) {
    if ((h & 0x7c00) == 0x7c00) continue;  // Inf and NaN
    if (half_from_float(float_from_half(std::uint16_t(h))) != h) ++mismatches;
  }
  CHECK(mismatches == 0);
}

TEST_CASE("half_from_float picks the nearer neighbour for values between halves", "[half][fp16]") {
  // Against a brute-force nearest search over the two neighbouring halves, on values of many magnitudes.
  auto values = test::random_vector(20000, 7, -1.f, 1.f);
  int wrong = 0;
  for (std::size_t i = 0; i < values.size(); ++i) {
    const float f = std::ldexp(values[i], int(i % 40) - 24);  // 2^-24 .. 2^15
    const std::uint16_t h = half_from_float(f);
    const double err = std::fabs(double(float_from_half(h)) - double(f));
    // Neither neighbour of h (same sign, one ulp either way) may be strictly closer.
    for (int step : {-1, 1}) {
      const int n = int(h & 0x7fff) + step;
      if (n < 0 || n >= 0x7c00) continue;
      const std::uint16_t nb = std::uint16_t((h & 0x8000) | n);
      if (std::fabs(double(float_from_half(nb)) - double(f)) < err) ++wrong;
    }
  }
  CHECK(wrong == 0);
}
