// The input and output transforms of Winograd F(4x4, 3x3) (conv2d_winograd.cl) with one work-item per tile
// and channel, consecutive work-items along the tiles of a row: the GPU form of ops::Conv2dWinograd
// (OpType::Conv2dWinogradPixels). conv2d_winograd.cl's transforms hold 16 tiles in float16 vectors per
// work-item and group the work-items along channels, which a CPU vectorises and a GPU reads uncoalesced
// (the work-items of a group H x W floats apart); here the work-items of a group read neighbouring
// 6 x 6 windows of the same rows and write consecutive tiles of each V (M) row. The GEMM between them is
// conv2d_winograd.cl's wino_gemm, on the same workspace layout:
//   V[p][ci][t], M[p][co][t]; t = ty * TWP + tx, rows of RS floats, planes VPS (MPS) floats apart.
// Tile tx of tile row ty covers the same pixels as lane tx % 16 of group tx / 16 there: 4x4 output pixels
// dil apart, tile row ty from output row y0 + (ty / dil) * 4 * dil + ty % dil, and within a group of 16
// tiles (64 pixels) tile l = 4j + m from column 16j + (m / dil) * 4 * dil + m % dil.
// Storage: float only (the feature net's 2D convs).
#include "common.cl"

#include "storage.cl"

// The first output column of tile tx.
static inline int tile_col(int tx, int dil) {
  const int l = tx % 16, m = l % 4;
  return (tx / 16) * 64 + 16 * (l / 4) + (m / dil) * 4 * dil + m % dil;
}
static inline int tile_row(int ty, int dil) { return (ty / dil) * 4 * dil + ty % dil; }

// Global (TWP rounded up to the group, TH, cin): V of tile (tx, ty), input channel ci. Rows from y0 - pad
// (a chunk of tile rows); zero outside the input.
__kernel void wino_input_px(__global const storage_t* restrict in, int in_off, __global float* restrict V, int v_off,
                            int cin, int H, int W, int pad, int dil, int TH, int TWP, int RS, int VPS, int CS,
                            int y0) {
  const int tx = get_global_id(0), ty = get_global_id(1), ci = get_global_id(2);
  if (tx >= TWP || ty >= TH || ci >= cin) return;
  const int yb = y0 + tile_row(ty, dil) - pad, xb = tile_col(tx, dil) - pad;
  const __global storage_t* src = in + in_off + ci * CS;
  float d[6][6];
  for (int r = 0; r < 6; ++r) {
    const int y = yb + r * dil;
    for (int c = 0; c < 6; ++c) {
      const int x = xb + c * dil;
      d[r][c] = (y >= 0 && y < H && x >= 0 && x < W) ? SLOAD(y * W + x, src) : 0.0f;
    }
  }
  // t = B^T d (columns), then u = t B (rows); B^T rows: (4, 0, -5, 0, 1, 0), (0, -4, -4, 1, 1, 0),
  // (0, 4, -4, -1, 1, 0), (0, -2, -1, 2, 1, 0), (0, 2, -1, -2, 1, 0), (0, 4, 0, -5, 0, 1).
  float t[6][6];
  for (int c = 0; c < 6; ++c) {
    const float d0 = d[0][c], d1 = d[1][c], d2 = d[2][c], d3 = d[3][c], d4 = d[4][c], d5 = d[5][c];
    t[0][c] = fma(4.0f, d0, fma(-5.0f, d2, d4));
    t[1][c] = (d3 + d4) - 4.0f * (d1 + d2);
    t[2][c] = (d4 - d3) + 4.0f * (d1 - d2);
    t[3][c] = fma(2.0f, d3 - d1, d4 - d2);
    t[4][c] = fma(-2.0f, d3 - d1, d4 - d2);
    t[5][c] = fma(4.0f, d1, fma(-5.0f, d3, d5));
  }
  __global float* vp = V + v_off + ci * RS + ty * TWP + tx;
  for (int k = 0; k < 6; ++k) {
    const float e0 = t[k][0], e1 = t[k][1], e2 = t[k][2], e3 = t[k][3], e4 = t[k][4], e5 = t[k][5];
    vp[(k * 6 + 0) * VPS] = fma(4.0f, e0, fma(-5.0f, e2, e4));
    vp[(k * 6 + 1) * VPS] = (e3 + e4) - 4.0f * (e1 + e2);
    vp[(k * 6 + 2) * VPS] = (e4 - e3) + 4.0f * (e1 - e2);
    vp[(k * 6 + 3) * VPS] = fma(2.0f, e3 - e1, e4 - e2);
    vp[(k * 6 + 4) * VPS] = fma(-2.0f, e3 - e1, e4 - e2);
    vp[(k * 6 + 5) * VPS] = fma(4.0f, e1, fma(-5.0f, e3, e5));
  }
}

// Global (TWP rounded up to the group, TH, cout): out tile (tx, ty) of output channel co = A^T M A + bias
// [+ residual], ReLU. The residual may be the output itself: each element is read by the work-item that
// then writes it. Rows from y0 (out and res point at row y0 of a chunk, CSO the whole map's channel stride).
__kernel void wino_output_px(__global const float* restrict M, int m_off, __global const float* restrict bias,
                             __global storage_t* out, int out_off, __global const storage_t* res, int res_off,
                             int has_res, int cout, int Ho, int Wo, int dil, int TH, int TWP, int RS, int MPS,
                             int relu, int CSO) {
  const int tx = get_global_id(0), ty = get_global_id(1), co = get_global_id(2);
  if (tx >= TWP || ty >= TH || co >= cout) return;
  const __global float* mp = M + m_off + co * RS + ty * TWP + tx;
  // z = A^T m (columns), A^T rows: (1, 1, 1, 1, 1, 0), (0, 1, -1, 2, -2, 0), (0, 1, 1, 4, 4, 0),
  // (0, 1, -1, 8, -8, 1); then y = z A (rows).
  float z[4][6];
  for (int b = 0; b < 6; ++b) {
    const float m0 = mp[(0 * 6 + b) * MPS], m1 = mp[(1 * 6 + b) * MPS], m2 = mp[(2 * 6 + b) * MPS];
    const float m3 = mp[(3 * 6 + b) * MPS], m4 = mp[(4 * 6 + b) * MPS], m5 = mp[(5 * 6 + b) * MPS];
    const float s12 = m1 + m2, d12 = m1 - m2, s34 = m3 + m4, d34 = m3 - m4;
    z[0][b] = m0 + s12 + s34;
    z[1][b] = fma(2.0f, d34, d12);
    z[2][b] = fma(4.0f, s34, s12);
    z[3][b] = fma(8.0f, d34, d12) + m5;
  }
  const float bv = bias[co];
  const int yb = tile_row(ty, dil), xb = tile_col(tx, dil);
  for (int i = 0; i < 4; ++i) {
    const int y = yb + i * dil;
    if (y >= Ho) break;
    const float s12 = z[i][1] + z[i][2], d12 = z[i][1] - z[i][2], s34 = z[i][3] + z[i][4], d34 = z[i][3] - z[i][4];
    const float v[4] = {z[i][0] + s12 + s34, fma(2.0f, d34, d12), fma(4.0f, s34, s12), fma(8.0f, d34, d12) + z[i][5]};
    for (int j = 0; j < 4; ++j) {
      const int x = xb + j * dil;
      if (x >= Wo) break;
      const int o = co * CSO + y * Wo + x;
      float r = v[j] + bv;
      if (has_res) r += SLOAD(res_off + o, res);
      if (relu) r = r < 0.0f ? 0.0f : r;
      SSTORE(r, out_off + o, out);
    }
  }
}
