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
//   A, B: [3][cout][H][W] each (channel kd * cout + o), written by ops::Conv2d.
//   E:    [3 kinds][3 kd][cout][H][J], J = min(D, W + 1) columns j (only d' = j < J can need one):
//         kind 0: sum_{ky, c} W[o, c, kd, ky, 2] * L[c, y + ky - 1, j]
//         kind 1: sum_{ky, c} W[o, c, kd, ky, 0] * L[c, y + ky - 1, j - 1]
//         kind 2: sum_{ky, c} W[o, C + c, kd, ky, 2] * R[c, y + ky - 1, j == 0 ? 0 : W - j]
//         (zero where the column or the row is outside the map).

#include "storage.cl"

// cvs_edges: output channels per work-item, one float8 of edge weights ew[kind * 3 + kd][ky][c][opad]
// (opad = cout rounded up to EV, zero-padded on the host).
#define EV 8

// NDRange: global = (J, H, 9 * ceil(cout / EV)), gid2 = (kind * 3 + kd) * groups + group.
__kernel void cvs_edges(__global const float* restrict left, int left_off, __global const float* restrict right,
                        int right_off, __global const float* restrict ew, __global float* e, int e_off, int C,
                        int cout, int H, int W, int J) {
  const int j = get_global_id(0), y = get_global_id(1), z = get_global_id(2);
  const int groups = (cout + EV - 1) / EV;
  if (j >= J || y >= H || z >= 9 * groups) return;
  const int group = z % groups, tap = z / groups, kind = tap / 3;
  const int col = kind == 0 ? j : kind == 1 ? j - 1 : (j == 0 ? 0 : W - j);
  float8 acc = (float8)(0.0f);
  if (col >= 0 && col < W) {
    __global const float* src = kind < 2 ? left + left_off : right + right_off;
    const int opad = groups * EV;
    for (int ky = 0; ky < 3; ++ky) {
      const int yy = y + ky - 1;
      if (yy < 0 || yy >= H) continue;
      __global const float* w = ew + (tap * 3 + ky) * C * opad + group * EV;
      __global const float* s = src + yy * W + col;
      for (int c = 0; c < C; ++c) acc = fma(vload8(0, w + c * opad), (float8)(s[c * H * W]), acc);
    }
  }
  float lanes[EV];
  vstore8(acc, 0, lanes);
  for (int l = 0; l < EV; ++l) {
    const int o = group * EV + l;
    if (o < cout) e[e_off + ((tap * cout + o) * H + y) * J + j] = lanes[l];
  }
}

// One output element from the maps (any x): the tail of a row, where a whole vector does not fit.
float cvs_value(__global const float* ws, int a_off, int b_off, int e_off, int cout, int o, int d, int D, int H,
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

// cvs_combine: out[o][d][y][x0 .. x0 + 15] = act(bias[o] + sum over kd of the left and right terms).
// NDRange: global = (ceil(W / 16), H, cout * D), gid2 = o * D + d (the output's own order, so consecutive
// work-items write consecutive planes and read the same A / B rows).
__kernel void cvs_combine(__global const float* restrict ws, int a_off, int b_off, int e_off,
                          __global const float* restrict bias, __global out_storage_t* out, int out_off, int cout,
                          int D, int H, int W, int J, int relu) {
  const int x0 = get_global_id(0) * 16, y = get_global_id(1), z = get_global_id(2);
  if (x0 >= W || y >= H || z >= cout * D) return;
  const int o = z / D, d = z % D;
  __global out_storage_t* dst = out + out_off + (z * H + y) * W;
  if (x0 + 16 > W) {  // the row's tail
    for (int x = x0; x < W; ++x) {
      float v = bias[o] + cvs_value(ws, a_off, b_off, e_off, cout, o, d, D, H, W, J, y, x);
      if (relu) v = fmax(v, 0.0f);
      OSTORE(v, x, dst);
    }
    return;
  }
  const int16 xs = x0 + (int16)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  const int kstride = 3 * cout * H;
  float16 acc = (float16)(bias[o]);
  for (int kd = 0; kd < 3; ++kd) {
    const int dp = d + kd - 1;
    if (dp < 0 || dp >= D) continue;
    const int row = ((kd * cout + o) * H + y) * W;
    const int erow = (kd * cout + o) * H + y;
    // Left: nothing below x = d' - 1; the strip holding x = d' - 1 or d' masks by lane (there d' <= W).
    if (x0 + 15 >= dp - 1) {
      float16 a = vload16(0, ws + a_off + row + x0);
      if (x0 <= dp) {
        const float e0 = ws[e_off + erow * J + dp], e1 = ws[e_off + (kstride + erow) * J + dp];
        a = select(select(select((float16)(0.0f), (float16)(e0), xs == dp - 1), a - e1, xs == dp), a, xs > dp);
      }
      acc += a;
    }
    // Right: a plain vector where the strip is all u >= 0, lane by lane where it starts below.
    const int u0 = x0 - dp;
    if (u0 >= 0) {
      acc += vload16(0, ws + b_off + row + u0);
    } else if (u0 + 15 >= -1) {
      const float bm1 = ws[e_off + (2 * kstride + erow) * J];
      float b[16];
      for (int i = 0; i < 16; ++i) {
        const int u = u0 + i;
        b[i] = u >= 0 ? ws[b_off + row + u] : u == -1 ? bm1 : 0.0f;
      }
      acc += vload16(0, b);
    }
    if (x0 + 16 == W && dp >= 1 && dp < J)
      acc -= select((float16)(0.0f), (float16)(ws[e_off + (2 * kstride + erow) * J + dp]), xs == W - 1);
  }
  if (relu) acc = fmax(acc, (float16)(0.0f));
  OSTOREN(16, acc, 0, dst + x0);
}
