// Winograd F(4x4, 3x3) convolution for 3x3, stride-1 2D convs (NCHW, N = 1), PyTorch semantics (zero
// padding, cross-correlation):  out = act(conv(in) + bias [+ residual]), ReLU after the residual add.
// Lavin & Gray 2016: Y = A^T [ (G g G^T) (.) (B^T d B) ] A, with the points 0, +-1, +-2, inf.
//
// Three kernels over a workspace the host (and the memory planner) provides (ops::Conv2dWinograd):
//   wino_input : V[p][ci][t] = (B^T d B)[p] of the 6x6 input tile of tile t           (p = 0..35)
//   wino_gemm  : M[p][co][t] = sum_ci U[p][co][ci] V[p][ci][t]   (U = G g G^T, transformed on the host)
//   wino_output: out tile (4x4) = A^T M A + bias [+ residual], ReLU; written into NCHW
//
// The dilation dil (1 or 2, a kernel argument, so one build serves both) is handled by the dilated tile
// lattice: a tile holds 4x4 output pixels dil apart and reads a 6x6 input tile dil apart, so dil x dil
// interleaved tiles cover a block of 4*dil x 4*dil pixels. Tile row ty starts at output row
// (ty / dil) * 4 * dil + ty % dil; columns the same way.
//
// Vectorisation (PoCL's CPU device turns explicit vectors into AVX-512; it does not vectorise across
// work-items reliably): every vector holds 16 consecutive tiles of one tile row, so one "group" of 16
// tiles covers 64 consecutive pixels of a row (for dilation 1 and 2 alike). Gathering a tile coordinate
// out of 64 contiguous pixels is a stride-4 deinterleave (dilation 1) or a pairwise one (2): permutes
// with a mask chosen by the dilation (TAP, IL). The tile dimension is padded per tile row to TWP = 16 * TWG.
// With -DWIN_LANES=8 (CPUs with 8-float registers) wino_input takes each group as two halves of 8 tiles in
// float8 vectors (input_tile8); on AVX-512 the 16-lane form is input_tile16 (5 pixel vectors): the same V,
// bit for bit.
//
// Workspace layout (floats): V = [36][cin][RS], M = [36][COUTP][RS], rows of TP = TH * TWP tiles (a
// multiple of 16) padded to RS floats; the p planes are VPS (MPS) floats apart. The host pads RS, VPS and
// MPS to an odd number of 64-byte lines: with power-of-two strides the 36 planes a work-item touches (and
// the rows of a GEMM block) would all map to the same few L1 sets and evict each other.
// ops::Conv3dWinograd runs wino3d_fused (at the end of this file): the same input and output transforms
// on depth slices of a C x D x H x W tensor (channel strides CS, CSO of D * H * W; the 2D op passes H * W)
// around its GEMM, in one kernel. A transform with H = 0 has every row outside the input and writes the
// transform of a zero slice (the 3D op's depth border).
// The input, output and residual are storage.cl tensors (half with -DSTORAGE_HALF=1; the output and
// residual otherwise with -DOUT_FLOAT=1 or -DOUT_HALF=1, wino3d_fused only); the workspace (V, M) and the
// weights stay float either way.
// Build options (-D): WCO (output channels per GEMM work-item), WNT (16-tile vectors per
// GEMM work-item), WIN_LANES (8 or 16: the input transform's vectors). All index arithmetic is int; the
// host checks every buffer fits in int range.
#include "common.cl"

#include "storage.cl"

#ifndef WCO
#define WCO 8
#endif
#ifndef WNT
#define WNT 2
#endif

// B^T applied to d0..d5 (one column or one row of a 6x6 tile), on vectors of type T.
#define BT6(d0, d1, d2, d3, d4, d5, t0, t1, t2, t3, t4, t5) BT6T(float16, d0, d1, d2, d3, d4, d5, t0, t1, t2, t3, t4, t5)
#define BT6T(T, d0, d1, d2, d3, d4, d5, t0, t1, t2, t3, t4, t5) \
  {                                                         \
    const T a_ = d4 - d2, b_ = d3 - d1;                     \
    t0 = fma(4.0f, d0, fma(-5.0f, d2, d4));                 \
    t1 = (d3 + d4) - 4.0f * (d1 + d2);                      \
    t2 = (d4 - d3) + 4.0f * (d1 - d2);                      \
    t3 = fma(2.0f, b_, a_);                                 \
    t4 = fma(-2.0f, b_, a_);                                \
    t5 = fma(4.0f, d1, fma(-5.0f, d3, d5));                 \
  }

// A^T applied to m0..m5: four outputs.
#define AT6(m0, m1, m2, m3, m4, m5, y0, y1, y2, y3) \
  {                                                 \
    const float16 s12 = m1 + m2, d12 = m1 - m2;     \
    const float16 s34 = m3 + m4, d34 = m3 - m4;     \
    y0 = m0 + s12 + s34;                            \
    y1 = fma(2.0f, d34, d12);                       \
    y2 = fma(4.0f, s34, s12);                       \
    y3 = fma(8.0f, d34, d12) + m5;                  \
  }

