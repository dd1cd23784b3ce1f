#include "model/architecture.hpp"

#include <climits>
#include <stdexcept>

#include "model/forms.hpp"
#include "psmnet/error.hpp"

namespace psmnet::model {

using graph::Graph;
using graph::LayerSpec;
using graph::Node;
using graph::OpType;
using graph::TensorInfo;

void validate_size(Architecture a, const GraphOptions& o) {
  auto fail = [](const std::string& m) { throw Error(ErrorCode::InvalidArgument, m); };
  if (a != Architecture::StackHourglass && a != Architecture::Basic)
    fail(std::string("a graph needs a concrete network (stackhourglass or basic), not ") + architecture_name(a));
  if (o.height <= 0 || o.width <= 0) fail("image size must be positive, got " + std::to_string(o.width) + "x" + std::to_string(o.height));
  if (o.height > 32768 || o.width > 32768) fail("image size " + std::to_string(o.width) + "x" + std::to_string(o.height) + " is larger than 32768 on a side");
  ops::PaddedSize p = ops::Preprocess::padded_size(o.height, o.width);
  if (p.hp < 256 || p.wp < 256)
    fail("padded size " + std::to_string(p.wp) + "x" + std::to_string(p.hp) +
         " is below 256x256 (the spatial pyramid's 64x64 pool needs at least one cell at 1/4 resolution)");
  if (o.max_disparity <= 0 || o.max_disparity % 4 != 0)
    fail("max disparity must be a positive multiple of 4, got " + std::to_string(o.max_disparity));
  // The hourglass halves D/4 twice and doubles it back, so D/4 must be divisible by 4.
  if (a == Architecture::StackHourglass && o.max_disparity % 16 != 0)
    fail("max disparity must be a multiple of 16 for the stackhourglass model, got " + std::to_string(o.max_disparity));
  if (o.max_disparity > 1024) fail("max disparity " + std::to_string(o.max_disparity) + " is above the supported 1024");
}

namespace {

Extent times(Extent e, int f) { return {e.base, e.div * f}; }
Extent halved(Extent e, int f) { return {e.base, e.div / f}; }

// Records the size-free network: tensors with channels and extents, layers, nodes (no FLOPs or bytes yet).
// Builder::conv3d's flags.
enum Conv3dFlags : unsigned {
  kBn = 1,         // BatchNorm folded into it (no bias of its own)
  kRelu = 2,       // ReLU after the (residual) add
  kDirect = 4,     // its op alone, no other form (so no 3D Winograd workspace; see classifier)
  kInPlace = 8,    // the output over the residual (the op allows it), with no tensor of its own
  kFloatOut = 16,  // the output stays float with fp16 storage (see hourglass and classifier)
};

class Builder {
 public:
  Builder(Network& n, const GraphOptions& o)
      : n_(n), forms_off_(o.forms_off), half_storage_(o.half_storage) {}

  int tensor(const std::string& name, int c, Extent d, Extent h, Extent w) {
    NetTensor t;
    t.name = name;
    t.c = c, t.d = d, t.h = h, t.w = w;
    t.half = half_;
    n_.tensors.push_back(t);
    return int(n_.tensors.size()) - 1;
  }
  int slice(const std::string& name, int parent, int channel_offset, int c) {
    const NetTensor p = n_.tensors[parent];
    int t = tensor(name, c, p.d, p.h, p.w);
    n_.tensors[t].parent = parent;
    n_.tensors[t].channel_offset = channel_offset;
    n_.tensors[t].half = p.half;
    return t;
  }
  const NetTensor& info(int t) const { return n_.tensors[t]; }
  // Whether the tensors made from now on may be half (fp16 storage): from the cost volume on.
  void set_half(bool half) { half_ = half; }
  void set_half(int t, bool half) { n_.tensors[t].half = half; }
  bool half_storage() const { return half_storage_; }
  // A layer's storage: of its input, and of its output (and residual), as the graph will hold them.
  void set_storage(LayerSpec& spec, int in, int out) const {
    spec.storage = half_storage_ && info(in).half ? Storage::Half : Storage::Float;
    spec.out_storage = half_storage_ && info(out).half ? Storage::Half : Storage::Float;
  }

