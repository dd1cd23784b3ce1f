// Bilinear upsampling (PyTorch F.interpolate(mode="bilinear"), both align_corners), C x in_h x in_w ->
// C x out_h x out_w, one work-item per output element.
//
// Source index and weights follow PyTorch's CPU upsample (UpSample.h, compute_source_index_and_lambda) in
// float: the host passes scale = in/out (align_corners = false) or (in-1)/(out-1) (true; 0 when out == 1),
// computed in float; src = scale*(dst + 0.5) - 0.5 clamped below at 0, or src = scale*dst;
// i0 = min(floor(src), in-1), l1 = clamp(src - i0, 0, 1), i1 = i0 + (i0 < in-1), l0 = 1 - l1; in == out
// copies. The result is (v00*lx0 + v01*lx1)*ly0 + (v10*lx0 + v11*lx1)*ly1, the same nesting (rows outer) as
// PyTorch. Contraction into fma is switched off so the sample positions are the same on every device.
#include "common.cl"

#pragma OPENCL FP_CONTRACT OFF

#include "linear_source.cl"
// in: C x in_h x in_w from element in_off; out: C x out_h x out_w from element out_off (may be a channel
// slice of a larger tensor). global = (out_w, out_h, C).
__kernel void upsample_bilinear(__global const float* in, int in_off, int in_h, int in_w,
                                __global float* out, int out_off, int out_h, int out_w,
                                float scale_h, float scale_w, int align_corners) {
  const int x = get_global_id(0), y = get_global_id(1), c = get_global_id(2);
  if (x >= out_w || y >= out_h) return;
  int y0, y1, x0, x1;
  float ly0, ly1, lx0, lx1;
  linear_source(y, scale_h, in_h, out_h, align_corners, &y0, &y1, &ly0, &ly1);
  linear_source(x, scale_w, in_w, out_w, align_corners, &x0, &x1, &lx0, &lx1);
  const __global float* p = in + in_off + c * in_h * in_w;
  const __global float* r0 = p + y0 * in_w;
  const __global float* r1 = p + y1 * in_w;
  const float t0 = r0[x0] * lx0 + r0[x1] * lx1;
  const float t1 = r1[x0] * lx0 + r1[x1] * lx1;
  out[out_off + (c * out_h + y) * out_w + x] = t0 * ly0 + t1 * ly1;
}
