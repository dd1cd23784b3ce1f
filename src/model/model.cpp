// psmnet::Model: the checkpoint turned into op objects (weights on the device), a plan per input size
// (graph + arena offsets + arena buffer), and the executor that walks the graph's ops in order.
#include <chrono>
#include <cmath>
#include <map>
#include <set>
#include <memory>
#include <tuple>

#include "cl/runtime.hpp"
#include "checkpoint/checkpoint.hpp"
#include "graph/planner.hpp"
#include "model/architecture.hpp"
#include "model/fit.hpp"
#include "model/tile_cache.hpp"
#include "model/tune.hpp"
#include "model/weights.hpp"
#include "ops/avg_pool.hpp"
#include "ops/conv2d.hpp"
#include "ops/conv2d_winograd.hpp"
#include "ops/conv3d.hpp"
#include "ops/deconv3d.hpp"
#include "ops/disparity_regression.hpp"
#include "ops/preprocess.hpp"
#include "ops/upsample_bilinear.hpp"
#include "psmnet/psmnet.hpp"

namespace psmnet {

using graph::OpType;

namespace {

model::Arch to_arch(Architecture a) {
  return a == Architecture::Basic ? model::Arch::Basic : model::Arch::StackHourglass;
}
Architecture from_arch(model::Arch a) {
  return a == model::Arch::Basic ? Architecture::Basic : Architecture::StackHourglass;
}

DeviceDescription describe(const ocl::DeviceInfo& i) {
  DeviceDescription d;
  d.index = i.index, d.platform = i.platform, d.name = i.name, d.type = i.type;
  d.global_mem_bytes = i.global_mem_bytes, d.max_alloc_bytes = i.max_alloc_bytes;
  return d;
}

std::size_t plan_alignment(const ocl::DeviceInfo& info) { return std::max<std::size_t>(info.base_addr_align_bytes, 128); }

model::DeviceLimits limits_of(const ocl::DeviceInfo& info) {
  model::DeviceLimits l;
  l.name = info.name, l.global_mem_bytes = info.global_mem_bytes, l.max_alloc_bytes = info.max_alloc_bytes;
  l.alignment = plan_alignment(info);
  return l;
}

std::size_t images_bytes(int h, int w) { return 2 * std::size_t(h) * std::size_t(w) * 3; }

// One input size: the graph, its memory plan, the arena and the views of every tensor in it.
struct Plan {
  graph::Graph graph;
  graph::MemoryPlan memory;
  cl::Buffer arena;
  cl::Buffer images[2];  // raw 8-bit BGR input images
  std::vector<TensorView> views;
};

}  // namespace

const char* architecture_name(Architecture a) {
  switch (a) {
    case Architecture::Auto: return "auto";
    case Architecture::StackHourglass: return "stackhourglass";
    case Architecture::Basic: return "basic";
  }
  return "?";
}

std::vector<DeviceDescription> list_devices() {
  std::vector<DeviceDescription> out;
  for (auto& d : ocl::list_devices()) out.push_back(describe(d));
  return out;
}

MemoryReport plan_memory(Architecture architecture, int height, int width, int max_disparity, const std::string& device) {
  if (architecture == Architecture::Auto) architecture = Architecture::StackHourglass;
  model::GraphOptions o;
  o.height = height, o.width = width, o.max_disparity = max_disparity;
  graph::Graph g = model::build_graph(to_arch(architecture), o);
  std::size_t align = 128;
  bool have_device = false;
  model::DeviceLimits limits;
  if (!device.empty() || !ocl::list_devices().empty()) {
    ocl::Runtime rt(device);
    align = plan_alignment(rt.info());
    limits = limits_of(rt.info());
    have_device = true;
  }
  graph::MemoryPlan p = graph::plan_memory(g, align);
  MemoryReport r;
  r.arena_bytes = p.arena_bytes, r.lower_bound_bytes = p.lower_bound_bytes, r.unshared_bytes = p.unshared_bytes;
  for (const auto& [key, spec] : g.layers) {
    std::size_t n = 1;
    for (long long d : spec.weight_shape()) n *= std::size_t(d);
    if (spec.winograd) n = n / 9 * 36;  // U = G g G^T: 6x6 per 3x3 kernel
    r.weights_bytes += (n + std::size_t(spec.cout)) * sizeof(float);
  }
  if (have_device) {
    r.device_name = limits.name;
    model::MemoryNeed need{r.arena_bytes, r.weights_bytes, images_bytes(height, width)};
    r.fit_problem = model::fit_problem(to_arch(architecture), o, need, limits);
    r.fits_device = r.fit_problem.empty();
  }
  return r;
}

struct Model::Impl {
  ocl::Runtime rt;
  model::Arch arch;
  std::map<std::string, std::unique_ptr<ops::Conv2d>> conv2d;
  std::map<std::string, std::unique_ptr<ops::Conv2dWinograd>> winograd;  // layers with LayerSpec::winograd
  std::map<std::string, std::unique_ptr<ops::Conv3d>> conv3d;
  std::map<std::string, std::unique_ptr<ops::Deconv3d>> deconv3d;
  std::map<int, std::unique_ptr<ops::AvgPool2d>> pools;
  std::unique_ptr<ops::Preprocess> preprocess;
  std::unique_ptr<ops::UpsampleBilinear> upsample[2];          // [align_corners]
  std::unique_ptr<ops::DisparityRegression> regression[2];     // [align_corners]
  std::size_t weights_bytes = 0;
  std::map<std::tuple<int, int, int, bool, bool, bool>, std::unique_ptr<Plan>> plans;
  std::vector<LayerProfile> profile;  // of the last run, when profiling
  std::string tile_cache_path;
  int tuned_classes = 0;
  std::string broken;  // the first OpenCL failure while running; once set, the Model refuses work
  static constexpr std::size_t kMaxCachedPlans = 2;