  // Registers a layer (once per key; the feature net is shared by both images).
  void layer(const std::string& path, OpType type, bool batchnorm, int cin, int cout, int kernel, int stride,
             int dilation, int pad, bool relu) {
    LayerSpec s;
    s.type = type;
    s.weight_key = batchnorm ? path + ".0.weight" : path + ".weight";
    s.bn_prefix = batchnorm ? path + ".1" : "";
    s.cin = cin, s.cout = cout, s.kernel = kernel, s.stride = stride, s.dilation = dilation, s.pad = pad;
    s.relu = relu;
    n_.layers.emplace(path, s);
  }

  int add(OpType type, const std::string& label, const std::string& layer, std::vector<int> inputs, int output,
          int param = 0, Extent sized_param = {}) {
    NetNode n;
    n.type = type, n.label = label, n.layer = layer, n.inputs = std::move(inputs), n.output = output;
    n.param = param, n.sized_param = sized_param;
    n_.nodes.push_back(std::move(n));
    return output;
  }

  // conv2d with BatchNorm at module path `path` (Sequential(Conv2d, BatchNorm2d)), or a plain conv. The
  // output extent is the input's / stride: PSMNet's padded sizes are multiples of 16, so every stride-2
  // conv halves an even size (and a plan refuses any other shape, naming the layer).
  int conv2d(const std::string& side, const std::string& path, bool bn, int in, int cout, int kernel, int stride,
             int dilation, bool relu, int residual = -1, int out = -1) {
    const NetTensor x = info(in);
    int pad = kernel == 1 ? 0 : dilation;
    layer(path, OpType::Conv2d, bn, x.c, cout, kernel, stride, dilation, pad, relu);
    if (out < 0) out = tensor(side + path, cout, x.d, times(x.h, stride), times(x.w, stride));
    std::vector<int> ins{in};
    if (residual >= 0) ins.push_back(residual);
    return layer_node(side + path, path, ins, out, true);
  }

  // A 3x3x3 conv (pad 1) with the Conv3dFlags of `flags`, adding `residual` (-1: none) before the ReLU.
  int conv3d(const std::string& path, int in, int cout, int stride, unsigned flags, int residual = -1) {
    const bool allow_other_forms = !(flags & kDirect), in_place = flags & kInPlace, float_out = flags & kFloatOut;
    const NetTensor x = info(in);
    layer(path, OpType::Conv3d, flags & kBn, x.c, cout, 3, stride, 1, 1, flags & kRelu);
    int out = in_place ? residual : tensor(path, cout, times(x.d, stride), times(x.h, stride), times(x.w, stride));
    if (float_out) set_half(out, false);
    std::vector<int> ins{in};
    if (residual >= 0) ins.push_back(residual);
    set_storage(n_.layers.at(path), in, out);
    return layer_node(path, path, ins, out, allow_other_forms);
  }

  int deconv3d(const std::string& path, int in, int cout, bool relu, int residual) {
    const NetTensor x = info(in);
    layer(path, OpType::Deconv3d, true, x.c, cout, 3, 2, 1, 1, relu);
    int out = tensor(path, cout, halved(x.d, 2), halved(x.h, 2), halved(x.w, 2));
    set_storage(n_.layers.at(path), in, out);
    return layer_node(path, path, {in, residual}, out, true);
  }

  // The node of layer `path` (registered by layer()), which lists its forms once (ops::OpKind::use of each
  // form of its op, unless other_forms is false or GraphOptions::forms_off names it): the node runs the
  // first (instantiate picks per size among them), with a workspace tensor where one of them needs it,
  // sized per graph and alive during this node only (the planner puts it where memory is free then).
  int layer_node(const std::string& label, const std::string& path, std::vector<int> ins, int out, bool other_forms,
                 int param = 0, Extent sized_param = {}) {
    LayerSpec& spec = n_.layers.at(path);
    if (spec.forms.empty()) {  // the feature net's layers serve both images
      spec.forms = {spec.type};
      for (OpType f : other_forms ? ops::forms_of(spec.type) : std::vector<OpType>{}) {
        if (forms_off_.count(f)) continue;
        const ops::FormUse use = op_kind(f).use(spec);
        if (use == ops::FormUse::Instead) spec.forms = {f};
        if (use == ops::FormUse::PerSize) spec.forms.push_back(f);
      }
    }
    add(spec.forms.front(), label, path, std::move(ins), out, param, sized_param);
    bool workspace = false;
    for (OpType f : spec.forms) workspace = workspace || op_kind(f).needs_workspace();
    if (workspace) {
      n_.nodes.back().workspace = tensor(label + ".workspace", 0, {}, {}, {});
      n_.tensors.back().half = false;  // workspaces stay float (the ops' V, M and maps)
    }
    return out;
  }

