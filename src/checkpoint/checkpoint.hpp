// PyTorch checkpoint reader (torch.save of {'epoch', 'state_dict', 'train_loss'}), no Python at run time.
// Both container formats are read: the zip format of PyTorch >= 1.6 (<archive>/data.pkl plus one raw
// little-endian record per storage under <archive>/data/) and the legacy format before it (a sequence of
// pickles followed by the raw storages). The pickles go through the restricted unpickler in
// checkpoint/unpickler.hpp, which refuses every global outside a small allow-list and executes nothing.
#pragma once
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace psmnet {

struct HostTensor {
  std::vector<int64_t> shape;
  std::vector<float> data;  // converted to float32, C-contiguous (storage offset and strides applied)
};

struct Checkpoint {
  std::map<std::string, HostTensor> tensors;  // 'module.' prefix stripped; num_batches_tracked entries dropped
  std::string format;                         // "zip" or "legacy"
};

// Throws psmnet::Error(ErrorCode::Io) if the file cannot be opened or read, ErrorCode::BadCheckpoint for
// anything malformed/truncated/unsafe/not a checkpoint, with a one-line message naming the problem and
// the path ("checkpoint <path>: ...").
//
// The state_dict is the top-level 'state_dict' entry, or the top-level dict itself if it holds only
// tensors. Float, double, half and integer/bool storages are converted to float32.
Checkpoint load_checkpoint(const std::string& path);

// The same reader over a checkpoint already in memory (what load_checkpoint does after reading the file):
// `name` stands for the path in messages ("checkpoint <name>: ..."). Used by the fuzz targets.
Checkpoint load_checkpoint_from_memory(const std::string& bytes, const std::string& name);

}  // namespace psmnet
