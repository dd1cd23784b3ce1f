// From checkpoint tensors to kernel-ready weights: which architecture a checkpoint holds, a strict check
// of every key and shape against it, and BatchNorm folded into the conv (w' = w*s, b' = beta - mean*s,
// s = gamma / sqrt(var + 1e-5), computed in double).
#pragma once
#include <string>
#include <vector>

#include "checkpoint/checkpoint.hpp"
#include "graph/graph.hpp"
#include "model/architecture.hpp"
#include "ops/op_kind.hpp"

namespace psmnet::model {

// Architecture from the keys; throws BadCheckpoint naming the first missing, unexpected or misshapen key,
// or the first tensor holding NaN or Inf, or a negative running_var.
// `requested` (if not null) must agree with what the file holds.
Architecture check_checkpoint(const Checkpoint& ckpt, const std::string& path, const Architecture* requested);

using ops::FoldedLayer;
FoldedLayer fold_batchnorm(const Checkpoint& ckpt, const graph::LayerSpec& layer);

// Throws BadCheckpoint (naming `path` and the layer) when a folded weight or bias is not finite.
void check_folded(const FoldedLayer& f, const graph::LayerSpec& layer, const std::string& path);

}  // namespace psmnet::model