 private:
  Network& n_;
  std::set<OpType> forms_off_;
  bool half_storage_;
  bool half_ = false;
};

// BasicBlock: relu(bn(conv1(x))) -> bn(conv2(.)) + shortcut, no ReLU after the sum.
int basic_block(Builder& b, const std::string& side, const std::string& path, int x, int planes, int stride,
                int dilation, bool downsample, int out = -1) {
  int y = b.conv2d(side, path + ".conv1.0", true, x, planes, 3, stride, dilation, true);
  int shortcut = x;
  if (downsample) shortcut = b.conv2d(side, path + ".downsample", true, x, planes, 1, stride, 1, false);
  return b.conv2d(side, path + ".conv2", true, y, planes, 3, 1, dilation, false, shortcut, out);
}

int layer_of_blocks(Builder& b, const std::string& side, const std::string& name, int x, int planes, int blocks,
                    int stride, int dilation, int out = -1) {
  const std::string p = "feature_extraction." + name;
  bool downsample = stride != 1 || b.info(x).c != planes;
  for (int i = 0; i < blocks; ++i) {
    int target = i == blocks - 1 ? out : -1;
    x = basic_block(b, side, p + "." + std::to_string(i), x, planes, i == 0 ? stride : 1, dilation,
                    i == 0 && downsample, target);
  }
  return x;
}

// feature_extraction: 32 x Hp/4 x Wp/4 features of one preprocessed image.
int features(Builder& b, const std::string& side, int image) {
  const std::string f = "feature_extraction.";
  int x = b.conv2d(side, f + "firstconv.0", true, image, 32, 3, 2, 1, true);
  x = b.conv2d(side, f + "firstconv.2", true, x, 32, 3, 1, 1, true);
  x = b.conv2d(side, f + "firstconv.4", true, x, 32, 3, 1, 1, true);
  x = layer_of_blocks(b, side, "layer1", x, 32, 3, 1, 1);
  const Extent h4 = times(b.info(x).h, 2), w4 = times(b.info(x).w, 2);
  // Concatenation without copies: layer2, layer4 and the four SPP branches write into slices.
  int concat = b.tensor(side + f + "concat", 320, {}, h4, w4);
  int raw = b.slice(side + f + "layer2.out", concat, 0, 64);
  int skip = b.slice(side + f + "layer4.out", concat, 64, 128);
  x = layer_of_blocks(b, side, "layer2", x, 64, 16, 2, 1, raw);
  x = layer_of_blocks(b, side, "layer3", raw, 128, 3, 1, 1);
  layer_of_blocks(b, side, "layer4", x, 128, 3, 1, 2, skip);
  // Concat order after layer4: branch4 (8x8 pool), branch3 (16), branch2 (32), branch1 (64).
  const int pools[4] = {64, 32, 16, 8};
  for (int i = 0; i < 4; ++i) {
    const std::string br = f + "branch" + std::to_string(i + 1);
    int k = pools[i];
    int pooled = b.tensor(side + br + ".pool", 128, {}, times(h4, k), times(w4, k));
    b.add(OpType::AvgPool, side + br + ".pool", "", {skip}, pooled, k);
    int conv = b.conv2d(side, br + ".1", true, pooled, 32, 1, 1, 1, true);
    int up = b.slice(side + br + ".up", concat, 192 + 32 * (3 - i), 32);
    b.add(OpType::Upsample, side + br + ".up", "", {conv}, up);
  }
  x = b.conv2d(side, f + "lastconv.0", true, concat, 128, 3, 1, 1, true);
  int feat = b.conv2d(side, f + "lastconv.2", false, x, 32, 1, 1, 1, false);
  return feat;
}

// hourglass(x, presqu, postsqu) -> (out, pre, post); `out` already has `skip` (cost0) added.
struct HourglassOut {
  int out, pre, post;
};
HourglassOut hourglass(Builder& b, const std::string& p, int x, int presqu, int postsqu, int skip) {
  // With fp16 storage, conv1, conv3 and conv4 write float: 64-channel tensors at 1/8 and 1/16 of the cost
  // volume, alive inside the hourglass only (not at the memory peak), whose half rounding moved sh_full's
  // disparity by ~2e-3 px mean.
  int out = b.conv3d(p + ".conv1.0", x, 64, 2, kBn | kRelu | kFloatOut);
  int pre = b.conv3d(p + ".conv2", out, 64, 1, kBn | kRelu, postsqu);  // relu(bn(conv) [+ postsqu])
  out = b.conv3d(p + ".conv3.0", pre, 64, 2, kBn | kRelu | kFloatOut);
  out = b.conv3d(p + ".conv4.0", out, 64, 1, kBn | kRelu | kFloatOut);
  int post = b.deconv3d(p + ".conv5", out, 64, true, presqu >= 0 ? presqu : pre);
  out = b.deconv3d(p + ".conv6", post, 32, false, skip);
  return {out, pre, post};
}

int classifier(Builder& b, const std::string& p, int x, int residual) {
  // The memory peak is here (the hourglasses' outputs and cost0 are alive). With fp16 storage this conv
  // stays direct, since a Winograd workspace (float V, up to 48 MiB at 384x1248 D=192) would raise the
  // arena by that much, and the cost (classif2 + cost1, classif3 + cost2) is added in place into the
  // previous one, which nothing reads afterwards (a float cost is 5.8 MB there): arena + weights then
  // stay within 0.4 GB.
  const bool half = b.half_storage();
  int y = b.conv3d(p + ".0", x, 32, 1, kBn | kRelu | (half ? kDirect : 0u));
  // Its output, the cost the regression's softmax reads, stays float with fp16 storage: half's 11 bits move
  // logits of O(10) by up to ~1e-2, which moves a flat softmax's expected disparity by a good part of a pixel.
  return b.conv3d(p + ".2", y, 1, 1, kFloatOut | (half && residual >= 0 ? kInPlace : 0u), residual);
}

}  // namespace

Network network(Architecture a, const GraphOptions& o) {
  const bool confidence = o.confidence;
  const NetworkPart part = o.part;
  if (a != Architecture::StackHourglass && a != Architecture::Basic)
    throw Error(ErrorCode::InvalidArgument,
                std::string("a network needs a concrete architecture (stackhourglass or basic), not ") + architecture_name(a));
  Network n;
  n.architecture = a;
  Builder b(n, o);
  const Extent hp{Extent::PaddedHeight}, wp{Extent::PaddedWidth};
  int feats[2];
  for (int side = 0; side < 2; ++side) {
    const std::string s = side == 0 ? "left." : "right.";
    if (part == NetworkPart::Band) {  // the band's rows of the features, copied in before its nodes run
      feats[side] = b.tensor(s + "features", 32, {}, times(hp, 4), times(wp, 4));
      continue;
    }
    int image = b.tensor(s + "image", 3, {}, hp, wp);
    b.add(OpType::Preprocess, s + "preprocess", "", {}, image, side);
    feats[side] = features(b, s, image);
  }
  if (part == NetworkPart::Features) {
    n.named_outputs = {{"feat_left", feats[0]}, {"feat_right", feats[1]}};
    return n;
  }
  // The cost volume (64 x D/4 x H/4 x W/4) is never built: dres0's first conv reads the features.
  // fp16 storage starts here: the feature net stays float. Its ~50 layers amplify a half rounding of every
  // tensor into ~1% feature error on the golden checkpoints (0.23 px mean, 3 px max disparity error on
  // sh_small), against 1e-5 features and 0.009 px mean with float features; the memory peak is in the 3D
  // part anyway.
  b.set_half(true);
  const NetTensor fl = b.info(feats[0]);
  // Its form ops::CostVolumeSplit (by linearity) needs ~2% of the direct conv's FLOPs, which the graph counts.
  b.layer("dres0.0", OpType::CostVolumeConv3d, true, 64, 32, 3, 1, 1, 1, true);
  int x = b.tensor("dres0.0", 32, {Extent::MaxDisparity, 4}, fl.h, fl.w);
  // Its output stays float with fp16 storage too: of all the 3D part's tensors, its half rounding moved
  // sh_full's disparity most (1.2e-2 px mean on its own); it dies after dres0.2, before the memory peak.
  b.set_half(x, false);
  b.layer_node("dres0.0", "dres0.0", {feats[0], feats[1]}, x, true, 0, {Extent::MaxDisparity, 4});
  int c = b.conv3d("dres0.2", x, 32, 1, kBn | kRelu);
  x = b.conv3d("dres1.0", c, 32, 1, kBn | kRelu);
  int cost0 = b.conv3d("dres1.2", x, 32, 1, kBn, c);

  int cost3;
  if (a == Architecture::StackHourglass) {
    // Each classifier runs as soon as its hourglass output exists, so that output dies early.
    HourglassOut h1 = hourglass(b, "dres2", cost0, -1, -1, cost0);
    int cost1 = classifier(b, "classif1", h1.out, -1);
    HourglassOut h2 = hourglass(b, "dres3", h1.out, h1.pre, h1.post, cost0);
    int cost2 = classifier(b, "classif2", h2.out, cost1);
    HourglassOut h3 = hourglass(b, "dres4", h2.out, h1.pre, h2.post, cost0);
    cost3 = classifier(b, "classif3", h3.out, cost2);
  } else {
    for (int k = 2; k <= 4; ++k) {
      const std::string p3 = "dres" + std::to_string(k);
      int y = b.conv3d(p3 + ".0", cost0, 32, 1, kBn | kRelu);
      cost0 = b.conv3d(p3 + ".2", y, 32, 1, kBn, cost0);
    }
    cost3 = classifier(b, "classify", cost0, -1);
  }
  const Extent h{Extent::Height}, w{Extent::Width};
  b.set_half(false);  // the regression's outputs are float
  if (confidence) {
    int head = b.tensor("head", 2, {}, h, w);
    n.disparity = b.slice("disparity", head, 0, 1);
    n.confidence = b.slice("confidence", head, 1, 1);
  } else {
    n.disparity = b.tensor("disparity", 1, {}, h, w);
  }
  b.add(OpType::Regression, "regression", "", {cost3}, n.disparity, 0, {Extent::MaxDisparity});
  n.named_outputs = {{"feat_left", feats[0]}, {"feat_right", feats[1]}, {"cost_final", cost3}};
  return n;
}

int Extent::of(const GraphOptions& o, const ops::PaddedSize& p) const {
  switch (base) {
    case One: return 1;
    case MaxDisparity: return o.max_disparity / div;
    case PaddedHeight: return p.hp / div;
    case PaddedWidth: return p.wp / div;
    case Height: return o.height / div;
    case Width: return o.width / div;
  }
  return 1;
}

graph::Graph build_graph(Architecture a, const GraphOptions& o) {
  validate_size(a, o);
  return instantiate(network(a, o), o);
}

graph::Graph instantiate(const Network& n, const GraphOptions& o) {
  validate_size(n.architecture, o);
  Graph g;
  g.architecture = architecture_name(n.architecture);
  g.height = o.height, g.width = o.width;
  ops::PaddedSize p = ops::Preprocess::padded_size(o.height, o.width);
  GraphOptions sized = o;  // the options the extents are taken from
  if (o.part == NetworkPart::Band) {
    // A band: the window's rows at 1/4 resolution, its disparity rows; top_pad stays the image's (the
    // regression places the band's rows in the whole map with it).
    const int whole_rows4 = p.hp / 4;
    if (o.band_rows4 < 4 || o.band_rows4 % 4 != 0 || o.band_rows4 > whole_rows4 || o.band_out_rows < 1 ||
        o.band_out_rows > 4 * o.band_rows4)
      throw Error(ErrorCode::InvalidArgument, "a band of " + std::to_string(o.band_rows4) + " rows at 1/4 resolution (" +
                                                  std::to_string(o.band_out_rows) + " output rows) does not fit a " +
                                                  std::to_string(whole_rows4) + "-row map");
    p.hp = 4 * o.band_rows4;
    sized.height = o.band_out_rows;
    g.height = o.band_out_rows;
    g.band.global_rows4 = whole_rows4;
    g.band.out_rows = o.band_out_rows;  // placed as the first band until the caller places it (model/bands)
  }
  g.padded_height = p.hp, g.padded_width = p.wp, g.top_pad = p.top_pad, g.right_pad = p.right_pad;
  g.max_disparity = o.max_disparity;
  g.align_corners = o.align_corners;
  g.layers = n.layers;
  for (const NetTensor& t : n.tensors) {
    TensorInfo ti;
    ti.name = t.name;
    ti.c = t.c, ti.d = t.d.of(sized, p), ti.h = t.h.of(sized, p), ti.w = t.w.of(sized, p);
    ti.parent = t.parent, ti.channel_offset = t.channel_offset;
    ti.storage = o.half_storage && t.half ? Storage::Half : Storage::Float;
    g.tensors.push_back(ti);
  }
  for (const NetNode& net_node : n.nodes) {
    Node node = net_node;
    if (net_node.sized_param.base != Extent::One) node.param = net_node.sized_param.of(sized, p);
    const TensorInfo& out = g.tensors[node.output];
    const LayerSpec* spec = node.layer.empty() ? nullptr : &g.layers.at(node.layer);
    if (spec && spec->forms.size() > 1) {
      node.type = chosen_form(*spec, node.label, out.h, out.w, o);
      if (!op_kind(node.type).needs_workspace()) node.workspace = -1;  // its tensor is then never planned
    }
    if (node.workspace >= 0) {
      // Scratch for the node's output size (the op's workspace, counted as written once and read once).
      const std::size_t ws = op_kind(node.type).workspace_floats(*spec, out.h, out.w, o.compute_units);
      if (ws > std::size_t(INT_MAX)) throw Error(ErrorCode::InvalidArgument, node.label + ": workspace too large");
      g.tensors[node.workspace].c = int(ws);
      node.bytes += 2 * ws * sizeof(float);
    }
    for (int t : node.inputs) node.bytes += g.tensors[t].bytes();
    node.bytes += out.bytes();
    if (spec) {
      std::size_t w = 1;
      for (long long d : weight_shape(*spec)) w *= std::size_t(d);
      node.bytes += (w + spec->cout) * sizeof(float);
    }
    node.flops = op_kind(node.type).flops(g, node);
    node.performed_flops = op_kind(node.type).performed_flops(g, node);
    node.performed_kernel = op_kind(node.type).performed_kernel();
    g.nodes.push_back(std::move(node));
  }
  g.disparity = n.disparity, g.confidence = n.confidence;
  if (g.disparity >= 0) g.tensors[g.disparity].is_output = true;
  if (g.confidence >= 0) g.tensors[g.confidence].is_output = true;
  if (o.keep_intermediates || o.part == NetworkPart::Features) {  // the features part's outputs are its features
    g.named_outputs = n.named_outputs;
    for (const auto& [name, t] : g.named_outputs) g.tensors[t].is_output = true;
  }
  return g;
}

OpType chosen_form(const LayerSpec& spec, const std::string& label, int h, int w, const GraphOptions& o) {
  if (const auto it = o.layer_forms.find(label); it != o.layer_forms.end()) return it->second;
  for (std::size_t i = 1; i < spec.forms.size(); ++i) {
    const OpKind& f = op_kind(spec.forms[i]);
    if (!f.runs_on(!o.gpu_class)) continue;
    const auto tuned = o.tuned_forms.find(f.tile_key(spec));
    if (tuned != o.tuned_forms.end() ? tuned->second : f.chosen(spec, h, w)) return f.type();
  }
  return spec.forms.front();
}

std::map<std::string, LayerSpec> architecture_layers(Architecture a, bool half_storage) {
  GraphOptions o;
  o.half_storage = half_storage;
  return network(a, o).layers;
}

std::vector<std::pair<std::string, std::vector<long long>>> expected_tensors(Architecture a) {
  std::vector<std::pair<std::string, std::vector<long long>>> out;
  for (const auto& [path, s] : architecture_layers(a)) {
    out.push_back({s.weight_key, weight_shape(s)});
    if (!s.bn_prefix.empty())
      for (const char* p : {".weight", ".bias", ".running_mean", ".running_var"})
        out.push_back({s.bn_prefix + p, {s.cout}});
  }
  return out;
}

}  // namespace psmnet::model
