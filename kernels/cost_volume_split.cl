// PSMNet's cost-volume conv (3x3x3, pad 1, stride 1, the volume read from the C-channel left and right
// features L and R, see conv3d.cl's COST_VOLUME) by linearity, ops::CostVolumeSplit. The volume is made of
// shifted copies of L and R, so per depth tap kd the conv is two 2D 3x3 convs done once (by ops::Conv2d,
// on the host side), A_kd = conv2d(L, W[:, :C, kd]) and B_kd = conv2d(R, W[:, C:, kd]), read at
// d' = d + kd - 1 (depth taps outside [0, D) skipped):
//   left term  at (d', x): A_kd[x] for x > d'; at x = d' only the taps at x' >= d' count: A_kd[d'] minus
//              the kx = 0 column at x' = d' - 1 (E1); at x = d' - 1 only the kx = 2 column at x' = d' (E0);
//              0 for x < d' - 1.
//   right term at (d', x), u = x - d': B_kd[u] for u >= 0 (R's own left zero padding is exactly the
//              volume's x' >= d'), the kx = 2 column at R's x = 0 for u = -1 (E2[j = 0]), 0 below; at the
//              right border x = W - 1 the kx = 2 tap reads R[W - d'] where the volume is zero (x' = W):
//              minus that column (E2[j = d'], d' >= 1).
// The edge columns E are small maps made by cvs_edges; cvs_combine writes each output once.
//
// Workspace layout (floats, all float whatever the output storage):
//   A, B: [3][cout][H][W] each (channel kd * cout + o), written by ops::Conv2d; B starts at least 16
//         floats into the workspace (cvs_combine reads the 16 before a row and masks them out).
//   E:    [3 kinds][3 kd][cout][H][J], J = min(D, W + 1) columns j (only d' = j < J can need one):
//         kind 0: sum_{ky, c} W[o, c, kd, ky, 2] * L[c, y + ky - 1, j]
//         kind 1: sum_{ky, c} W[o, c, kd, ky, 0] * L[c, y + ky - 1, j - 1]
//         kind 2: sum_{ky, c} W[o, C + c, kd, ky, 2] * R[c, y + ky - 1, j == 0 ? 0 : W - j]
//         (zero where the column or the row is outside the map).
#include "common.cl"

#include "storage.cl"

// cvs_edges: 16 columns j (one float16, the rows' contiguous x) x 4 output channels per work-item, so each
// loaded row segment feeds 4 FMAs. Edge weights ew[kind * 3 + kd][ky][c][opad] (opad = cout rounded up to
// 4, zero-padded on the host). Kinds 0 and 1 read ascending columns, kind 2 descending (x = W - j), j = 0
// of kind 2 the column x = 0: a vector load (reversed for kind 2) where the columns are in the row.
// NDRange: global = (ceil(J / 16), H, 9 * ceil(cout / 4)), gid2 = (kind * 3 + kd) * quads + quad.
#define EDGE_STORE(ACC, L)                                                               \
  if (q * 4 + (L) < cout) {                                                              \
    __global float* dst = e + e_off + ((tap * cout + q * 4 + (L)) * H + y) * J + j0;     \
    if (j0 + 16 <= J) {                                                                  \
      vstore16((ACC), 0, dst);                                                           \
    } else {                                                                             \
      float lanes[16];                                                                   \
      vstore16((ACC), 0, lanes);                                                         \
      for (int i = 0; i < J - j0; ++i) dst[i] = lanes[i];                                \
    }                                                                                    \
  }