  Impl(const std::string& path, const ModelOptions& o) : rt(o.device, o.profiling) {
    Checkpoint ckpt = load_checkpoint(path);
    model::Arch requested = to_arch(o.architecture);
    arch = model::check_checkpoint(ckpt, path, o.architecture == Architecture::Auto ? nullptr : &requested);
    model::GraphOptions go;
    go.height = go.width = 256, go.max_disparity = 64;
    const std::string cache_path = o.tile_cache == "none" ? "" : o.tile_cache.empty() ? model::default_tile_cache_path() : o.tile_cache;
    const model::TileCache tiles = model::TileCache::load(cache_path, rt.info());
    if (!tiles.empty()) tile_cache_path = cache_path;
    std::set<std::string> tuned;
    for (const auto& [key, spec] : model::build_graph(arch, go).layers) {
      model::FoldedLayer f = model::fold_batchnorm(ckpt, spec);
      model::check_folded(f, spec, path);
      const std::string tile_key = model::layer_tile_key(spec);
      const bool cached = !spec.winograd && tiles.find(tile_key) != nullptr;
      if (cached) tuned.insert(tile_key);
      // A cached tile the op refuses names the cache file.
      auto from_cache = [&](auto apply) {
        try {
          apply();
        } catch (const Error& e) {
          throw Error(ErrorCode::InvalidArgument, "tile cache '" + cache_path + "', layer '" + tile_key + "': " + e.what());
        }
      };
      switch (spec.type) {
        case OpType::Conv2d: {
          ops::Conv2dSpec s;
          s.cin = spec.cin, s.cout = spec.cout, s.kernel = spec.kernel, s.stride = spec.stride;
          s.dilation = spec.dilation, s.pad = spec.pad, s.relu = spec.relu;
          if (spec.winograd) {  // only the Winograd form is ever run for this layer
            auto op = std::make_unique<ops::Conv2dWinograd>(rt, s, f.weights, f.bias);
            weights_bytes += op->weight_bytes();
            winograd[key] = std::move(op);
            break;
          }
          std::unique_ptr<ops::Conv2d> op;
          from_cache([&] { op = std::make_unique<ops::Conv2d>(rt, s, f.weights, f.bias, tiles.conv2d(tile_key, {})); });
          weights_bytes += op->weight_bytes();
          conv2d[key] = std::move(op);
          break;
        }
        case OpType::Conv3d:
        case OpType::CostVolumeConv3d: {
          ops::Conv3dSpec s;
          s.cin = spec.cin, s.cout = spec.cout, s.stride = spec.stride, s.relu = spec.relu;
          auto op = std::make_unique<ops::Conv3d>(rt, s, f.weights, f.bias);
          if (cached) from_cache([&] { op->set_tiles(rt, tiles.conv3d(tile_key, op->tiles())); });
          weights_bytes += op->weight_bytes();
          conv3d[key] = std::move(op);
          break;
        }
        case OpType::Deconv3d: {
          ops::Deconv3dSpec s;
          s.cin = spec.cin, s.cout = spec.cout, s.relu = spec.relu;
          auto op = std::make_unique<ops::Deconv3d>(rt, s, f.weights, f.bias);
          if (cached) from_cache([&] { op->set_tiles(rt, tiles.deconv3d(tile_key, op->tiles())); });
          weights_bytes += op->weight_bytes();
          deconv3d[key] = std::move(op);
          break;
        }
        default:
          break;
      }
    }
    tuned_classes = int(tuned.size());
    preprocess = std::make_unique<ops::Preprocess>(rt);
    for (int ac = 0; ac < 2; ++ac) {
      upsample[ac] = std::make_unique<ops::UpsampleBilinear>(rt, ac == 1);
      regression[ac] = std::make_unique<ops::DisparityRegression>(rt, ac == 1);
    }
    for (int k : {8, 16, 32, 64}) pools[k] = std::make_unique<ops::AvgPool2d>(rt, k);
  }