// 16 consecutive pixels starting at in[idx] (x coordinate x0 for the first), zero outside [0, W). The
// lanes outside the row are masked; the load itself stays inside the input tensor [lo, hi) (it may read a
// neighbouring row there), and only where even that is impossible (first/last row of the tensor) it goes
// lane by lane, in a function of its own so that the rare path does not bloat the inlined common one.
static __attribute__((noinline)) void load_lanes(const __global storage_t* in, int idx, int x0, int W, int n, float* t) {
  for (int i = 0; i < n; ++i) t[i] = (x0 + i >= 0 && x0 + i < W) ? SLOAD(idx + i, in) : 0.0f;
}
#if !defined(__AVX512F__)  // input_tile's; AVX-512 takes input_tile16
static inline __attribute__((always_inline)) float16 load_px(const __global storage_t* in, int idx, int x0, int W, int lo,
                                                      int hi) {
  if (idx < lo || idx + 16 > hi) {
    float t[16];
    load_lanes(in, idx, x0, W, 16, t);
    return vload16(0, t);
  }
  return sload16_masked(in + idx, x0, W);
}
#endif

// load8, load16: N pixels from in[idx], unmasked (the 5-vector forms mask after their column transform);
// lane by lane (zero outside [0, W)) where the load would leave the tensor.
#define DEFINE_LOAD(N)                                                                                   \
  static inline __attribute__((always_inline)) float##N load##N(const __global storage_t* in, int idx, int x0, \
                                                                int W, int lo, int hi) {                 \
    if (idx < lo || idx + N > hi) {                                                                      \
      float t[N];                                                                                        \
      load_lanes(in, idx, x0, W, N, t);                                                                  \
      return vload##N(0, t);                                                                             \
    }                                                                                                    \
    return SLOADN(N, 0, in + idx);                                                                       \
  }
DEFINE_LOAD(8)
DEFINE_LOAD(16)

// Tap c (0..3) of 16 tiles from the pixel vectors S0..S3 (64 consecutive pixels): tile l = 4j + m starts
// at pixel 16j + f(m), f(m) = (m / dil) * 4 * dil + m % dil (the dilated lattice within 16 pixels), so lane
// l is S_j[f(m) + c * dil]: a stride-4 deinterleave for dilation 1, a pairwise one for 2. On AVX-512 two
// two-source permutes with a register mask (vpermi2ps) do it for either dilation: mask lanes 0..3 pick
// S0 (S2), lanes 4..7 S1 (S3), and the low halves are joined. Elsewhere both constant swizzles are formed
// and the dilation selects one.
#if defined(__AVX512F__)
// lane i: lane mask[i] of the 32 lanes of (a, b)
static inline float16 perm2(float16 a, int16 mask, float16 b) { return __builtin_ia32_vpermi2varps512(a, mask, b); }
#define TAP(S0, S1, S2, S3, c) \
  (float16)(perm2(S0, tap_mask + (c) * dil, S1).lo, perm2(S2, tap_mask + (c) * dil, S3).lo)
