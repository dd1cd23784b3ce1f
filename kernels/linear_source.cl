// Included by upsample.cl and regression.cl (not a program of its own).
// PyTorch's linear interpolation for one axis (aten/src/ATen/native/UpSample.h): the source index from
// area_pixel_compute_source_index, then guard_index_and_lambda; equal sizes copy. The including file
// turns FP_CONTRACT off first, so the positions match PyTorch's float formulas on every device.
#include "common.cl"

static inline void linear_source(int dst, float scale, int in_size, int out_size, int align_corners, int* i0, int* i1,
                          float* l0, float* l1) {
  if (in_size == out_size) {
    *i0 = dst;
    *i1 = dst;
    *l0 = 1.0f;
    *l1 = 0.0f;
    return;
  }
  float src;
  if (align_corners) {
    src = scale * (float)dst;
  } else {
    src = scale * ((float)dst + 0.5f) - 0.5f;
    src = src < 0.0f ? 0.0f : src;
  }
  const int f = min((int)floor(src), in_size - 1);
  const float lambda = fmin(fmax(src - (float)f, 0.0f), 1.0f);
  *i0 = f;
  *i1 = f + (f < in_size - 1 ? 1 : 0);
  *l1 = lambda;
  *l0 = 1.0f - lambda;
}