  Plan& plan(int h, int w, const InferOptions& o, bool keep, bool confidence = false) {
    auto key = std::make_tuple(h, w, o.max_disparity, o.align_corners, keep, confidence);
    auto it = plans.find(key);
    if (it != plans.end()) return *it->second;
    auto p = std::make_unique<Plan>();
    model::GraphOptions go;
    go.height = h, go.width = w, go.max_disparity = o.max_disparity, go.align_corners = o.align_corners;
    go.keep_intermediates = keep;
    go.confidence = confidence;
    p->graph = model::build_graph(arch, go);
    p->memory = graph::plan_memory(p->graph, plan_alignment(rt.info()));
    // Before any allocation: does it fit the device at all (one line with what would fit if not)?
    const model::MemoryNeed need{p->memory.arena_bytes, weights_bytes, images_bytes(h, w)};
    model::require_fit(arch, go, need, limits_of(rt.info()));
    // Plans of other sizes keep their arenas; drop them when they and this one do not fit together, and
    // keep at most kMaxCachedPlans (on a CPU device "device memory" is the host's RAM).
    std::size_t cached = 0;
    for (const auto& [k, q] : plans) cached += q->memory.arena_bytes + images_bytes(q->graph.height, q->graph.width);
    if (need.total() + cached > rt.info().global_mem_bytes || plans.size() >= kMaxCachedPlans) plans.clear();
    p->arena = rt.alloc(p->memory.arena_bytes);
    for (auto& img : p->images) img = rt.alloc(std::size_t(h) * w * 3, CL_MEM_READ_ONLY);
    for (std::size_t t = 0; t < p->graph.tensors.size(); ++t) {
      const auto& ti = p->graph.tensors[t];
      p->views.push_back(TensorView{&p->arena, int(p->memory.offsets[t] / sizeof(float)), ti.c, ti.d, ti.h, ti.w});
    }
    return *plans.emplace(key, std::move(p)).first->second;
  }