#else
#define DEI(S0, S1, S2, S3, sw) (float16)(S0.sw, S1.sw, S2.sw, S3.sw)
#define TAP_D1_0 s048c
#define TAP_D1_1 s159d
#define TAP_D1_2 s26ae
#define TAP_D1_3 s37bf
#define TAP_D2_0 s0189
#define TAP_D2_1 s23ab
#define TAP_D2_2 s45cd
#define TAP_D2_3 s67ef
#define TAP(S0, S1, S2, S3, c) \
  (dil == 1 ? DEI(S0, S1, S2, S3, TAP_D1_##c) : DEI(S0, S1, S2, S3, TAP_D2_##c))
#endif

// The six input rows yb, yb + dil, ... of a tile (row starts from ch, the channel's first element), and
// which of them lie inside the input.
static inline __attribute__((always_inline)) void tile_rows(int ch, int yb, int dil, int H, int W, int rows[6],
                                                            bool inside[6]) {
#pragma unroll
  for (int r = 0; r < 6; ++r) {
    const int y = yb + r * dil;
    inside[r] = y >= 0 && y < H;
    rows[r] = ch + y * W;
  }
}

// The first output row of tile row ty on the dilated lattice (see the top of this file).
static inline int lattice_row(int ty, int dil) { return (ty / dil) * 4 * dil + ty % dil; }

// The 16-tile vector after (g, ty) in a transform's work-item order: the next g, else the next tile row's
// first (the next work-group's, for the transforms' groups along channels).
static inline int2 next_vector(int g, int ty, int TWG) { return g + 1 < TWG ? (int2)(g + 1, ty) : (int2)(0, ty + 1); }

// prefetch_bytes for the six input rows (tile_rows, as the transforms take them) of the 16-tile vector
// (g, ty) of channel ci, tile rows from input row y0 - pad: pixels 64 g - pad ... 64 g - pad + 63 + 4 dil
// of each, the span its 16 tiles' 6 x 6 windows cover.
static inline void prefetch_tile_rows(__global const storage_t* in, int off, int H, int W, int pad, int dil, int g,
                                      int ty, int y0, int ci, int CS) {
  int rows[6];
  bool inside[6];
  tile_rows(off + ci * CS, y0 + lattice_row(ty, dil) - pad, dil, H, W, rows, inside);
  const int x0 = max(0, g * 64 - pad), n = min(W, g * 64 - pad + 64 + 4 * dil) - x0;
  for (int r = 0; r < 6; ++r)
    if (inside[r] && n > 0) prefetch_bytes(in + rows[r] + x0, n * (int)sizeof(storage_t));
}

// Positions 6k .. 6k + 5 of V (vectors of type T at vp, positions PS floats apart): aligned vector stores
// (the host keeps the workspace 64-byte aligned; vstore16 is split into three narrower stores by PoCL's LLVM).
#define STORE6(T, vp, k, PS, u0, u1, u2, u3, u4, u5)                        \
  {                                                                         \
    __global T* vq_ = (__global T*)(vp) + (k) * 6 * ((PS) / vec_step(T));  \
    const int st_ = (PS) / vec_step(T);                                     \
    vq_[0] = u0;                                                            \
    vq_[st_] = u1;                                                          \
    vq_[2 * st_] = u2;                                                      \
    vq_[3 * st_] = u3;                                                      \
    vq_[4 * st_] = u4;                                                      \
    vq_[5 * st_] = u5;                                                      \
  }

// The transform of tile group g of tile row ty, input channel ci, stored at vp: position p's 16 tiles at
// vp + p * VPS (VPS a multiple of 16, vp 64-byte aligned). Tile row 0 starts at input row y0 - pad (a chunk
// of tile rows: ops::Conv2dWinograd bounds its workspace that way).
// No restrict here: inlined, it becomes llvm.experimental.noalias.scope.decl, which Oclgrind cannot run.
// Not on AVX-512, where input_tile16 is the 16-lane form.
#if !defined(__AVX512F__)
static inline __attribute__((always_inline)) void input_tile(__global const storage_t* in, int in_off, __global float* vp,
                                                      int cin, int H, int W, int pad,
                                                      int dil, int g, int ty, int y0, int ci, int VPS, int CS) {
  const int lo = in_off, hi = in_off + (cin - 1) * CS + H * W;
  const int yb = y0 + lattice_row(ty, dil) - pad;
  const int xb = g * 64 - pad;

  // Column transform first, on whole pixel vectors, one slot s (16 pixels of the 6 rows) at a time:
  // t[k][s] = sum_r B^T[k][r] d[r][s]. Rows outside the input are zero (a uniform test per row). Every load
  // masks the lanes outside the row, also in the groups away from the left and right borders (none at
  // 256x512, where both groups of a 128-pixel row touch one): a second, unmasked copy of this code for them
  // ran this kernel 10-30% faster on wide rows but took PoCL ~1.8 instead of ~0.6 s CPU to compile.
  int rows[6];
  bool inside[6];
  tile_rows(in_off + ci * CS, yb, dil, H, W, rows, inside);
  float16 t[6][8];
#pragma unroll
  for (int s = 0; s < 8; ++s) {
    const int x = xb + (s >= 4 ? 4 * dil : 0) + (s & 3) * 16;
    float16 d[6];
#pragma unroll
    for (int r = 0; r < 6; ++r) d[r] = inside[r] ? load_px(in, rows[r] + x, x, W, lo, hi) : (float16)(0.0f);
    BT6(d[0], d[1], d[2], d[3], d[4], d[5], t[0][s], t[1][s], t[2][s], t[3][s], t[4][s], t[5][s]);
  }

  // Row transform on the deinterleaved tile columns, then store position k * 6 + j.
#pragma unroll
  for (int k = 0; k < 6; ++k) {
    const float16 c0 = TAP(t[k][0], t[k][1], t[k][2], t[k][3], 0);
    const float16 c1 = TAP(t[k][0], t[k][1], t[k][2], t[k][3], 1);
    const float16 c2 = TAP(t[k][0], t[k][1], t[k][2], t[k][3], 2);
    const float16 c3 = TAP(t[k][0], t[k][1], t[k][2], t[k][3], 3);
    const float16 c4 = TAP(t[k][4], t[k][5], t[k][6], t[k][7], 0);
    const float16 c5 = TAP(t[k][4], t[k][5], t[k][6], t[k][7], 1);
    float16 u0, u1, u2, u3, u4, u5;
    BT6(c0, c1, c2, c3, c4, c5, u0, u1, u2, u3, u4, u5);
    STORE6(float16, vp, k, VPS, u0, u1, u2, u3, u4, u5);
  }
}
#endif

#if defined(__AVX512F__) && WIN_LANES == 16
// input_tile on AVX-512 (32 zmm registers), where its 6 x 8 float16 column transforms (48) went through
// the stack: the column transform on 5 pixel vectors only (80 pixels hold the 16 tiles' windows for either
// dilation; 30 registers), the border lanes masked after it as in input_tile8. Tile columns 4 and 5 are
// columns 0 and 1 of the tile dil further on (tile l's pixel 4 * dil is tile l + dil's first, for either
// lattice), so each is column 0 or 1 moved down by dil lanes with the last dil lanes from the fifth vector:
// one two-source permute. Three fewer slots of loads and column transforms per group; the same V to the
// last bit (the arithmetic per element is input_tile's).
static inline __attribute__((always_inline)) void input_tile16(__global const storage_t* in, int in_off,
                                                               __global float* vp, int cin, int H, int W, int pad,
                                                               int dil, int g, int ty, int y0, int ci, int VPS,
                                                               int CS) {
  const int lo = in_off, hi = in_off + (cin - 1) * CS + H * W;
  const int yb = y0 + lattice_row(ty, dil) - pad;
  const int xb = g * 64 - pad;
  int rows[6];
  bool inside[6];
  tile_rows(in_off + ci * CS, yb, dil, H, W, rows, inside);
  const bool all_rows = inside[0] && inside[5];
  const int16 lane = (int16)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  float16 tt[6][5];
#pragma unroll
  for (int s = 0; s < 5; ++s) {
    const int x = xb + s * 16;
    const bool plain = all_rows && x >= 0 && x + 16 <= W;
    float16 d[6];
#pragma unroll
    for (int r = 0; r < 6; ++r)
      d[r] = plain ? SLOADN(16, 0, in + rows[r] + x) : inside[r] ? load16(in, rows[r] + x, x, W, lo, hi) : (float16)(0.0f);
    BT6(d[0], d[1], d[2], d[3], d[4], d[5], tt[0][s], tt[1][s], tt[2][s], tt[3][s], tt[4][s], tt[5][s]);
    if (!plain) {
      const int16 xs = (int16)(x) + lane;
      const int16 keep = (xs >= 0) & (xs < W);
#pragma unroll
      for (int k = 0; k < 6; ++k) tt[k][s] = select((float16)(0.0f), tt[k][s], keep);
    }
  }
  const int16 tap_mask = dil == 1 ? (int16)(0, 4, 8, 12, 16, 20, 24, 28, 0, 4, 8, 12, 16, 20, 24, 28)
                                  : (int16)(0, 1, 8, 9, 16, 17, 24, 25, 0, 1, 8, 9, 16, 17, 24, 25);
  // Lane i: lane i + dil of the column, the last dil lanes from the fifth vector (its pixels 64.. for
  // column 4, 64 + dil.. for column 5).
  const int16 next4 = lane + dil, next5 = next4 + select((int16)(0), (int16)(dil), lane >= 16 - dil);
#pragma unroll
  for (int k = 0; k < 6; ++k) {
    const float16* t = tt[k];
    const float16 c0 = TAP(t[0], t[1], t[2], t[3], 0);
    const float16 c1 = TAP(t[0], t[1], t[2], t[3], 1);
    const float16 c2 = TAP(t[0], t[1], t[2], t[3], 2);
    const float16 c3 = TAP(t[0], t[1], t[2], t[3], 3);
    const float16 c4 = perm2(c0, next4, t[4]);
    const float16 c5 = perm2(c1, next5, t[4]);
    float16 u0, u1, u2, u3, u4, u5;
    BT6(c0, c1, c2, c3, c4, c5, u0, u1, u2, u3, u4, u5);
    STORE6(float16, vp, k, VPS, u0, u1, u2, u3, u4, u5);
  }
}
#endif

#if WIN_LANES == 8
// The same transform for 8 tiles (half h of group g: its tiles 8h..8h+7, pixels 32h.. of the group) in
// float8 vectors, for CPUs whose registers hold 8 floats (AVX2: 16 of them), where input_tile's 6 x 8
// float16 column transforms (96 registers) went through the stack on every use (perf: ~60% of its samples
// on spill loads and stores). Here 5 pixel vectors (40 pixels: the 8 tiles' 6 x 6 windows for either
// dilation) take the column transform (30 float8), then each row k is deinterleaved into the 6 tile
// columns and row-transformed into positions 6k..6k+5. A slot inside the row with all six rows inside the
// input loads plain vectors; the others take the checked loads and have their lanes outside [0, W) zeroed
// after the column transform (which does not mix lanes, so this equals zeroing the pixels; a load inside
// the tensor may read a neighbouring row's pixels, which the mask drops). The arithmetic per element is
// input_tile's: the same V to the last bit.
static inline __attribute__((always_inline)) void input_tile8(__global const storage_t* in, int in_off, __global float* vp,
                                                              int cin, int H, int W, int pad, int dil, int g, int h,
                                                              int ty, int y0, int ci, int VPS, int CS) {
  const int lo = in_off, hi = in_off + (cin - 1) * CS + H * W;
  const int yb = y0 + lattice_row(ty, dil) - pad;
  const int xb = g * 64 + h * 32 - pad;
  int rows[6];
  bool inside[6];
  tile_rows(in_off + ci * CS, yb, dil, H, W, rows, inside);
  const bool all_rows = inside[0] && inside[5];  // rows yb .. yb + 5 * dil
  const int8 lane = (int8)(0, 1, 2, 3, 4, 5, 6, 7);
  float8 tt[6][5];
#pragma unroll
  for (int s = 0; s < 5; ++s) {
    const int x = xb + s * 8;
    // Plain vector loads where all six rows are inside the input and the slot inside the row.
    const bool plain = all_rows && x >= 0 && x + 8 <= W;
    float8 d[6];
#pragma unroll
    for (int r = 0; r < 6; ++r)
      d[r] = plain ? SLOADN(8, 0, in + rows[r] + x) : inside[r] ? load8(in, rows[r] + x, x, W, lo, hi) : (float8)(0.0f);
    BT6T(float8, d[0], d[1], d[2], d[3], d[4], d[5], tt[0][s], tt[1][s], tt[2][s], tt[3][s], tt[4][s], tt[5][s]);
    if (!plain) {
      const int8 xs = (int8)(x) + lane;
      const int8 keep = (xs >= 0) & (xs < W);
#pragma unroll
      for (int k = 0; k < 6; ++k) tt[k][s] = select((float8)(0.0f), tt[k][s], keep);
    }
  }
#pragma unroll
  for (int k = 0; k < 6; ++k) {
    const float8* t = tt[k];
    // Tile column c of the 8 tiles: lane 4j + m is pixel 16j + f(m) + c * dil (f as in TAP).
    float8 c0, c1, c2, c3, c4, c5;
    if (dil == 1) {
      c0 = (float8)(t[0].s04, t[1].s04, t[2].s04, t[3].s04);
      c1 = (float8)(t[0].s15, t[1].s15, t[2].s15, t[3].s15);
      c2 = (float8)(t[0].s26, t[1].s26, t[2].s26, t[3].s26);
      c3 = (float8)(t[0].s37, t[1].s37, t[2].s37, t[3].s37);
      c4 = (float8)(t[0].s4, t[1].s04, t[2].s04, t[3].s04, t[4].s0);
      c5 = (float8)(t[0].s5, t[1].s15, t[2].s15, t[3].s15, t[4].s1);
    } else {
      c0 = (float8)(t[0].s01, t[1].s01, t[2].s01, t[3].s01);
      c1 = (float8)(t[0].s23, t[1].s23, t[2].s23, t[3].s23);
      c2 = (float8)(t[0].s45, t[1].s45, t[2].s45, t[3].s45);
      c3 = (float8)(t[0].s67, t[1].s67, t[2].s67, t[3].s67);
      c4 = (float8)(t[1].s01, t[2].s01, t[3].s01, t[4].s01);
      c5 = (float8)(t[1].s23, t[2].s23, t[3].s23, t[4].s23);
    }
    float8 u0, u1, u2, u3, u4, u5;
    BT6T(float8, c0, c1, c2, c3, c4, c5, u0, u1, u2, u3, u4, u5);
    STORE6(float8, vp, k, VPS, u0, u1, u2, u3, u4, u5);
  }
}
#endif

// The transform of 16-tile vector (g, ty), input channel ci, into vp (positions PS floats apart), in the
// form for this device's vectors: what wino_input and wino3d_fused run per work-item step.
static inline __attribute__((always_inline)) void transform_vector(__global const storage_t* in, int in_off,
                                                                   __global float* vp, int cin, int H, int W, int pad,
                                                                   int dil, int g, int ty, int y0, int ci, int PS,
                                                                   int CS) {
#if WIN_LANES == 8
  // Both halves in one work-item, so that its 64-byte lines of V are written by one core.
#pragma nounroll
  for (int h = 0; h < 2; ++h) input_tile8(in, in_off, vp + h * 8, cin, H, W, pad, dil, g, h, ty, y0, ci, PS, CS);
#elif defined(__AVX512F__)
  input_tile16(in, in_off, vp, cin, H, W, pad, dil, g, ty, y0, ci, PS, CS);
#else
  input_tile(in, in_off, vp, cin, H, W, pad, dil, g, ty, y0, ci, PS, CS);
#endif
}

// Global (TWG, TH, cin) rounded up to the work-group size; each work-item: 16 tiles x 1 input channel of
// 16-tile vector vi = ty * TWG + g, stored at V + ci * RS + vi * 16 (V = [p][ci][tiles]), positions PS
// floats apart. The TH tile rows start at output row y0 (a multiple of 4 * dil).
__kernel void wino_input(__global const storage_t* restrict in, int in_off, __global float* restrict V, int v_off,
                         int cin, int H, int W, int pad, int dil, int TH, int TWG, int RS, int PS, int CS, int y0) {
  const int g = get_global_id(0), ty = get_global_id(1), ci = get_global_id(2);
  if (g >= TWG || ty >= TH || ci >= cin) return;
  // The next work-group's vector of this channel, prefetched: the group's 32 channels are 32 streams a
  // map apart, which the hardware prefetchers do not follow.
  const int2 next = next_vector(g, ty, TWG);
  if (next.y < TH) prefetch_tile_rows(in, in_off, H, W, pad, dil, next.x, next.y, y0, ci, CS);
  transform_vector(in, in_off, V + v_off + ci * RS + (ty * TWG + g) * 16, cin, H, W, pad, dil, g, ty, y0, ci, PS, CS);
}

// Global (ceil(TP / (16 * WNT)) rounded up, wg_y, 36), local (wg_x, wg_y, 1): a work-group holds every co
// block of its tile blocks and p (each work-item loops over the co blocks wg_y apart), so V is read from
// memory once per group, and one local size serves every cout (PoCL compiles one work-group function per
// local size). Each step: WCO output channels x 16 * WNT tiles of one p. U is [36][co_blocks][cin][WCO]
// (zero past cout): a broadcast scalar per (ci, co) times WNT tile vectors, WCO * WNT accumulators, the
// same register tile as conv2d.cl.
__kernel void wino_gemm(__global const float* restrict V, int v_off, __global const float* restrict U,
                        __global float* restrict M, int m_off, int cin, int co_blocks, int TP, int RS, int VPS,
                        int MPS) {
  V += v_off;
  M += m_off;
  const int tb = get_global_id(0), p = get_global_id(2);
  const int t0 = tb * WNT * 16;
  if (t0 >= TP || p >= 36) return;
  for (int cob = get_global_id(1); cob < co_blocks; cob += get_global_size(1)) {
    const __global float* vp = V + p * VPS + t0;
    const __global float* up = U + (p * co_blocks + cob) * cin * WCO;
    __global float* mp = M + p * MPS + cob * WCO * RS + t0;
    if (t0 + WNT * 16 <= TP) {
      float16 acc[WCO][WNT];
#pragma unroll
      for (int c = 0; c < WCO; ++c)
#pragma unroll
        for (int n = 0; n < WNT; ++n) acc[c][n] = (float16)(0.0f);
      for (int ci = 0; ci < cin; ++ci) {
        // V's row 16 channels on, prefetched: the first co block reads V from L3 (wino_input just wrote
        // it), one row per channel, RS floats apart; 16 rows (~200 cycles of FMAs) cover that latency.
        // The row is WNT whole lines (V, RS and t0 are multiples of 16 floats).
        if (ci + 16 < cin)
#pragma unroll
          for (int n = 0; n < WNT; ++n) prefetch_line(vp + 16 * RS + 16 * n);
        float16 v[WNT];
#pragma unroll
        for (int n = 0; n < WNT; ++n) v[n] = vload16(n, vp);
#pragma unroll
        for (int c = 0; c < WCO; ++c) {
          const float16 u = (float16)(up[c]);
#pragma unroll
          for (int n = 0; n < WNT; ++n) acc[c][n] = fma(u, v[n], acc[c][n]);
        }
        vp += RS;
        up += WCO;
      }
#pragma unroll
      for (int c = 0; c < WCO; ++c)
#pragma unroll
        for (int n = 0; n < WNT; ++n) ((__global float16*)(mp + c * RS))[n] = acc[c][n];
    } else {
      // Last, partial block: one 16-tile vector at a time.
      for (int n = 0; t0 + n * 16 < TP; ++n) {
        float16 acc[WCO];
#pragma unroll
        for (int c = 0; c < WCO; ++c) acc[c] = (float16)(0.0f);
        const __global float* vq = vp + n * 16;
        const __global float* uq = up;
        for (int ci = 0; ci < cin; ++ci) {
          const float16 v = vload16(0, vq);
#pragma unroll
          for (int c = 0; c < WCO; ++c) acc[c] = fma((float16)(uq[c]), v, acc[c]);
          vq += RS;
          uq += WCO;
        }
#pragma unroll
        for (int c = 0; c < WCO; ++c) *(__global float16*)(mp + c * RS + n * 16) = acc[c];
      }
    }
  }
}

// Output pixels 16q..16q+15 of a group's row from its four tile columns Y0..Y3 (lane = tile): pixel i of
// them is column j = (i % (4 * dil)) / dil of tile 4q + (i / (4 * dil)) * dil + i % dil (the inverse of
// TAP's lattice). On AVX-512: two permutes (columns 0/1 from Y0/Y1, 2/3 from Y2/Y3, one mask) and a
// blend; elsewhere both constant interleaves, selected by the dilation.
#if defined(__AVX512F__)
#define IL(Y0, Y1, Y2, Y3, q) select(perm2(Y0, il_mask + 4 * (q), Y1), perm2(Y2, il_mask + 4 * (q), Y3), il_hi)
#else
// dilation 1: pixel 4l + j is tile l, column j
#define IL1(Y0, Y1, Y2, Y3, a, b, c, d)                                                               \
  (float16)(Y0.s##a, Y1.s##a, Y2.s##a, Y3.s##a, Y0.s##b, Y1.s##b, Y2.s##b, Y3.s##b, Y0.s##c, Y1.s##c, \
            Y2.s##c, Y3.s##c, Y0.s##d, Y1.s##d, Y2.s##d, Y3.s##d)
// dilation 2: pixel 8 * (l / 2) + l % 2 + 2j is tile l, column j
#define IL2(Y0, Y1, Y2, Y3, a, b, c, d) \
  (float16)(Y0.s##a##b, Y1.s##a##b, Y2.s##a##b, Y3.s##a##b, Y0.s##c##d, Y1.s##c##d, Y2.s##c##d, Y3.s##c##d)
#define IL_0 0, 1, 2, 3
#define IL_1 4, 5, 6, 7
#define IL_2 8, 9, a, b
#define IL_3 c, d, e, f
#define IL_(F, Y0, Y1, Y2, Y3, lanes) F(Y0, Y1, Y2, Y3, lanes)
#define IL(Y0, Y1, Y2, Y3, q) \
  (dil == 1 ? IL_(IL1, Y0, Y1, Y2, Y3, IL_##q) : IL_(IL2, Y0, Y1, Y2, Y3, IL_##q))
#endif

// Bias, residual, ReLU and the store of 16 pixels of one output row starting at column x (stream: may
// bypass the caches, OSTORE16_STREAM).
static inline __attribute__((always_inline)) void store_px(float16 r, __global out_storage_t* out, int idx, __global const out_storage_t* res, int ridx, int has_res,
                     int relu, int x, int Wo, int stream) {
  if (x + 16 <= Wo) {
    if (has_res) r += OLOADN(16, 0, res + ridx);
    if (relu) r = select(r, (float16)(0.0f), r < (float16)(0.0f));  // keeps NaN, like torch.relu
    OSTORE16_STREAM(stream, r, out + idx);
    return;
  }
  float t[16];
  vstore16(r, 0, t);
  for (int i = 0; i < 16 && x + i < Wo; ++i) {
    float v = t[i];
    if (has_res) v += OLOAD(ridx + i, res);
    if (relu) v = v < 0.0f ? 0.0f : v;
    OSTORE(v, idx + i, out);
  }
}

// Tile (g, ty) of output channel co after the column transform z (z[i][b] = sum_a A^T[i][a] m[a][b]): the
// row transform, bias, residual, ReLU and the store of its up to 4 rows x 64 pixels.
static inline __attribute__((always_inline)) void store_tile(float16 z[4][6], float bv, __global out_storage_t* out, int out_off,
                                                      __global const out_storage_t* res, int res_off, int has_res, int relu,
                                                      int co, int Ho, int Wo, int dil, int ty, int g, int CSO, int stream) {
  const int x0 = g * 64;
  const int yb = lattice_row(ty, dil);
#if defined(__AVX512F__)
  // lane i: tile (i / (4 * dil)) * dil + i % dil of the first four, from Y0/Y2 (even column) or Y1/Y3 (odd)
  const int16 il_mask = dil == 1 ? (int16)(0, 16, 0, 16, 1, 17, 1, 17, 2, 18, 2, 18, 3, 19, 3, 19)
                                 : (int16)(0, 1, 16, 17, 0, 1, 16, 17, 2, 3, 18, 19, 2, 3, 18, 19);
  const int16 il_hi = dil == 1 ? (int16)(0, 0, -1, -1, 0, 0, -1, -1, 0, 0, -1, -1, 0, 0, -1, -1)
                               : (int16)(0, 0, 0, 0, -1, -1, -1, -1, 0, 0, 0, 0, -1, -1, -1, -1);
#endif
#pragma unroll
  for (int i = 0; i < 4; ++i) {
    const int y = yb + i * dil;
    if (y >= Ho) continue;
    float16 y0, y1, y2, y3;
    AT6(z[i][0], z[i][1], z[i][2], z[i][3], z[i][4], z[i][5], y0, y1, y2, y3);
    y0 += bv, y1 += bv, y2 += bv, y3 += bv;
    const int base = co * CSO + y * Wo + x0;
    store_px(IL(y0, y1, y2, y3, 0), out, out_off + base, res, res_off + base, has_res, relu, x0, Wo, stream);
    if (x0 + 16 >= Wo) continue;
    store_px(IL(y0, y1, y2, y3, 1), out, out_off + base + 16, res, res_off + base + 16, has_res, relu,
             x0 + 16, Wo, stream);
    if (x0 + 32 >= Wo) continue;
    store_px(IL(y0, y1, y2, y3, 2), out, out_off + base + 32, res, res_off + base + 32, has_res, relu,
             x0 + 32, Wo, stream);
    if (x0 + 48 >= Wo) continue;
    store_px(IL(y0, y1, y2, y3, 3), out, out_off + base + 48, res, res_off + base + 48, has_res, relu,
             x0 + 48, Wo, stream);
  }
}

// Global (TWG, TH, cout) rounded up; each work-item: 16 tiles x 1 output channel. The residual may be
// the output itself: every element is read by the work-item that then writes it.
__kernel void wino_output(__global const float* restrict M, int m_off, __global const float* restrict bias,
                          __global out_storage_t* out, int out_off, __global const out_storage_t* res, int res_off, int has_res,
                          int cout, int Ho, int Wo, int dil, int TH, int TWG, int RS, int MPS, int relu,
                          int CSO) {
  const int g = get_global_id(0), ty = get_global_id(1), co = get_global_id(2);
  if (g >= TWG || ty >= TH || co >= cout) return;
  const int TWP = TWG * 16;
  const __global float* mp = M + m_off + co * RS + ty * TWP + g * 16;
  const int step = MPS;
  // The next work-group's 36 M lines of this channel (the next 16 tiles: the next g, else the next tile
  // row) and its residual rows, prefetched: the group's 32 channels x 36 positions are that many streams.
  const int2 next = next_vector(g, ty, TWG);
  if (next.y < TH) {
#pragma unroll
    for (int p = 0; p < 36; ++p) prefetch_line(mp + 16 + p * step);  // M's lines are aligned
    if (has_res) {
      const int yb = lattice_row(next.y, dil), x0 = next.x * 64, n = min(Wo, x0 + 64) - x0;
      for (int i = 0; i < 4; ++i)
        if (yb + i * dil < Ho) prefetch_bytes(res + res_off + co * CSO + (yb + i * dil) * Wo + x0, n * (int)sizeof(out_storage_t));
    }
  }

  // Columns first: z[i][b] = sum_a A^T[i][a] m[a][b]; then rows.
  float16 z[4][6];
#pragma unroll
  for (int b = 0; b < 6; ++b) {
    const float16 m0 = vload16(0, mp + (0 * 6 + b) * step), m1 = vload16(0, mp + (1 * 6 + b) * step);
    const float16 m2 = vload16(0, mp + (2 * 6 + b) * step), m3 = vload16(0, mp + (3 * 6 + b) * step);
    const float16 m4 = vload16(0, mp + (4 * 6 + b) * step), m5 = vload16(0, mp + (5 * 6 + b) * step);
    AT6(m0, m1, m2, m3, m4, m5, z[0][b], z[1][b], z[2][b], z[3][b]);
  }
  store_tile(z, bias[co], out, out_off, res, res_off, has_res, relu, co, Ho, Wo, dil, ty, g, CSO, 0);
}

// ops::Conv3dWinograd in one kernel: the input transform, the GEMM and the output transform, so that V
// stays in the cache of the core that made it and M never goes to memory. A work-group is the co blocks
// (local size co_blocks; a work-item: WCO output channels x WNT 16-tile vectors, wino_gemm's register tile)
// of one tile block and one depth range [d0, d0 + chunk); global (co_blocks, tile blocks, depth ranges).
// It keeps its own ring of the three V slots its GEMM reads (output slice z reads input slices z - 1, z,
// z + 1; slice s sits in slot (s + 1) % 3, zero slices outside [0, D)) at V + v_off + (range * blocks +
// block) * 3 * 36 * PS, laid out [slot][p][ci][WNT * 16], positions PS floats apart. Per output slice:
//   1. the work-items transform the new input slice's (channel, vector) pairs of the block between them
//      (at the range's start also the two before it), then a barrier;
//   2. the 36 positions' GEMMs (K = 3 * cin: U is [36][co_blocks][3 * cin][WCO], zero past cout), in step
//      over p with a barrier after each, so that position p's V rows (3 * cin x WNT * 16 floats, 12 KB at
//      cin 32) come from L1 for all but the first work-item; the 36 register tiles wait in a private
//      block (stack, L1);
//   3. each work-item's output transform, bias, residual and ReLU; stream (an output larger than the
//      last-level cache): stores that bypass the caches (OSTORE16_STREAM).
// Measured before this kernel (Zen 5, PoCL): wino_input writing every slice's V to memory for a separate
// GEMM + output kernel took 1.2x this kernel's time at 256x512 and 384x1248; earlier, each work-item
// streaming all 36 positions' V from L2 bound the GEMM at ~60% of the FMA peak, and sharing the 36
// positions' GEMMs of a block through local memory was ~6-9x slower.
__kernel void wino3d_fused(__global const storage_t* restrict in, int in_off, __global float* restrict V, int v_off,
                           __global const float* restrict U, __global const float* restrict bias,
                           __global out_storage_t* out, int out_off, __global const out_storage_t* res, int res_off,
                           int has_res, int cin, int cout, int D, int H, int W, int TH, int TWG, int chunk, int PS,
                           int relu, int stream) {
  const int cob = get_local_id(0), co_blocks = get_local_size(0);
  const int tb = get_global_id(1), blocks = get_global_size(1), range = get_global_id(2);
  const int nvec = TH * TWG, HW = H * W, CS = D * HW, SLOT = 36 * PS;
  const int d0 = range * chunk, d1 = min(D, d0 + chunk);
  if (tb * WNT >= nvec || d0 >= D) return;  // the whole work-group alike
  __global float* ring = V + v_off + (range * blocks + tb) * 3 * SLOT;
  for (int j = d0; j < d1; ++j) {
    // The slices this output slice reads that are not in the ring yet: z = j + 1, and at the range's
    // start z = j - 1 and z = j as well.
    for (int z = j == d0 ? j - 1 : j + 1; z <= j + 1; ++z) {
      const bool inside = z >= 0 && z < D;  // H = 0: the transform of a zero slice
      __global float* slot = ring + ((z + 1) % 3) * SLOT;
      for (int q = cob; q < cin * WNT; q += co_blocks) {
        const int ci = q / WNT, n = q - ci * WNT, vi = tb * WNT + n;
        if (vi >= nvec) continue;  // past the last tile row: padding, never stored
        // This work-item's pair after next, prefetched: each channel's rows are their own stream, 1.5 MB
        // apart at 256x512, and the hardware prefetchers leave them to a memory latency each.
        const int qa = q + 2 * co_blocks, cia = qa / WNT, via = tb * WNT + qa - cia * WNT;
        if (inside && qa < cin * WNT && via < nvec)
          prefetch_tile_rows(in, in_off + z * HW, H, W, 1, 1, via % TWG, via / TWG, 0, cia, CS);
        transform_vector(in, in_off + (inside ? z : 0) * HW, slot + ci * (WNT * 16) + n * 16, cin, inside ? H : 0, W,
                         1, 1, vi % TWG, vi / TWG, 0, ci, PS, CS);
      }
    }
    barrier(CLK_GLOBAL_MEM_FENCE);  // the slot is whole before any work-item's GEMM reads it
    float16 m[36][WCO][WNT];
    for (int p = 0; p < 36; ++p) {
      const __global float* up = U + (p * co_blocks + cob) * 3 * cin * WCO;
      float16 acc[WCO][WNT];
#pragma unroll
      for (int c = 0; c < WCO; ++c)
#pragma unroll
        for (int n = 0; n < WNT; ++n) acc[c][n] = (float16)(0.0f);
      for (int kd = 0; kd < 3; ++kd) {  // depth tap: input slice j - 1 + kd, in slot (j + kd) % 3
        const __global float* vp = ring + ((j + kd) % 3) * SLOT + p * PS;
        for (int ci = 0; ci < cin; ++ci) {
          float16 v[WNT];
#pragma unroll
          for (int n = 0; n < WNT; ++n) v[n] = vload16(n, vp);
#pragma unroll
          for (int c = 0; c < WCO; ++c) {
            const float16 u = (float16)(up[c]);
#pragma unroll
            for (int n = 0; n < WNT; ++n) acc[c][n] = fma(u, v[n], acc[c][n]);
          }
          vp += WNT * 16;
          up += WCO;
        }
      }
#pragma unroll
      for (int c = 0; c < WCO; ++c)
#pragma unroll
        for (int n = 0; n < WNT; ++n) m[p][c][n] = acc[c][n];
      // In step over p, so that position p's V rows come from L1 for all but the first work-item; after the
      // last p, every work-item is done with slot (j % 3), which the next slice's transform overwrites.
      barrier(CLK_GLOBAL_MEM_FENCE);
    }
    const int slice = j * HW;
    for (int c = 0; c < WCO; ++c) {
      const int co = cob * WCO + c;
      if (co >= cout) break;
      for (int n = 0; n < WNT; ++n) {
        const int vi = tb * WNT + n;
        if (vi >= nvec) break;
        float16 z[4][6];
#pragma unroll
        for (int b = 0; b < 6; ++b)
          AT6(m[b][c][n], m[6 + b][c][n], m[12 + b][c][n], m[18 + b][c][n], m[24 + b][c][n], m[30 + b][c][n],
              z[0][b], z[1][b], z[2][b], z[3][b]);
        store_tile(z, bias[co], out, out_off + slice, res, res_off + slice, has_res, relu, co, H, W, 1, vi / TWG,
                   vi % TWG, CS, stream);
      }
    }
  }
}
