// The ops of the op table (model/layer_ops), one line each: X(enum name, printed name). graph::OpType and
// graph::op_name are made from this list, so src/graph holds no op of its own; the op table has one entry
// per line (checked at compile time). A new op is one line here, its entry there, its ops/ files and kernel,
// and the builder call that puts it into a network.
#pragma once

#define PSMNET_OPS(X)                                                                                          \
  X(Preprocess, "preprocess")   /* 8-bit BGR image -> normalised, padded 3 x Hp x Wp (input: the image) */    \
  X(Conv2d, "conv2d")           /* 3x3 or 1x1, fused bias (+ residual) (+ ReLU) */                            \
  X(Conv2dWinograd, "conv2d_winograd") /* the same conv (3x3, stride 1) as Winograd F(4x4, 3x3), workspace */ \
  X(AvgPool, "avgpool")         /* k = stride = param */                                                      \
  X(Upsample, "upsample")       /* bilinear to the output's size */                                           \
  X(CostVolumeConv3d, "costvolume_conv3d") /* first 3D conv reading left/right features as the cost volume */ \
  X(CostVolumeSplit, "costvolume_split") /* the same conv by linearity: two 2D convs + a combine, workspace */ \
  X(Conv3d, "conv3d")           /* 3x3x3 pad 1, stride 1 or 2 */                                              \
  X(Conv3dWinograd, "conv3d_winograd") /* the same conv (stride 1) as F(4x4, 3x3) over H x W, workspace */     \
  X(Deconv3d, "deconv3d")       /* ConvTranspose3d 3x3x3, stride 2, pad 1, output_padding 1 */                \
  X(Regression, "regression")   /* trilinear upsample + softmax + soft argmin + crop, fused */
