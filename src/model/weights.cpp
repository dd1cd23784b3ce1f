#include "model/weights.hpp"

#include <cmath>
#include <set>

#include "model/forms.hpp"
#include "psmnet/error.hpp"

namespace psmnet::model {
namespace {

std::string shape_str(const std::vector<long long>& s) {
  std::string out = "[";
  for (std::size_t i = 0; i < s.size(); ++i) out += (i ? ", " : "") + std::to_string(s[i]);
  return out + "]";
}

[[noreturn]] void bad(const std::string& path, const std::string& what) {
  throw Error(ErrorCode::BadCheckpoint, "checkpoint '" + path + "': " + what);
}

}  // namespace

Architecture check_checkpoint(const Checkpoint& ckpt, const std::string& path, const Architecture* requested) {
  const auto& t = ckpt.tensors;
  Architecture arch;
  if (t.count("dres2.conv1.0.0.weight"))
    arch = Architecture::StackHourglass;
  else if (t.count("classify.0.0.weight"))
    arch = Architecture::Basic;
  else if (!t.count("feature_extraction.firstconv.0.0.weight"))
    bad(path, "is not a PSMNet checkpoint (no key 'feature_extraction.firstconv.0.0.weight')");
  else
    bad(path, "is neither a stackhourglass nor a basic PSMNet (no key 'dres2.conv1.0.0.weight' or 'classify.0.0.weight')");
  if (requested && *requested != arch)
    throw Error(ErrorCode::InvalidArgument, "checkpoint '" + path + "' holds a " + architecture_name(arch) +
                                                " model, not the requested " + architecture_name(*requested));

  std::set<std::string> expected;
  for (const auto& [key, shape] : expected_tensors(arch)) {
    expected.insert(key);
    auto it = t.find(key);
    if (it == t.end()) bad(path, std::string("missing key '") + key + "' for the " + architecture_name(arch) + " model");
    std::vector<long long> got(it->second.shape.begin(), it->second.shape.end());
    if (got != shape) bad(path, "key '" + key + "' has shape " + shape_str(got) + ", expected " + shape_str(shape));
  }
  for (const auto& [key, tensor] : t)
    if (!expected.count(key)) bad(path, "unexpected key '" + key + "' for the " + architecture_name(arch) + " model");
  // Values: a NaN or Inf anywhere, or a negative variance (sqrt of it in the BatchNorm fold), would
  // silently turn the whole disparity map into NaN.
  for (const auto& [key, tensor] : t) {
    const bool variance = key.size() >= 12 && key.compare(key.size() - 12, 12, ".running_var") == 0;
    for (std::size_t i = 0; i < tensor.data.size(); ++i) {
      const float v = tensor.data[i];
      if (std::isnan(v)) bad(path, "tensor '" + key + "' holds NaN (at element " + std::to_string(i) + ")");
      if (std::isinf(v))
        bad(path, "tensor '" + key + "' holds " + (v > 0 ? "+Inf" : "-Inf") + " (at element " + std::to_string(i) + ")");
      if (variance && v < 0)
        bad(path, "tensor '" + key + "' holds a negative running_var (" + std::to_string(v) + " at element " +
                      std::to_string(i) + ")");
    }
  }
  return arch;
}

FoldedLayer fold_batchnorm(const Checkpoint& ckpt, const graph::LayerSpec& layer) {
  FoldedLayer f;
  f.weights = ckpt.tensors.at(layer.weight_key).data;
  f.bias.assign(layer.cout, 0.0f);
  if (layer.bn_prefix.empty()) return f;
  const auto& gamma = ckpt.tensors.at(layer.bn_prefix + ".weight").data;
  const auto& beta = ckpt.tensors.at(layer.bn_prefix + ".bias").data;
  const auto& mean = ckpt.tensors.at(layer.bn_prefix + ".running_mean").data;
  const auto& var = ckpt.tensors.at(layer.bn_prefix + ".running_var").data;
  std::vector<double> scale(layer.cout);
  for (int co = 0; co < layer.cout; ++co) {
    scale[co] = double(gamma[co]) / std::sqrt(double(var[co]) + 1e-5);
    f.bias[co] = float(double(beta[co]) - double(mean[co]) * scale[co]);
  }
  // Output channel is the slowest axis of a conv weight, the second of a transposed conv's.
  const bool co_second = op_kind(layer.type).out_channel_axis() == 1;
  const std::size_t per_co = f.weights.size() / std::size_t(layer.cout) / (co_second ? std::size_t(layer.cin) : 1);
  for (std::size_t i = 0; i < f.weights.size(); ++i) {
    std::size_t co = co_second ? (i / per_co) % layer.cout : i / per_co;
    f.weights[i] = float(double(f.weights[i]) * scale[co]);
  }
  return f;
}

void check_folded(const FoldedLayer& f, const graph::LayerSpec& layer, const std::string& path) {
  // Finite inputs can still overflow float: a huge gamma over a tiny running_var scales weights past 3.4e38.
  for (const auto* v : {&f.weights, &f.bias})
    for (float x : *v)
      if (!std::isfinite(x))
        bad(path, "layer '" + layer.weight_key + "' is not finite after folding BatchNorm '" + layer.bn_prefix +
                      "' into it (gamma / sqrt(running_var + 1e-5) overflows float)");
}

}  // namespace psmnet::model