  // Float RGB input (CV_32FC3, already x / 255): the preprocessed 3 x Hp x Wp tensor computed here with
  // the same float operations as the device table ((x - mean[c]) / std[c], zero padding at the top and
  // the right), then uploaded into the image tensor's place in the arena.
  void upload_float_image(const graph::Graph& g, const cv::Mat& rgb, const TensorView& out) {
    const int hp = g.padded_height, wp = g.padded_width;
    std::vector<float> t(std::size_t(3) * hp * wp, 0.0f);
    for (int y = 0; y < g.height; ++y) {
      const float* row = rgb.ptr<float>(y);
      for (int x = 0; x < g.width; ++x)
        for (int c = 0; c < 3; ++c)
          t[(std::size_t(c) * hp + y + g.top_pad) * wp + x] =
              (row[3 * x + c] - ops::Preprocess::kMean[c]) / ops::Preprocess::kStd[c];
    }
    rt.write(*out.buffer, std::size_t(out.offset) * sizeof(float), t.size() * sizeof(float), t.data());
  }

  void check_usable() const {
    if (!broken.empty())
      throw Error(ErrorCode::OpenCL, "this Model is unusable after an earlier OpenCL failure (" + broken +
                                         "); create a new Model");
  }

  // Runs f (enqueues, clFinish, reads of one inference). An Error(OpenCL) leaves the queue in an unknown
  // state: remember it, so later calls refuse instead of reading garbage or failing obscurely.
  template <typename F>
  void guarded(F f) {
    try {
      f();
    } catch (const Error& e) {
      if (e.code() == ErrorCode::OpenCL) {
        broken = e.what();
        queue_drain();
      }
      throw;
    }
  }

  // Best effort: wait for what is already enqueued so no kernel still runs on buffers being freed.
  void queue_drain() noexcept { (void)rt.queue().finish(); }

  void run(Plan& p, const cv::Mat& left, const cv::Mat& right) {
    const graph::Graph& g = p.graph;
    const bool is_float = left.type() == CV_32FC3;
    if (!is_float) {
      rt.write(p.images[0], 0, std::size_t(g.height) * g.width * 3, left.data);
      rt.write(p.images[1], 0, std::size_t(g.height) * g.width * 3, right.data);
    }
    const bool ac = g.align_corners;
    for (const graph::Node& n : g.nodes) {
      const TensorView& out = p.views[n.output];
      auto in = [&](std::size_t i) -> const TensorView& { return p.views[n.inputs.at(i)]; };
      const TensorView* residual = n.inputs.size() > 1 ? &p.views[n.inputs[1]] : nullptr;
      switch (n.type) {
        case OpType::Preprocess:
          if (is_float)
            upload_float_image(g, n.param == 0 ? left : right, out);
          else
            preprocess->run(rt, p.images[n.param], g.height, g.width, out, n.label);
          break;
        case OpType::Conv2d:
          conv2d.at(n.layer)->run(rt, in(0), out, residual, n.label);
          break;
        case OpType::Conv2dWinograd:
          winograd.at(n.layer)->run(rt, in(0), out, residual, p.views.at(n.workspace), n.label);
          break;
        case OpType::AvgPool:
          pools.at(n.param)->run(rt, in(0), out, n.label);
          break;
        case OpType::Upsample:
          upsample[ac]->run(rt, in(0), out, n.label);
          break;
        case OpType::CostVolumeConv3d:
          conv3d.at(n.layer)->run_cost_volume(rt, in(0), in(1), n.param, out, n.label);
          break;
        case OpType::Conv3d:
          conv3d.at(n.layer)->run(rt, in(0), out, residual, n.label);
          break;
        case OpType::Deconv3d:
          deconv3d.at(n.layer)->run(rt, in(0), out, residual, n.label);
          break;
        case OpType::Regression:
          regression[ac]->run(rt, in(0), n.param, g.top_pad, out, g.confidence >= 0 ? &p.views[g.confidence] : nullptr,
                              n.label);
          break;
      }
    }
    try {
      rt.finish();
    } catch (const Error& e) {
      // The in-order queue reports a failed kernel here without saying which: name the inference.
      throw Error(e.code(), std::string(e.what()) + " after enqueueing the " + std::to_string(g.nodes.size()) +
                                " ops of a " + std::to_string(g.width) + "x" + std::to_string(g.height) +
                                " inference (one of them failed on the device)");
    }
    if (rt.profiling()) collect_profile(g);
  }

