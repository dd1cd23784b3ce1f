// PSMNet's head, fused: trilinear upsampling of the final 1/4-resolution cost (D4 x H4 x W4 -> D x H x W,
// D = 4*D4, H = 4*H4, W = 4*W4, PyTorch F.interpolate(mode="trilinear"), either align_corners), softmax over
// d per pixel and disparity = sum_d d * p_d, without ever materialising the D x H x W volume. Also crops:
// output pixel (oy, ox) is full-resolution pixel (oy + top_pad, ox). Optional confidence = max_d p_d.
//
// The host launches explicit work-groups (global rounded up; surplus work-items only help fill the tap table).
// A work-item computes VEC (-D option: 1, 4, 8 or 16) horizontally adjacent output pixels, one per vector
// lane: PoCL's implicit vectorisation across work-items gives up on kernels with inner loops, so on CPUs the
// host asks for VEC = 16 (one AVX-512 register, exp() on whole vectors); GPUs get VEC = 1 (plain scalar code).
//   1. the bilinear (y, x) taps and weights, once (y is the same for all lanes);
//   2. the D4 coarse values of each lane, bilinearly gathered, kept in a private array g[MAX_D4] (the host
//      builds the kernel with MAX_D4 >= D4: 64, or the next multiple of 64 for deeper costs). With
//      VEC > 1 a lane's x taps lie within NCOL consecutive coarse columns (the x scale is <= 1/4), so each
//      coarse row is one NCOL-wide load and shuffle() picks every lane's two taps;
//   3. for d = 0..D-1: v_d = g[i0(d)] * l0(d) + g[i1(d)] * l1(d); the d taps are the same for all pixels,
//      so the work-group computes them once into local memory (computed per work-item, the scalar tap
//      arithmetic cost about as much as the vector work on PoCL). The nesting (x inner, then y, then d outer), the per-axis index/weight formulas and float arithmetic
//      are PyTorch's CPU upsample_trilinear3d, so v_d is PyTorch's upsampled cost up to fma/rounding order;
//   4. an online softmax: d in groups of 4; when a group raises a lane's running max m, the lane's sums are
//      rescaled by exp(m_old - m_new) (at most D/4 times, usually a handful; lanes that did not rise get
//      exp(0) = 1 exactly); then s += sum exp(v - m) and a += sum d * exp(v - m). s and a are
//      Kahan-compensated across groups: at 384x1248, maxdisp 192, plain float sums were up to 8e-5 px off a
//      double reference (rms 1.3e-5), compensated ones 3.7e-5 (rms 5e-6), at no measurable cost.
//   disparity = a / s; the peak probability is exp(max v - m) / s = 1 / s (m ends as the exact max of v).
// FP_CONTRACT is off so the sample positions match PyTorch's float formulas on every device and the Kahan
// compensation is not folded away.
#include "common.cl"

#pragma OPENCL FP_CONTRACT OFF

#ifndef MAX_D4
#define MAX_D4 64
#endif
#ifndef VEC
#define VEC 1
#endif


#if VEC == 1
#define floatV float
#define intV int
#define convert_floatV convert_float
#define convert_intV convert_int
#define ANY(c) (c)
#elif VEC == 4 || VEC == 8 || VEC == 16
#define floatV CAT(float, VEC)
#define intV CAT(int, VEC)
#define uintV CAT(uint, VEC)
#define convert_floatV CAT(convert_float, VEC)
#define convert_intV CAT(convert_int, VEC)
#define convert_uintV CAT(convert_uint, VEC)
#define vstoreV CAT(vstore, VEC)
#define ANY(c) any(c)
#if VEC == 16
#define NCOL 8
#define LANES (int16)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15)
#elif VEC == 8
#define NCOL 4
#define LANES (int8)(0, 1, 2, 3, 4, 5, 6, 7)
#else
#define NCOL 4
#define LANES (int4)(0, 1, 2, 3)
#endif
#define floatC CAT(float, NCOL)
#define vloadC CAT(vload, NCOL)
#else
#error "VEC must be 1, 4, 8 or 16"
#endif

