// PSMNet's explicit concatenation cost volume. From left/right features (C x H x W each) build
// 2C x D x H x W: cost[c][d][y][x]     = x >= d ? left[c][y][x]      : 0   (c < C)
//                 cost[C + c][d][y][x] = x >= d ? right[c][y][x - d] : 0
// exactly like the reference's loop over disparities (every element written, zeros included, so the output
// needs no prior clear). A pure copy, so the kernel is about memory traffic: a work-item moves chunks of 16
// consecutive x with vload16/vstore16 (unaligned is fine: vloadn needs float alignment only), scalar at the
// x = d boundary and the row end. `chunks` chunks per work-item: the host gives a whole row to one work-item
// on CPUs (one long sequential stream each, ~5x faster on PoCL than one element per work-item) and one chunk
// on GPUs (neighbouring work-items then touch neighbouring 64-byte pieces).
#include "common.cl"

#define VW 16

// global = (ceil(ceil(W / 16) / chunks), H, 2C * D); z = cc * D + d with cc the output channel.
__kernel void cost_volume(__global const float* left, int left_off, __global const float* right, int right_off,
                          __global float* out, int out_off, int c, int d, int h, int w, int chunks) {
  const int y = get_global_id(1), z = get_global_id(2);
  if (y >= h) return;
  const int cc = z / d, disp = z - cc * d;
  // Output x reads source element src_row[x - shift]; only x >= disp is read.
  const bool is_left = cc < c;
  const __global float* src_row =
      is_left ? left + left_off + (cc * h + y) * w : right + right_off + ((cc - c) * h + y) * w;
  const int shift = is_left ? 0 : disp;
  __global float* o = out + out_off + (z * h + y) * w;
  const int first = get_global_id(0) * chunks * VW;
  const int end = min(first + chunks * VW, w);
  for (int x0 = first; x0 < end; x0 += VW) {
    if (x0 >= disp && x0 + VW <= w) {
      vstore16(vload16(0, src_row + (x0 - shift)), 0, o + x0);
    } else {
      for (int x = x0; x < min(x0 + VW, w); ++x) o[x] = x >= disp ? src_row[x - shift] : 0.0f;
    }
  }
}