  // Device time per graph node from the profiling events of the run just finished (labels are unique).
  void collect_profile(const graph::Graph& g) {
    std::map<std::string, double> seconds;
    for (const auto& k : rt.take_profile()) seconds[k.label] += k.seconds();
    profile.clear();
    for (const graph::Node& n : g.nodes)
      profile.push_back({n.label, graph::op_name(n.type), seconds[n.label], n.flops, n.bytes});
  }

  static void check_pair(const cv::Mat& left, const cv::Mat& right) {
    for (const cv::Mat* m : {&left, &right})
      if (m->empty())
        throw Error(ErrorCode::InvalidArgument, std::string(m == &left ? "left" : "right") +
                                                    " image is empty (cv::imread gives an empty Mat for a missing or unreadable file)");
    for (const cv::Mat* m : {&left, &right})
      if (m->type() != CV_8UC3 && m->type() != CV_32FC3)
        throw Error(ErrorCode::InvalidArgument,
                    "images must be 8-bit 3-channel BGR (as cv::imread gives) or float 3-channel RGB in [0, 1]");
    if (left.type() != right.type())
      throw Error(ErrorCode::InvalidArgument, "left and right images differ in type (one 8-bit BGR, one float RGB)");
    if (left.size() != right.size())
      throw Error(ErrorCode::InvalidArgument, "left and right images differ in size: " + std::to_string(left.cols) + "x" +
                                                  std::to_string(left.rows) + " vs " + std::to_string(right.cols) + "x" +
                                                  std::to_string(right.rows));
    if (left.type() == CV_32FC3) {
      check_finite(left, "left");
      check_finite(right, "right");
    }
  }

  // A NaN or an infinity would spread through every convolution around it and come out as a NaN disparity
  // with no error, so a float image holding one is refused here, before anything is enqueued. Finite
  // values outside [0, 1] are taken as they are.
  static void check_finite(const cv::Mat& m, const char* which) {
    for (int y = 0; y < m.rows; ++y) {
      const float* row = m.ptr<float>(y);
      for (int i = 0; i < m.cols * 3; ++i) {
        if (std::isfinite(row[i])) continue;
        const char* what = std::isnan(row[i]) ? "NaN" : row[i] > 0 ? "+Inf" : "-Inf";
        throw Error(ErrorCode::InvalidArgument, std::string(which) + " image holds " + what + " at (x, y) = (" +
                                                    std::to_string(i / 3) + ", " + std::to_string(y) + "), channel " +
                                                    std::to_string(i % 3) + "; float images must be finite");
      }
    }
  }

  std::vector<float> read(const TensorView& v) {
    std::vector<float> out(v.elements());
    rt.read(*v.buffer, std::size_t(v.offset) * sizeof(float), v.bytes(), out.data());
    return out;
  }

