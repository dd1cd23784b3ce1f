// Included by the 3D part's kernels (conv3d.cl, deconv3d.cl via channel_vector.cl, conv2d_winograd.cl;
// not a program of its own): how an arena tensor element is stored. The host adds -DSTORAGE_HALF=1 for fp16 storage (psmnet::Precision::Fp16Storage):
// tensors are then `half` in memory, read with vload_half* and written with vstore_half*_rte (round to
// nearest even), which are core OpenCL and need no cl_khr_fp16. All arithmetic stays float. Without the
// option (fp32, the default) the macros are plain float loads and stores.
//   SLOAD(i, p)            element i of p, as float
//   SSTORE(v, i, p)        p[i] = v
//   SLOADN(N, i, p)        floatN from p + i * N (N = 2, 4, 8, 16), as vloadN
//   SSTOREN(N, v, i, p)    floatN v to p + i * N, as vstoreN
// OLOAD, OSTORE, OLOADN, OSTOREN (type out_storage_t): the same for an op's output and residual, which
// -DOUT_FLOAT=1 keeps float while the inputs are half (conv3d writing the costs the regression reads);
// OSTORE16_STREAM a 16-float output store that may bypass the caches, sload16_masked a row's 16 elements
// with those outside the row zeroed (below).
#include "common.cl"

#ifndef PSMNET_STORAGE_CL
#define PSMNET_STORAGE_CL
#ifdef STORAGE_HALF
#define storage_t half
#define SLOAD(i, p) vload_half((i), (p))
#define SSTORE(v, i, p) vstore_half_rte((v), (i), (p))
#define SLOADN(N, i, p) CAT(vload_half, N)((i), (p))
#define SSTOREN(N, v, i, p) CAT(CAT(vstore_half, N), _rte)((v), (i), (p))
#else
#define storage_t float
#define SLOAD(i, p) ((p)[i])
#define SSTORE(v, i, p) ((p)[i] = (v))
#define SLOADN(N, i, p) CAT(vload, N)((i), (p))
#define SSTOREN(N, v, i, p) CAT(vstore, N)((v), (i), (p))
#endif
#if (defined(STORAGE_HALF) && !defined(OUT_FLOAT)) || defined(OUT_HALF)
#define out_storage_t half
#define OLOAD(i, p) vload_half((i), (p))
#define OSTORE(v, i, p) vstore_half_rte((v), (i), (p))
#define OLOADN(N, i, p) CAT(vload_half, N)((i), (p))
#define OSTOREN(N, v, i, p) CAT(CAT(vstore_half, N), _rte)((v), (i), (p))
#else
#define out_storage_t float
#define OLOAD(i, p) ((p)[i])
#define OSTORE(v, i, p) ((p)[i] = (v))
#define OLOADN(N, i, p) CAT(vload, N)((i), (p))
#define OSTOREN(N, v, i, p) CAT(vstore, N)((v), (i), (p))
#endif

// 16 elements from p as float, lane i zero where x + i lies outside [0, W) (p holds column x of a row): one
// load, masked after it. It may read a neighbouring row's elements; the caller keeps it inside the tensor.
static inline __attribute__((always_inline)) float16 sload16_masked(__global const storage_t* p, int x, int W) {
  const int16 xs = (int16)(x) + (int16)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  return select((float16)(0.0f), SLOADN(16, 0, p), (xs >= (int16)(0)) & (xs < (int16)(W)));
}

// OSTORE16_STREAM(stream, v, p): OSTOREN(16, v, 0, p), as a non-temporal store where stream is set, the
// output float, the target x86 and p a whole 64-byte line. For an output larger than the last-level cache
// (the host sets stream, ops/stream_store.hpp): its lines are evicted before the next op reads them anyway,
// and a plain store first reads each line it writes (write-allocate), a third more memory traffic.
#if defined(__x86_64__) && !((defined(STORAGE_HALF) && !defined(OUT_FLOAT)) || defined(OUT_HALF))
#define OSTORE16_STREAM(stream, v, p)                                      \
  do {                                                                    \
    if ((stream) && ((ulong)(p) & 63) == 0)                               \
      __builtin_nontemporal_store((v), (__global float16*)(p));           \
    else                                                                  \
      OSTOREN(16, (v), 0, (p));                                           \
  } while (0)
#else
#define OSTORE16_STREAM(stream, v, p) OSTOREN(16, (v), 0, (p))
#endif
#endif  // PSMNET_STORAGE_CL
