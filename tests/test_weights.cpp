// Checkpoint-to-model checks: architecture detection, the strict key/shape check naming the first
// problem, and BatchNorm folding against a direct computation of conv -> BN.
#include <catch2/catch.hpp>
#include <cmath>

#include "model/weights.hpp"
#include "psmnet/error.hpp"
#include "test_util.hpp"

using namespace psmnet;

namespace {

std::string message_of(const Checkpoint& c, const psmnet::Architecture* requested = nullptr) {
  try {
    model::check_checkpoint(c, "x.tar", requested);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST_CASE("architecture is detected from the keys", "[weights]") {
  CHECK(model::check_checkpoint(test::complete_checkpoint(psmnet::Architecture::StackHourglass), "x.tar", nullptr) == psmnet::Architecture::StackHourglass);
  CHECK(model::check_checkpoint(test::complete_checkpoint(psmnet::Architecture::Basic), "x.tar", nullptr) == psmnet::Architecture::Basic);
  psmnet::Architecture sh = psmnet::Architecture::StackHourglass;
  CHECK_THAT(message_of(test::complete_checkpoint(psmnet::Architecture::Basic), &sh), Catch::Contains("holds a basic model, not the requested stackhourglass"));
}

TEST_CASE("key and shape problems are named", "[weights]") {
  Checkpoint c = test::complete_checkpoint(psmnet::Architecture::StackHourglass);
  c.tensors.erase("dres3.conv5.1.running_mean");
  CHECK_THAT(message_of(c), Catch::Contains("missing key 'dres3.conv5.1.running_mean'"));

  c = test::complete_checkpoint(psmnet::Architecture::StackHourglass);
  c.tensors["feature_extraction.layer3.1.conv2.0.weight"].shape = {128, 128, 3, 1};
  CHECK_THAT(message_of(c), Catch::Contains("'feature_extraction.layer3.1.conv2.0.weight' has shape [128, 128, 3, 1], expected [128, 128, 3, 3]"));

  c = test::complete_checkpoint(psmnet::Architecture::Basic);
  c.tensors["extra.weight"] = HostTensor{{1}, {0.f}};
  CHECK_THAT(message_of(c), Catch::Contains("unexpected key 'extra.weight'"));

  Checkpoint other;
  other.tensors["conv1.weight"] = HostTensor{{1}, {0.f}};
  CHECK_THAT(message_of(other), Catch::Contains("not a PSMNet checkpoint"));
}

TEST_CASE("BatchNorm folds into conv weights and bias", "[weights]") {
  // conv 2->3 channels, 1x1, followed by BN: y = gamma * (conv(x) - mean) / sqrt(var + eps) + beta.
  Checkpoint c;
  c.tensors["l.0.weight"] = HostTensor{{3, 2, 1, 1}, {1, 2, 3, 4, 5, 6}};
  c.tensors["l.1.weight"] = HostTensor{{3}, {0.5f, 1.5f, -1.f}};
  c.tensors["l.1.bias"] = HostTensor{{3}, {0.1f, 0.2f, 0.3f}};
  c.tensors["l.1.running_mean"] = HostTensor{{3}, {1.f, -1.f, 0.f}};
  c.tensors["l.1.running_var"] = HostTensor{{3}, {4.f, 0.25f, 1.f}};
  graph::LayerSpec s;
  s.type = graph::OpType::Conv2d, s.weight_key = "l.0.weight", s.bn_prefix = "l.1", s.cin = 2, s.cout = 3, s.kernel = 1;
  model::FoldedLayer f = model::fold_batchnorm(c, s);
  const float x[2] = {0.7f, -1.3f};
  for (int co = 0; co < 3; ++co) {
    double conv = c.tensors["l.0.weight"].data[co * 2] * x[0] + c.tensors["l.0.weight"].data[co * 2 + 1] * x[1];
    double bn = c.tensors["l.1.weight"].data[co] * (conv - c.tensors["l.1.running_mean"].data[co]) /
                    std::sqrt(c.tensors["l.1.running_var"].data[co] + 1e-5) + c.tensors["l.1.bias"].data[co];
    double folded = f.weights[co * 2] * x[0] + f.weights[co * 2 + 1] * x[1] + f.bias[co];
    CHECK(folded == Approx(bn).epsilon(1e-6));
  }

  // Transposed conv weights are [cin][cout][...]: the scale follows the second axis.
  c.tensors["l.0.weight"] = HostTensor{{2, 3, 1, 1, 1}, {1, 2, 3, 4, 5, 6}};
  s.type = graph::OpType::Deconv3d;
  f = model::fold_batchnorm(c, s);
  for (int ci = 0; ci < 2; ++ci)
    for (int co = 0; co < 3; ++co) {
      double scale = c.tensors["l.1.weight"].data[co] / std::sqrt(c.tensors["l.1.running_var"].data[co] + 1e-5);
      CHECK(f.weights[ci * 3 + co] == Approx(c.tensors["l.0.weight"].data[ci * 3 + co] * scale).epsilon(1e-6));
    }
}
