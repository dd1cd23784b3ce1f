// ConvTranspose3d, kernel 3, stride 2, padding 1, output_padding 1 (out = 2 * in per axis), as a GATHER
// with a fused epilogue out = act(deconv(in) + bias [+ residual]):
//   out[co][z][y][x] = sum over ci, (kz, ky, kx) with iz = (z + 1 - kz) / 2 integral and in range
//                      (same for y, x) of in[ci][iz][iy][ix] * W[ci][co][kz][ky][kx]
// Per axis the output parity decides the taps: even o = 2m takes tap 1 from i = m; odd o = 2m + 1 takes
// tap 0 from i = m + 1 and tap 2 from i = m. So no zero is ever multiplied.
//
// Tiling: one work-item computes NV vectors of TCO output channels (lane = output channel, GCO = NV * TCO)
// x the 2 * TX outputs x = 2 * ix0 ... 2 * (ix0 + TX) - 1 of one output row (oz, oy), from the TX + 1
// inputs ix0 ... ix0 + TX of each contributing input row: even x use tap 1, odd x taps 0 and 2, so each
// broadcast input feeds 3 FMAs per vector. The row's z/y parity picks 1 or 2 taps per axis, so a
// work-item visits 1, 2 or 4 input rows (per input channel), never a zero-inserted one. The hot loop
// runs over input channels with the same broadcast-FMA as conv3d.cl.
// Weights are re-laid out by the host as [cout / GCO][kz][ky][cin][kx][GCO] (zero-padded), as conv3d.cl.
//
// NDRange: global = (ceil(IW / TX), OH, OD * ceil(cout / GCO)); gid2 = oz * ceil(cout / GCO) + cog (the
// channel groups of a plane one after another, so they share its input rows in cache, as in conv3d.cl).
// Work-items beyond the tensor exit.
//
// Options (-D, all always given by the host, see ops::Deconv3d::schema): TCO in {1, 2, 4, 8, 16}, NV >= 1,
// TX >= 1. ReLU and the residual add are the kernel arguments relu and residual (0/1), as in conv3d.cl;
// stream (0/1): an output larger than the last-level cache, stored past the caches (OSTORE16_STREAM).
#include "common.cl"

#define GCO (NV * TCO)

#include "channel_vector.cl"

#define RELU relu
#define RESIDUAL residual
#define STREAM stream

// Over input channels ci < cin with rows at src + ci * vol (TX + 1 inputs ix0 ... ix0 + TX) and weights
// at w + ci * 3 * GCO: even x = 2 * (ix0 + t) gets W[kx = 1] * in[ix0 + t], odd x = 2 * (ix0 + t) + 1 gets
// W[0] * in[ix0 + t + 1] + W[2] * in[ix0 + t]. CHECKED loads zero at x >= IW.
#define ROW_LOOP(CHECKED)                                                                         \
  for (int ci = 0; ci < cin; ++ci) {                                                              \
    __global const storage_t* s = src + ci * vol;                                                 \
    float row[TX + 1];                                                                            \
    _Pragma("unroll") for (int j = 0; j <= TX; ++j) row[j] = (!(CHECKED) || ix0 + j < IW) ? SLOAD(j, s) : 0.0f; \
    _Pragma("unroll") for (int v = 0; v < NV; ++v) {                                              \
      const vec_t w0 = VLOAD(v, w), w1 = VLOAD(NV + v, w), w2 = VLOAD(2 * NV + v, w);             \
      _Pragma("unroll") for (int t = 0; t < TX; ++t) {                                            \
        const vec_t x0 = (vec_t)(row[t]);                                                         \
        acc[v][2 * t] = fma(w1, x0, acc[v][2 * t]);                                               \
        acc[v][2 * t + 1] = fma(w2, x0, acc[v][2 * t + 1]);                                       \
        acc[v][2 * t + 1] = fma(w0, (vec_t)(row[t + 1]), acc[v][2 * t + 1]);                      \
      }                                                                                           \
    }                                                                                             \
    w += 3 * GCO;                                                                                 \
  }

