// The ops, one line each: X(enum name, printed name, kind). graph::OpType and graph::op_name are made from
// this list, so src/graph holds no op of its own; the third column registers each op's ops::OpKind (the
// function in its op file, ops/<op>.cpp, that returns it: ops/op_kind.cpp expands this column). A new op,
// or a new form of one, is one line here, its op file and kernel, and (an op) the builder call that puts it
// into a network.
#pragma once

#define PSMNET_OPS(X)                                                                                          \
  X(Preprocess, "preprocess", preprocess_kind)   /* 8-bit BGR image -> normalised, padded 3 x Hp x Wp (input: the image) */    \
  X(Conv2d, "conv2d", conv2d_kind)           /* 3x3 or 1x1, fused bias (+ residual) (+ ReLU) */                            \
  X(Conv2dWinograd, "conv2d_winograd", conv2d_winograd_kind) /* the same conv (3x3, stride 1) as Winograd F(4x4, 3x3), workspace */ \
  X(Conv2dWinogradPixels, "conv2d_winograd_px", conv2d_winograd_pixels_kind) /* the same, its transforms one tile per work-item (GPU) */ \
  X(AvgPool, "avgpool", avg_pool_kind)         /* k = stride = param */                                                      \
  X(Upsample, "upsample", upsample_kind)       /* bilinear to the output's size */                                           \
  X(CostVolumeConv3d, "costvolume_conv3d", cost_volume_conv3d_kind) /* first 3D conv reading left/right features as the cost volume */ \
  X(CostVolumeSplit, "costvolume_split", cost_volume_split_kind) /* the same conv by linearity: two 2D convs + a combine, workspace */ \
  X(Conv3d, "conv3d", conv3d_kind)           /* 3x3x3 pad 1, stride 1 or 2 */                                              \
  X(Conv3dWinograd, "conv3d_winograd", conv3d_winograd_kind) /* the same conv (stride 1) as F(4x4, 3x3) over H x W, workspace */     \
  X(Deconv3d, "deconv3d", deconv3d_kind)       /* ConvTranspose3d 3x3x3, stride 2, pad 1, output_padding 1 */                \
  X(Regression, "regression", regression_kind)   /* trilinear upsample + softmax + soft argmin + crop, fused */
