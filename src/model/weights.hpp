// From checkpoint tensors to kernel-ready weights: which architecture a checkpoint holds, a strict check
// of every key and shape against it, and BatchNorm folded into the conv (w' = w*s, b' = beta - mean*s,
// s = gamma / sqrt(var + 1e-5), computed in double).
#pragma once
#include <string>
#include <vector>

#include "checkpoint/checkpoint.hpp"
#include "graph/graph.hpp"
#include "model/architecture.hpp"

namespace psmnet::model {

// Architecture from the keys; throws BadCheckpoint naming the first missing, unexpected or misshapen key.
// `requested` (if not null) must agree with what the file holds.
Arch check_checkpoint(const Checkpoint& ckpt, const std::string& path, const Arch* requested);

struct FoldedLayer {
  std::vector<float> weights;  // PyTorch layout of the layer's weight tensor, BatchNorm scale applied
  std::vector<float> bias;     // [cout]; zeros for convs without BatchNorm
};
FoldedLayer fold_batchnorm(const Checkpoint& ckpt, const graph::LayerSpec& layer);

}  // namespace psmnet::model
