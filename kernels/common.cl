// Included first by every program (not a program of its own): what all kernels share.
//
// -Wpsabi: on a CPU without AVX-512, clang notes at every call that passes or returns a 16-lane vector
// (our helpers and the builtins alike: vload16, vstore16, fma on float16) that "AVX vector argument ...
// changes the ABI". The note concerns calls between objects compiled with and without AVX-512; an OpenCL
// program is one module compiled for one target together with the driver's builtin library, so no such
// call exists. PoCL prints each build's "N warnings generated." on stderr, so this one diagnostic, and no
// other, is turned off here. tests/stock_clang checks every variant with -march=haswell for the rest.
#ifndef PSMNET_COMMON_CL
#define PSMNET_COMMON_CL
#if defined(__clang__) && defined(__has_warning)
#if __has_warning("-Wpsabi")
#pragma clang diagnostic ignored "-Wpsabi"
#endif
#endif

// Token pasting after macro expansion: CAT(float, 16) is float16, CAT(vload, N) is vloadN.
#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)

// A hint that the bytes [p, p + bytes) are read soon: on a CPU target, a prefetch instruction per 64-byte
// line (clang's __builtin_prefetch; OpenCL's prefetch() is empty in PoCL), elsewhere nothing. Where a
// kernel walks many planes of a tensor too large for the cache (one stream per input channel, 1.5 MB
// apart at 256x512), the hardware prefetchers miss them and each line costs a memory latency. The
// address goes through an integer because the builtin takes a private pointer; a CPU's address spaces
// are one.
#if defined(__x86_64__) || defined(__aarch64__)
static inline void prefetch_bytes(const __global void* p, int bytes) {
  // Every 64 bytes from p, then the last byte: each line of the span is hit (one twice, at most), and the
  // count follows from bytes alone, so that a constant size unrolls into that many prefetches with no
  // branch on the address (a loop over the lines takes 1 or 2 trips by the alignment, a branch that
  // follows the address in conv3d's channel loop).
  const ulong a = (ulong)p;
  for (int k = 0; k < (bytes + 63) / 64; ++k) __builtin_prefetch((const void*)(a + 64 * (ulong)k), 0, 3);
  __builtin_prefetch((const void*)(a + (ulong)bytes - 1), 0, 3);
}
// The line holding p: one instruction, for spans known to be whole aligned lines (prefetch_bytes' extra
// last-byte prefetch is one more instruction among a GEMM's few FMAs per channel).
static inline void prefetch_line(const __global void* p) { __builtin_prefetch((const void*)(ulong)p, 0, 3); }
#else
static inline void prefetch_bytes(const __global void* p, int bytes) {}
static inline void prefetch_line(const __global void* p) {}
#endif
#endif  // PSMNET_COMMON_CL