#include "linear_source.cl"
#if VEC > 1
// The same for VEC destinations at once (in_size != out_size: the head always upsamples by 4).
static inline void linear_source_v(intV dst, float scale, int in_size, int align_corners, intV* i0, intV* i1, floatV* l0,
                            floatV* l1) {
  const floatV xf = convert_floatV(dst);
  const floatV src = align_corners ? scale * xf : fmax(scale * (xf + 0.5f) - 0.5f, 0.0f);
  // (intV)(...): the scalar splatted explicitly, because Oclgrind 21.10 gets integer min/max/clamp with a
  // scalar argument wrong (tests/test_oclgrind_splat.cpp); the language allows either form.
  const intV f = min(convert_intV(floor(src)), (intV)(in_size - 1));
  const floatV lambda = fmin(fmax(src - convert_floatV(f), 0.0f), 1.0f);
  *i0 = f;
  *i1 = select(f, f + 1, f < in_size - 1);
  *l1 = lambda;
  *l0 = 1.0f - lambda;
}

// Coarse columns c0..c0+NCOL-1 of one row; columns past the row end (only when w4 < NCOL) repeat the last.
static inline floatC load_cols(const __global float* row, int c0, int w4) {
  if (c0 + NCOL <= w4) return vloadC(0, row + c0);
  float t[NCOL];
  for (int i = 0; i < NCOL; ++i) t[i] = row[min(c0 + i, w4 - 1)];
  return vloadC(0, t);
}
#endif

// Kahan-compensated s += x (c carries the negated lost low part).
static inline void kahan_add(floatV* s, floatV* c, floatV x) {
  const floatV y = x - *c;
  const floatV t = *s + y;
  *c = (t - *s) - y;
  *s = t;
}

static inline void regress(__global const float* cost, int cost_off, int d4, int h4, int w4, int gh4, int row0,
                    int out_h, int out_w, int top_pad, float scale_d, float scale_h, float scale_w, int align_corners,
                    __global float* disp, int disp_off, __global float* conf, int conf_off, bool with_conf,
                    __local int2* d_idx, __local float2* d_lam) {
  const int dd = 4 * d4, hh = 4 * gh4, ww = 4 * w4;
  // The d taps are the same for every pixel: the work-group computes them once into local memory.
  const int lid = get_local_id(1) * get_local_size(0) + get_local_id(0);
  const int lsize = get_local_size(0) * get_local_size(1);
  for (int d = lid; d < dd; d += lsize) {
    int i0, i1;
    float l0, l1;
    linear_source(d, scale_d, d4, dd, align_corners, &i0, &i1, &l0, &l1);
    d_idx[d] = (int2)(i0, i1);
    d_lam[d] = (float2)(l0, l1);
  }
  barrier(CLK_LOCAL_MEM_FENCE);

  const int ox0 = get_global_id(0) * VEC, oy = get_global_id(1);
  if (ox0 >= out_w || oy >= out_h) return;
  const int plane = h4 * w4;
  const __global float* p = cost + cost_off;

  int y0, y1;
  float ly0, ly1;
  linear_source(oy + top_pad, scale_h, gh4, hh, align_corners, &y0, &y1, &ly0, &ly1);
  // A band of rows: the source rows are the whole map's (gh4 rows), the cost holds rows row0.. of it.
  y0 -= row0;
  y1 -= row0;

  floatV g[MAX_D4];
#if VEC == 1
  int x0, x1;
  float lx0, lx1;
  linear_source(ox0, scale_w, w4, ww, align_corners, &x0, &x1, &lx0, &lx1);
  const int a00 = y0 * w4 + x0, a01 = y0 * w4 + x1, a10 = y1 * w4 + x0, a11 = y1 * w4 + x1;
  for (int k = 0; k < d4; ++k) {
    const __global float* q = p + k * plane;
    const float t0 = q[a00] * lx0 + q[a01] * lx1;
    const float t1 = q[a10] * lx0 + q[a11] * lx1;
    g[k] = t0 * ly0 + t1 * ly1;
  }
#else
  // Lanes past the right edge of the output compute its last pixel and are not stored.
  intV x0, x1;
  floatV lx0, lx1;
  linear_source_v(min(ox0 + LANES, (intV)(out_w - 1)), scale_w, w4, align_corners, &x0, &x1, &lx0, &lx1);
  // x0 is non-decreasing over the lanes and x1 <= x0.s0 + NCOL - 1 (x scale <= 1/4), so every tap is one of
  // NCOL columns from cbase.
  const int cbase = max(0, min(x0.s0, w4 - NCOL));
  const uintV m0 = convert_uintV(x0 - cbase), m1 = convert_uintV(x1 - cbase);
  for (int k = 0; k < d4; ++k) {
    const __global float* q = p + k * plane;
    const floatC r0 = load_cols(q + y0 * w4, cbase, w4), r1 = load_cols(q + y1 * w4, cbase, w4);
    const floatV t0 = shuffle(r0, m0) * lx0 + shuffle(r0, m1) * lx1;
    const floatV t1 = shuffle(r1, m0) * lx0 + shuffle(r1, m1) * lx1;
    g[k] = t0 * ly0 + t1 * ly1;
  }
#endif

  floatV m = -INFINITY, s = 0.0f, sc = 0.0f, a = 0.0f, ac = 0.0f;
  for (int d0 = 0; d0 < dd; d0 += 4) {
    floatV v[4];
#pragma unroll
    for (int j = 0; j < 4; ++j) {
      const int2 i = d_idx[d0 + j];
      const float2 l = d_lam[d0 + j];
      v[j] = g[i.x] * l.x + g[i.y] * l.y;
    }
    const floatV gm = fmax(fmax(v[0], v[1]), fmax(v[2], v[3]));
    if (ANY(gm > m)) {
      const floatV nm = fmax(m, gm);
      const floatV r = exp(m - nm);  // 0 for the first group (m = -inf), 1 for lanes whose max stays
      s *= r;
      sc *= r;
      a *= r;
      ac *= r;
      m = nm;
    }
    const floatV e0 = exp(v[0] - m), e1 = exp(v[1] - m), e2 = exp(v[2] - m), e3 = exp(v[3] - m);
    const floatV gs = (e0 + e1) + (e2 + e3);
    const floatV ga = (float)d0 * gs + (e1 + (2.0f * e2 + 3.0f * e3));
    kahan_add(&s, &sc, gs);
    kahan_add(&a, &ac, ga);
  }
  const floatV total = s - sc;
  const floatV result = (a - ac) / total;
  const floatV peak = 1.0f / total;

  __global float* dp = disp + disp_off + oy * out_w + ox0;
  __global float* cp = conf + conf_off + oy * out_w + ox0;
#if VEC == 1
  *dp = result;
  if (with_conf) *cp = peak;
#else
  if (ox0 + VEC <= out_w) {
    vstoreV(result, 0, dp);
    if (with_conf) vstoreV(peak, 0, cp);
  } else {
    float t[VEC];
    vstoreV(result, 0, t);
    for (int i = 0; i < out_w - ox0; ++i) dp[i] = t[i];
    if (with_conf) {
      vstoreV(peak, 0, t);
      for (int i = 0; i < out_w - ox0; ++i) cp[i] = t[i];
    }
  }
#endif
}