  cv::Mat infer(const cv::Mat& left_in, const cv::Mat& right_in, const InferOptions& o,
                std::map<std::string, std::vector<float>>* intermediates, cv::Mat* confidence = nullptr) {
    check_usable();
    check_pair(left_in, right_in);
    model::GraphOptions go;
    go.height = left_in.rows, go.width = left_in.cols, go.max_disparity = o.max_disparity;
    model::validate_size(arch, go);
    cv::Mat left = left_in.isContinuous() ? left_in : left_in.clone();
    cv::Mat right = right_in.isContinuous() ? right_in : right_in.clone();
    Plan& p = plan(left.rows, left.cols, o, intermediates != nullptr, confidence != nullptr);
    cv::Mat disp(left.rows, left.cols, CV_32F);
    guarded([&] {
      run(p, left, right);
      rt.read(p.arena, p.memory.offsets[p.graph.disparity], disp.total() * sizeof(float), disp.data);
      if (confidence) {
        cv::Mat conf(left.rows, left.cols, CV_32F);
        rt.read(p.arena, p.memory.offsets[p.graph.confidence], conf.total() * sizeof(float), conf.data);
        *confidence = conf;
      }
      if (intermediates) {
        for (std::size_t t = 0; t < p.graph.tensors.size(); ++t) {
          const auto& ti = p.graph.tensors[t];
          if (!ti.is_output || int(t) == p.graph.disparity || int(t) == p.graph.confidence) continue;
          std::string name = ti.name == "left.feature_extraction.lastconv.2" ? "feat_left"
                             : ti.name == "right.feature_extraction.lastconv.2" ? "feat_right" : "cost_final";
          (*intermediates)[name] = read(p.views[t]);
        }
      }
    });
    return disp;
  }
};

Model::Model(const std::string& checkpoint_path, const ModelOptions& options)
    : impl_(std::make_unique<Impl>(checkpoint_path, options)) {}
Model::~Model() = default;
Model::Model(Model&&) noexcept = default;
Model& Model::operator=(Model&&) noexcept = default;

Architecture Model::architecture() const { return from_arch(impl_->arch); }
DeviceDescription Model::device() const { return describe(impl_->rt.info()); }
double Model::kernel_build_seconds() const { return impl_->rt.build_seconds(); }
std::vector<LayerProfile> Model::last_profile() const { return impl_->profile; }
std::string Model::tile_cache_path() const { return impl_->tile_cache_path; }
int Model::tuned_layer_classes() const { return impl_->tuned_classes; }

TuneReport tune(const TuneOptions& o, const std::function<void(const TunedLayerClass&)>& on_layer) {
  ocl::Runtime rt(o.device, /*profiling=*/true);
  model::GraphOptions go;
  go.height = o.height, go.width = o.width, go.max_disparity = o.max_disparity;
  const model::Arch arch = to_arch(o.architecture == Architecture::Auto ? Architecture::StackHourglass : o.architecture);
  TuneReport report;
  report.device_name = rt.info().name;
  report.cache_path = o.cache_path.empty() ? model::default_tile_cache_path() : o.cache_path;
  if (report.cache_path.empty()) throw Error(ErrorCode::InvalidArgument, "no tile cache path: give one (--cache) or set HOME");
  // Refuse a broken cache before minutes of timing, not after; keep this device's other classes.
  std::map<std::string, nlohmann::json> entries = model::TileCache::load(report.cache_path, rt.info()).entries();
  model::tune_tiles(rt, arch, go, [&](const model::TunedTiles& t) {
    TunedLayerClass c;
    c.key = t.key, c.example = t.example, c.candidates = t.candidates;
    c.best_ms = t.best_ms, c.default_ms = t.default_ms;
    c.best_tiles = model::describe_tiles(t.best);
    c.default_tiles = model::describe_tiles(t.default_tiles);
    entries[t.key] = t.best;
    report.layers.push_back(c);
    if (on_layer) on_layer(c);
  }, o.only);
  model::TileCache::store(report.cache_path, rt.info(), entries);
  return report;
}

MemoryReport Model::memory(int height, int width, const InferOptions& options) {
  impl_->check_usable();
  Plan& p = impl_->plan(height, width, options, false);
  MemoryReport r;
  r.arena_bytes = p.memory.arena_bytes, r.lower_bound_bytes = p.memory.lower_bound_bytes;
  r.unshared_bytes = p.memory.unshared_bytes, r.weights_bytes = impl_->weights_bytes;
  r.device_name = impl_->rt.info().name;  // plan() refused it otherwise
  return r;
}

cv::Mat Model::infer(const cv::Mat& left, const cv::Mat& right, const InferOptions& options) {
  return impl_->infer(left, right, options, nullptr);
}

InferResult Model::infer_full(const cv::Mat& left, const cv::Mat& right, const InferOptions& options) {
  InferResult r;
  r.disparity = impl_->infer(left, right, options, nullptr, &r.confidence);
  return r;
}

cv::Mat Model::infer_with_intermediates(const cv::Mat& left, const cv::Mat& right, const InferOptions& options,
                                        std::map<std::string, std::vector<float>>& intermediates) {
  return impl_->infer(left, right, options, &intermediates);
}

}  // namespace psmnet
