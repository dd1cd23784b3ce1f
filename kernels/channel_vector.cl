// Included by conv3d.cl and deconv3d.cl (not a program of its own): vec_t is TCO output channels as
// one OpenCL vector (float for TCO == 1), with matching loads and stores; and the epilogue store both use.
// The residual and output are stored as storage.cl's out_storage_t; weights and the private tile are float.
#include "common.cl"

#include "storage.cl"
#if TCO == 1
typedef float vec_t;
#define VLOAD(i, p) ((p)[i])
#define VSTORE(v, i, p) ((p)[i] = (v))
#else
typedef CAT(float, TCO) vec_t;
#define VLOAD(i, p) CAT(vload, TCO)(i, p)
#define VSTORE(v, i, p) CAT(vstore, TCO)(v, i, p)
#endif

// Stores channel l's first N tile voxels at out[obase + l * ovol + t] (+ residual, ReLU); the kernel names
// tile, obase, ovol, res, res_off, out and out_off. No unroll pragma: N is a constant on the hot path
// (LLVM unrolls that anyway) and not on the partial-tile one.
#define STORE_CHANNEL(N)                       \
  {                                            \
    const int o = obase + l * ovol;            \
    for (int t = 0; t < (N); ++t) {            \
      float r = tile[t][l];                    \
      if (RESIDUAL) r += OLOAD(res_off + o + t, res); \
      if (RELU) r = fmax(r, 0.0f);             \
      OSTORE(r, out_off + o + t, out);         \
    }                                          \
  }

// The full-tile store of STORE_CHANNEL when N is 2, 4, 8 or 16 (a compile-time constant): channel l's
// voxels gathered into one vector, then residual add, ReLU and the store as vector operations; 16 voxels
// (a whole line) with STREAM set (the kernel defines it) bypass the caches, OSTORE16_STREAM.
#define STORE_CHANNEL_VN(N)                                   \
  {                                                           \
    const int o = obase + l * ovol;                           \
    float col[N];                                             \
    _Pragma("unroll") for (int t = 0; t < (N); ++t) col[t] = tile[t][l]; \
    CAT(float, N) r = CAT(vload, N)(0, col);                  \
    if (RESIDUAL) r += OLOADN(N, 0, res + res_off + o);       \
    if (RELU) r = fmax(r, (CAT(float, N))(0.0f));             \
    STORE_N_##N(r, out + out_off + o);                        \
  }
#define STORE_N_2(r, p) OSTOREN(2, r, 0, p)
#define STORE_N_4(r, p) OSTOREN(4, r, 0, p)
#define STORE_N_8(r, p) OSTOREN(8, r, 0, p)
#define STORE_N_16(r, p) OSTORE16_STREAM(STREAM, r, p)
