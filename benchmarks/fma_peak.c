// The physical FMA peak of this CPU: each thread (one per online core) runs 12 independent vector FMA
// chains, AVX-512 (zmm) where the compiler targets it, else AVX2 (ymm), for about a second; the best of
// 3 rounds is printed in GFLOP/s (an FMA counts 2). Build with -O3 -march=native (benchmarks/peak_check.sh).
// The empty asm with "+x"/"+v" operands keeps every chain live, so the compiler can neither fold nor drop it.
#include <immintrin.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#if defined(__AVX512F__)
typedef __m512 vec;
#define LANES 16
#define FMA(a, b, c) _mm512_fmadd_ps(a, b, c)
#define SET1(x) _mm512_set1_ps(x)
#define KEEP(v) __asm__ volatile("" : "+v"(v))
#define ISA "AVX-512"
#elif defined(__AVX2__) && defined(__FMA__)
typedef __m256 vec;
#define LANES 8
#define FMA(a, b, c) _mm256_fmadd_ps(a, b, c)
#define SET1(x) _mm256_set1_ps(x)
#define KEEP(v) __asm__ volatile("" : "+x"(v))
#define ISA "AVX2+FMA"
#else
#error "fma_peak.c needs AVX2+FMA or AVX-512 (build with -march=native on such a CPU)"
#endif

#define CHAINS 12
static const long kIters = 50L * 1000 * 1000;

static void* run(void* arg) {
  // Twelve named accumulators, not an array: an array element the asm touches may be kept in memory,
  // and a store-load round trip in each chain halved the rate.
  const vec a = SET1(0.999999f), b = SET1(1e-6f);
  vec c0 = SET1(0), c1 = SET1(1), c2 = SET1(2), c3 = SET1(3), c4 = SET1(4), c5 = SET1(5);
  vec c6 = SET1(6), c7 = SET1(7), c8 = SET1(8), c9 = SET1(9), c10 = SET1(10), c11 = SET1(11);
  for (long i = 0; i < kIters; ++i) {
#define STEP(c) c = FMA(c, a, b); KEEP(c);
    STEP(c0) STEP(c1) STEP(c2) STEP(c3) STEP(c4) STEP(c5) STEP(c6) STEP(c7) STEP(c8) STEP(c9) STEP(c10) STEP(c11)
  }
  const vec all[CHAINS] = {c0, c1, c2, c3, c4, c5, c6, c7, c8, c9, c10, c11};
  float sum = 0, lanes[LANES];
  for (int k = 0; k < CHAINS; ++k) {
    memcpy(lanes, &all[k], sizeof lanes);
    for (int l = 0; l < LANES; ++l) sum += lanes[l];
  }
  *(float*)arg = sum;
  return NULL;
}

static double now(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

int main(void) {
  long threads = sysconf(_SC_NPROCESSORS_ONLN);
  if (threads < 1 || threads > 1024) threads = 1;
  pthread_t* tid = malloc(sizeof(pthread_t) * threads);
  float* sums = malloc(sizeof(float) * threads);
  double best = 0;
  for (int round = 0; round < 3; ++round) {
    const double t0 = now();
    for (long t = 0; t < threads; ++t) pthread_create(&tid[t], NULL, run, &sums[t]);
    for (long t = 0; t < threads; ++t) pthread_join(tid[t], NULL);
    const double gflops = 2.0 * CHAINS * LANES * (double)kIters * threads / (now() - t0) * 1e-9;
    if (gflops > best) best = gflops;
  }
  printf("%s %ld threads: %.1f GFLOP/s (checksum %g)\n", ISA, threads, best, (double)sums[0]);
  free(tid);
  free(sums);
  return 0;
}