__kernel void deconv3d(__global const storage_t* restrict in, int in_off,
                       __global const float* restrict wt, __global const float* restrict bias,
                       __global const out_storage_t* res, int res_off,
                       __global out_storage_t* out, int out_off,
                       int cin, int cout, int ID, int IH, int IW, int relu, int residual, int stream) {
  const int OD = 2 * ID, OH = 2 * IH, OW = 2 * IW;
  const int ix0 = (int)get_global_id(0) * TX;
  const int oy = (int)get_global_id(1);
  const int g2 = (int)get_global_id(2);
  const int ncog = (cout + GCO - 1) / GCO;
  const int oz = g2 / ncog;
  const int cog = g2 - oz * ncog;
  if (ix0 >= IW || oy >= OH || oz >= OD) return;

  vec_t acc[NV][2 * TX];
#pragma unroll
  for (int v = 0; v < NV; ++v) {
    const vec_t b = VLOAD(cog * NV + v, bias);
#pragma unroll
    for (int t = 0; t < 2 * TX; ++t) acc[v][t] = b;
  }

  // The output tile: channels cog * GCO ... + nco - 1, voxels obase ... + nt - 1 of each (ovol apart).
  const int ovol = OD * OH * OW;
  const int obase = (cog * GCO) * ovol + (oz * OH + oy) * OW + 2 * ix0;
  const int nco = min(GCO, cout - cog * GCO);
  const int nt = min(2 * TX, OW - 2 * ix0);
  // The residual lines the epilogue adds, prefetched now: one per output channel, each channel its own
  // stream, which the hardware prefetchers miss (perf: 17% of the kernel's samples on those loads).
  if (RESIDUAL)
    for (int l = 0; l < nco; ++l) prefetch_bytes(res + res_off + obase + l * ovol, nt * (int)sizeof(out_storage_t));

  // Taps per axis: parity 0 -> (k = 1, i = m); parity 1 -> (k = 0, i = m + 1), (k = 2, i = m).
  const int pz = oz & 1, mz = oz >> 1;
  const int py = oy & 1, my = oy >> 1;
  const int vol = ID * IH * IW;
  // TX + 1 inputs ix0 ... ix0 + TX (odd x also reads ix + 1).
  const bool interior = ix0 + TX + 1 <= IW;

  for (int a = 0; a <= pz; ++a) {
    const int kz = pz ? 2 * a : 1;
    const int iz = pz ? mz + 1 - a : mz;
    if (iz >= ID) continue;
    for (int c = 0; c <= py; ++c) {
      const int ky = py ? 2 * c : 1;
      const int iy = py ? my + 1 - c : my;
      if (iy >= IH) continue;
      __global const storage_t* src = in + in_off + (iz * IH + iy) * IW + ix0;
      __global const float* w = wt + (cog * 9 + kz * 3 + ky) * cin * (3 * GCO);
      if (interior) {
        ROW_LOOP(0)
      } else {
        ROW_LOOP(1)
      }
    }
  }

  // Epilogue: lane l of vector u is output channel co = cog * GCO + u * TCO + l, x = 2 * ix0 + t.
  // The tile goes through private memory so that each channel's voxels are stored consecutively:
  // storing lane by lane (channels interleaved) measured 1.7x slower here.
  float tile[2 * TX][GCO];
#pragma unroll
  for (int t = 0; t < 2 * TX; ++t)
#pragma unroll
    for (int u = 0; u < NV; ++u) VSTORE(acc[u][t], u, tile[t]);
  if (nt == 2 * TX) {
#if TX == 8
    for (int l = 0; l < nco; ++l) STORE_CHANNEL_VN(16)
#elif TX == 4
    for (int l = 0; l < nco; ++l) STORE_CHANNEL_VN(8)
#elif TX == 2
    for (int l = 0; l < nco; ++l) STORE_CHANNEL_VN(4)
#elif TX == 1
    for (int l = 0; l < nco; ++l) STORE_CHANNEL_VN(2)
#else
    for (int l = 0; l < nco; ++l) STORE_CHANNEL(2 * TX)
#endif
  } else {
    for (int l = 0; l < nco; ++l) STORE_CHANNEL(nt)
  }
}
