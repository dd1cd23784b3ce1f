// Image preprocessing: an 8-bit BGR image as cv::imread returns it (H x W x 3 interleaved, uploaded as raw
// bytes) -> 3 x Hp x Wp float, RGB, ToTensor (x / 255) + Normalize((x - mean) / std), zero-padded at the top
// and the right (the image occupies rows top_pad..Hp-1, columns 0..W-1; padding comes after normalisation,
// so padded pixels are exactly 0).
//
// The 256 possible values per channel are mapped through a table the host computes once with the same
// float operations as PyTorch (float(v) / 255.0f, then (x - mean[c]) / std[c]): results are bit-identical to
// PyTorch's CPU floats on every device, whatever its division precision.
#include "common.cl"

// lut: [3][256], RGB channel order. out: 3 planes of hp x wp from out_off. global = (wp, hp).
__kernel void preprocess(__global const uchar* bgr, int h, int w, __constant float* lut, __global float* out,
                         int out_off, int hp, int wp, int top_pad) {
  const int x = get_global_id(0), y = get_global_id(1);
  if (x >= wp || y >= hp) return;
  const int sy = y - top_pad;
  float r = 0.0f, g = 0.0f, b = 0.0f;
  if (sy >= 0 && x < w) {
    const __global uchar* px = bgr + 3 * (sy * w + x);
    b = lut[512 + px[0]];
    g = lut[256 + px[1]];
    r = lut[px[2]];
  }
  const int plane = hp * wp, o = out_off + y * wp + x;
  out[o] = r;
  out[o + plane] = g;
  out[o + 2 * plane] = b;
}