// cost: 1 x D4 x H4 x W4 from cost_off, rows row0 .. row0 + H4 - 1 of a gh4-row map (a band; the whole map:
// row0 0, gh4 = H4); disp (and conf): out_h x out_w, row oy at full-resolution row oy + top_pad of the whole
// map. global = (ceil(out_w / VEC), out_h).
__kernel void disparity_regression(__global const float* cost, int cost_off, int d4, int h4, int w4, int gh4,
                                   int row0, int out_h, int out_w, int top_pad, float scale_d, float scale_h, float scale_w,
                                   int align_corners, __global float* disp, int disp_off) {
  __local int2 d_idx[4 * MAX_D4];
  __local float2 d_lam[4 * MAX_D4];
  regress(cost, cost_off, d4, h4, w4, gh4, row0, out_h, out_w, top_pad, scale_d, scale_h, scale_w, align_corners, disp,
          disp_off, disp, disp_off, false, d_idx, d_lam);
}

__kernel void disparity_regression_conf(__global const float* cost, int cost_off, int d4, int h4, int w4,
                                        int gh4, int row0, int out_h, int out_w, int top_pad, float scale_d, float scale_h,
                                        float scale_w, int align_corners, __global float* disp, int disp_off,
                                        __global float* conf, int conf_off) {
  __local int2 d_idx[4 * MAX_D4];
  __local float2 d_lam[4 * MAX_D4];
  regress(cost, cost_off, d4, h4, w4, gh4, row0, out_h, out_w, top_pad, scale_d, scale_h, scale_w, align_corners, disp,
          disp_off, conf, conf_off, true, d_idx, d_lam);
}