__kernel void cvs_edges(__global const float* restrict left, int left_off, __global const float* restrict right,
                        int right_off, __global const float* restrict ew, __global float* e, int e_off, int C,
                        int cout, int H, int W, int J) {
  const int j0 = get_global_id(0) * 16, y = get_global_id(1), z = get_global_id(2);
  const int quads = (cout + 3) / 4;
  if (j0 >= J || y >= H || z >= 9 * quads) return;
  const int q = z % quads, tap = z / quads, kind = tap / 3;
  const int lo = kind == 0 ? j0 : kind == 1 ? j0 - 1 : W - j0 - 15;  // lowest column of a plain load
  // 0: a plain load; 1: the first block of kinds 1 and 2, a load shifted by one lane (lane 0 is the column
  // x = -1, resp. x = 0); 2: lane by lane (blocks that straddle a row end: only where D is close to W).
  const int mode = lo >= 0 && lo + 15 < W && (kind < 2 || j0 >= 1) ? 0 : j0 == 0 && kind > 0 && W >= 16 ? 1 : 2;
  __global const float* src = kind < 2 ? left + left_off : right + right_off;
  const int HW = H * W, opad = quads * 4;
  float16 acc0 = (float16)(0.0f), acc1 = acc0, acc2 = acc0, acc3 = acc0;
  for (int ky = 0; ky < 3; ++ky) {
    const int yy = y + ky - 1;
    if (yy < 0 || yy >= H) continue;
    __global const float* w = ew + (tap * 3 + ky) * C * opad + q * 4;
    __global const float* s = src + yy * W;
    for (int c = 0; c < C; ++c) {
      float16 v;
      if (mode == 0) {
        v = vload16(0, s + c * HW + lo);
        if (kind == 2) v = v.sFEDCBA9876543210;
      } else if (mode == 1) {
        const float16 t = kind == 1 ? vload16(0, s + c * HW) : vload16(0, s + c * HW + W - 16).sFEDCBA9876543210;
        v = (float16)(kind == 1 ? 0.0f : s[c * HW], t.s0123, t.s4567, t.s89ab, t.scde);
      } else {
        float t[16];
        for (int i = 0; i < 16; ++i) {
          const int j = j0 + i, col = kind == 0 ? j : kind == 1 ? j - 1 : (j == 0 ? 0 : W - j);
          t[i] = col >= 0 && col < W ? s[c * HW + col] : 0.0f;
        }
        v = vload16(0, t);
      }
      const float4 wv = vload4(0, w + c * opad);
      acc0 = fma((float16)(wv.x), v, acc0);
      acc1 = fma((float16)(wv.y), v, acc1);
      acc2 = fma((float16)(wv.z), v, acc2);
      acc3 = fma((float16)(wv.w), v, acc3);
    }
  }
  EDGE_STORE(acc0, 0)
  EDGE_STORE(acc1, 1)
  EDGE_STORE(acc2, 2)
  EDGE_STORE(acc3, 3)
}

// One output element from the maps (any x): rows shorter than a vector.
static float cvs_value(__global const float* ws, int a_off, int b_off, int e_off, int cout, int o, int d, int D, int H,
                int W, int J, int y, int x) {
  float s = 0.0f;
  for (int kd = 0; kd < 3; ++kd) {
    const int dp = d + kd - 1;
    if (dp < 0 || dp >= D) continue;
    const int row = ((kd * cout + o) * H + y) * W;
    const int erow = (kd * cout + o) * H + y;  // + kind * 3 * cout * H, times J
    const int kstride = 3 * cout * H;
    if (x > dp) s += ws[a_off + row + x];
    else if (x == dp) s += ws[a_off + row + x] - ws[e_off + (kstride + erow) * J + dp];
    else if (x == dp - 1) s += ws[e_off + erow * J + dp];
    const int u = x - dp;
    if (u >= 0) s += ws[b_off + row + u];
    else if (u == -1) s += ws[e_off + (2 * kstride + erow) * J];
    if (x == W - 1 && dp >= 1 && dp < J) s -= ws[e_off + (2 * kstride + erow) * J + dp];
  }
  return s;
}

// cvs_combine: out[o][d][y][x0 .. x0 + 15] = act(bias[o] + sum over kd of the left and right terms) for
// every d: A does not depend on d, so its three rows are loaded once; B is read at x - d' from rows that
// stay in cache. NDRange: global = (ceil(W / 16), H, cout).
__kernel void cvs_combine(__global const float* restrict ws, int a_off, int b_off, int e_off,
                          __global const float* restrict bias, __global out_storage_t* out, int out_off, int cout,
                          int D, int H, int W, int J, int relu) {
  const int x0 = get_global_id(0) * 16, y = get_global_id(1), o = get_global_id(2);
  if (x0 >= W || y >= H || o >= cout) return;
  const int HW = H * W;
  __global out_storage_t* dst = out + out_off + (o * D * H + y) * W;  // + d * HW
  if (W < 16) {  // rows shorter than a vector
    for (int d = 0; d < D; ++d)
      for (int x = x0; x < W; ++x) {
        float v = bias[o] + cvs_value(ws, a_off, b_off, e_off, cout, o, d, D, H, W, J, y, x);
        if (relu) v = fmax(v, 0.0f);
        OSTORE(v, d * HW + x, dst);
      }
    return;
  }
  // The row's tail computes the last 16 columns and stores only its own (from lane `first`): each output
  // is still written by one work-item.
  const int first = x0 + 16 > W ? x0 + 16 - W : 0;
  const int xv = x0 - first;  // the strip computed
  const int16 xs = xv + (int16)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  const int kstride = 3 * cout * H;
  float16 a[3];
  int row[3], erow[3];
#pragma unroll
  for (int kd = 0; kd < 3; ++kd) {
    row[kd] = ((kd * cout + o) * H + y) * W;
    erow[kd] = (kd * cout + o) * H + y;
    a[kd] = vload16(0, ws + a_off + row[kd] + xv);
  }
  const float bo = bias[o];
  const float16 asum = a[0] + a[1] + a[2];
  const bool last = xv + 16 == W;
  for (int d = 0; d < D; ++d) {
    float16 acc;
    if (d >= 1 && d <= D - 2 && d <= xv - 2) {
      // The common case: all three depth taps inside, every lane at x > d' + 1 (so u >= 0): A's full rows
      // and B's rows shifted by d'; at the right border only lane x = W - 1 differs.
      __global const float* bp = ws + b_off + xv - d;
      acc = (float16)(bo) + asum + vload16(0, bp + row[0] + 1) + vload16(0, bp + row[1]) + vload16(0, bp + row[2] - 1);
      if (last) {
        const __global float* e2 = ws + e_off + 2 * kstride * J + d;  // + erow * J + kd - 1
        acc.sF -= (d >= 2 ? e2[erow[0] * J - 1] : 0.0f) + e2[erow[1] * J] + e2[erow[2] * J + 1];
      }
    } else {
      acc = (float16)(bo);
#pragma unroll
      for (int kd = 0; kd < 3; ++kd) {
        const int dp = d + kd - 1;
        if (dp < 0 || dp >= D) continue;
        // Left: the whole strip at x > d', nothing below x = d' - 1, else masked by lane (there d' <= W).
        if (xv > dp) {
          acc += a[kd];
        } else if (xv + 15 >= dp - 1) {
          const float e0 = ws[e_off + erow[kd] * J + dp], e1 = ws[e_off + (kstride + erow[kd]) * J + dp];
          acc += select(select(select((float16)(0.0f), (float16)(e0), xs == dp - 1), a[kd] - e1, xs == dp), a[kd],
                        xs > dp);
        }
        // Right: B's row at u = x - d'; where the strip starts below u = 0, the lanes there are masked (the
        // 16 floats before any B row are inside the workspace: A or B's previous row, read and dropped).
        const int u0 = xv - dp;
        if (u0 >= 0) {
          acc += vload16(0, ws + b_off + row[kd] + u0);
        } else if (u0 >= -16) {
          const int16 us = xs - dp;
          const float bm1 = ws[e_off + (2 * kstride + erow[kd]) * J];
          acc += select(select((float16)(0.0f), (float16)(bm1), us == -1), vload16(0, ws + b_off + row[kd] + u0),
                        us >= 0);
        }
        if (last && dp >= 1 && dp < J) acc.sF -= ws[e_off + (2 * kstride + erow[kd]) * J + dp];
      }
    }
    if (relu) acc = fmax(acc, (float16)(0.0f));
    if (first == 0) {
      OSTOREN(16, acc, 0, dst + d * HW + x0);
    } else {
      float lanes[16];
      vstore16(acc, 0, lanes);
      for (int i = first; i < 16; ++i) OSTORE(lanes[i], d * HW + xv + i, dst);
    }
  }
}
