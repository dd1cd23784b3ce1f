// psmnet::Model, the public facade: loading (model/loader), a plan per input size (model/plan_cache)
// and one inference on it (model/executor); plan_memory, list_devices and tune beside it.
#include <map>
#include <cstdint>
#include <memory>

#include "cl/runtime.hpp"
#include "graph/planner.hpp"
#include "model/architecture.hpp"
#include "model/bands.hpp"
#include "model/executor.hpp"
#include "model/fit.hpp"
#include "model/forms.hpp"
#include "model/loader.hpp"
#include "model/plan_cache.hpp"
#include "model/tile_cache.hpp"
#include "model/tune.hpp"
#include "psmnet/psmnet.hpp"

namespace psmnet {

namespace {

DeviceDescription describe(const ocl::DeviceInfo& i) {
  DeviceDescription d;
  d.index = i.index, d.platform = i.platform, d.name = i.name, d.type = i.type;
  d.global_mem_bytes = i.global_mem_bytes, d.max_alloc_bytes = i.max_alloc_bytes;
  d.is_default = i.is_default;
  d.device_class = i.is_cpu ? "cpu" : "gpu";
  d.class_forced = i.class_forced;
  return d;
}

model::GraphOptions graph_options(int h, int w, const InferOptions& o, Precision precision,
                                  const model::LoadedModel& loaded) {
  model::GraphOptions go;
  go.tuned_forms = loaded.tuned_forms;
  go.height = h, go.width = w, go.max_disparity = o.max_disparity, go.align_corners = o.align_corners;
  go.half_storage = precision == Precision::Fp16Storage;
  go.gpu_class = loaded.gpu_class;
  go.compute_units = loaded.compute_units;
  return go;
}

// The execution part of a MemoryReport (whole or banded) from choose_execution: an input that does not
// fit whole but runs in bands fits the device (fits_whole says the rest).
void describe_execution(const model::ExecutionPlan& e, MemoryReport& r) {
  r.budget_bytes = e.budget_bytes;
  r.execution = e.problem.empty() ? e.summary : "does not run";
  r.total_bytes = e.total_bytes();
  r.compute_ratio = e.compute_ratio;
  r.fits_whole = e.whole_fits;
  if (!e.banded) return;
  r.bands = int(e.layout.bands.size());
  r.band_rows = e.layout.stride, r.halo_rows = e.layout.radius, r.window_rows = e.layout.window;
  r.features_arena_bytes = e.features_arena_bytes, r.band_arena_bytes = e.band_arena_bytes;
  r.fit_problem = e.problem;
  r.fits_device = e.problem.empty();
}

// A budget or a band height: only the plan about to run may hold device memory (choose_execution refuses
// a band height below its minimum, negatives too).
bool budgeted(std::size_t max_memory_bytes, int band_rows) { return max_memory_bytes > 0 || band_rows != 0; }

}  // namespace

std::size_t parse_memory_size(const std::string& text) { return model::parse_memory_size(text); }

const char* architecture_name(Architecture a) {
  switch (a) {
    case Architecture::Auto: return "auto";
    case Architecture::StackHourglass: return "stackhourglass";
    case Architecture::Basic: return "basic";
  }
  return "?";
}

Architecture parse_architecture(const std::string& name) {
  for (Architecture a : {Architecture::Auto, Architecture::StackHourglass, Architecture::Basic})
    if (name == architecture_name(a)) return a;
  throw Error(ErrorCode::InvalidArgument,
              "architecture must be \"auto\", \"stackhourglass\" or \"basic\", got \"" + name + "\"");
}

std::vector<std::string> architecture_names(bool with_auto) {
  std::vector<std::string> names;
  for (Architecture a : {Architecture::Auto, Architecture::StackHourglass, Architecture::Basic})
    if (with_auto || a != Architecture::Auto) names.push_back(architecture_name(a));
  return names;
}

const char* precision_name(Precision p) { return p == Precision::Fp16Storage ? "fp16-storage" : "fp32"; }

Precision parse_precision(const std::string& name) {
  for (Precision p : {Precision::Fp32, Precision::Fp16Storage})
    if (name == precision_name(p)) return p;
  throw Error(ErrorCode::InvalidArgument, "precision must be \"fp32\" or \"fp16-storage\", got \"" + name + "\"");
}

DeviceListing discover_devices() {
  ocl::DeviceDiscovery found = ocl::discover_devices();
  DeviceListing out;
  for (auto& d : found.devices) out.devices.push_back(describe(d));
  out.notes = std::move(found.notes);
  return out;
}

std::vector<DeviceDescription> list_devices() { return discover_devices().devices; }

void check_input_size(Architecture architecture, int height, int width, int max_disparity) {
  model::GraphOptions go;
  go.height = height > 0 ? height : 256;
  go.width = width > 0 ? width : 256;
  go.max_disparity = max_disparity;
  model::validate_size(architecture == Architecture::Auto ? Architecture::Basic : architecture, go);
}

MemoryReport plan_memory(Architecture architecture, int height, int width, int max_disparity, const std::string& device,
                         Precision precision, std::size_t max_memory_bytes, int band_rows) {
  if (architecture == Architecture::Auto) architecture = Architecture::StackHourglass;
  model::GraphOptions o;
  o.height = height, o.width = width, o.max_disparity = max_disparity;
  o.half_storage = precision == Precision::Fp16Storage;
  model::validate_size(architecture, o);
  std::unique_ptr<ocl::Runtime> rt;
  if (!device.empty() || !ocl::list_devices().empty()) rt = std::make_unique<ocl::Runtime>(device);
  // Without a device: the plan and weights of a CPU device's defaults.
  ocl::DeviceInfo info;
  info.is_cpu = true;
  if (rt) info = rt->info();
  o.gpu_class = !info.is_cpu;
  o.compute_units = info.compute_units;
  MemoryReport r;
  // The weights do not depend on the input size: counted on a 256x256 graph, which always builds.
  model::GraphOptions small = o;
  small.height = small.width = 256;
  for (const auto& [key, spec] : model::build_graph(architecture, small).layers)
    r.weights_bytes += model::layer_weight_bytes(info, spec);
  model::DeviceLimits limits;
  if (rt) {
    limits = model::limits_of(info);
  } else {
    limits.global_mem_bytes = limits.max_alloc_bytes = SIZE_MAX;  // only the kernels' indexing limits
    limits.name = "any device";
  }
  const model::DevicePlan p = model::plan_for_device(architecture, o, r.weights_bytes, limits);
  const model::ExecutionPlan e =
      model::choose_execution(architecture, o, r.weights_bytes, limits, {max_memory_bytes, band_rows});
  // No device to report against: an input beyond the kernels' indexing, even in bands, is an error of the input.
  if (!rt && !e.problem.empty()) throw Error(ErrorCode::InvalidArgument, e.problem);
  r.arena_bytes = p.memory.arena_bytes, r.lower_bound_bytes = p.memory.lower_bound_bytes;
  r.unshared_bytes = p.memory.unshared_bytes;
  if (rt) {
    r.device_name = info.name;
    r.fit_problem = p.fit_problem;
    r.fits_device = r.fit_problem.empty();
  }
  describe_execution(e, r);
  return r;
}

struct Model::Impl {
  ocl::Runtime rt;
  model::LoadedModel loaded;
  model::PlanCache plans;
  std::vector<LayerProfile> profile;  // of the last run, when profiling
  std::function<void(int, int)> on_band;  // ModelOptions::on_band
  std::string broken;  // the first OpenCL failure while running; once set, the Model refuses work

  static model::LoadedModel load(ocl::Runtime& rt, const std::string& path, const ModelOptions& o, bool reverse) {
    const Architecture requested = o.architecture;
    return model::load_model(rt, path, o.architecture == Architecture::Auto ? nullptr : &requested, o.tile_cache,
                             reverse, o.precision == Precision::Fp16Storage);
  }

  Precision precision;
  // reverse: build the layers' programs last to first (warm_kernel_cache, beside a Model going forward).
  Impl(const std::string& path, const ModelOptions& o, bool reverse = false)
      : rt(runtime(o)), loaded(load(rt, path, o, reverse)), on_band(o.on_band), precision(o.precision) {}

  static ocl::Runtime runtime(const ModelOptions& o) {
    ocl::Runtime r(o.device, o.profiling);
    if (o.on_cold_build) r.on_cold_build(o.on_cold_build);
    if (o.compile_share.claim) r.share_compiles(o.compile_share);
    return r;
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
        (void)rt.queue().finish();  // best effort: no kernel may still run on buffers being freed
      }
      throw;
    }
  }

  cv::Mat infer(const cv::Mat& left_in, const cv::Mat& right_in, const InferOptions& o,
                std::map<std::string, std::vector<float>>* intermediates, cv::Mat* confidence = nullptr) {
    check_usable();
    model::check_pair(left_in, right_in);
    model::GraphOptions go = graph_options(left_in.rows, left_in.cols, o, precision, loaded);
    model::validate_size(loaded.arch, go);
    go.keep_intermediates = intermediates != nullptr;
    go.confidence = confidence != nullptr;
    cv::Mat left = left_in.isContinuous() ? left_in : left_in.clone();
    cv::Mat right = right_in.isContinuous() ? right_in : right_in.clone();
    // A size already planned whole runs as before; else whole when it fits (the device and the budget),
    // in bands when not.
    const bool limited = budgeted(o.max_memory_bytes, o.band_rows);
    if (limited || !plans.contains(go)) {
      const model::DeviceLimits limits = model::limits_of(rt.info());
      const model::ExecutionPlan e =
          model::choose_execution(loaded.arch, go, loaded.weights_bytes, limits, {o.max_memory_bytes, o.band_rows});
      if (!e.problem.empty()) throw Error(ErrorCode::Device, e.problem);
      if (e.banded) {
        if (intermediates && o.band_rows != 0)
          throw Error(ErrorCode::InvalidArgument, "a banded inference has no whole-image intermediates (cost_final)");
        if (intermediates)  // they need the whole image: its own verdict
          throw Error(ErrorCode::Device, model::plan_for_device(loaded.arch, go, loaded.weights_bytes, limits).fit_problem +
                                             " (intermediates need the whole image; an inference would run: " +
                                             e.summary + ")");
        cv::Mat disp;
        guarded([&] {
          disp = model::run_banded(rt, plans, loaded, e, left, right, confidence, rt.profiling() ? &profile : nullptr,
                                   on_band);
        });
        return disp;
      }
      // Whole within the budget: no other plan may hold device memory beside it.
      if (limited) plans.clear(&go);
    }
    model::Plan& p = plans.get(rt, loaded.arch, go, loaded.weights_bytes, loaded.layers, loaded.node_tiles);
    cv::Mat disp;
    guarded([&] {
      model::execute(rt, p, left, right);
      if (rt.profiling()) profile = model::collect_profile(rt, p.graph);
      disp = model::read_outputs(rt, p, confidence, intermediates);
    });
    return disp;
  }
};

Model::Model(const std::string& checkpoint_path, const ModelOptions& options)
    : impl_(std::make_unique<Impl>(checkpoint_path, options)) {}
Model::~Model() = default;
Model::Model(Model&&) noexcept = default;
Model& Model::operator=(Model&&) noexcept = default;

Architecture Model::architecture() const { return impl_->loaded.arch; }
DeviceDescription Model::device() const { return describe(impl_->rt.info()); }
double Model::kernel_build_seconds() const { return impl_->rt.build_seconds(); }
std::vector<LayerProfile> Model::last_profile() const { return impl_->profile; }
std::string Model::tile_cache_path() const { return impl_->loaded.tile_cache_path; }
std::string Model::tile_cache_note() const { return impl_->loaded.tile_cache_note; }
int Model::tuned_layer_classes() const { return impl_->loaded.tuned_classes; }
std::string Model::tile_database_entry() const { return impl_->loaded.tile_database_entry; }
int Model::database_layer_classes() const { return impl_->loaded.database_classes; }

TuneReport tune(const TuneOptions& o, const std::function<void(const TunedLayerClass&)>& on_layer) {
  ocl::Runtime rt(o.device, /*profiling=*/true);
  model::GraphOptions go;
  go.height = o.height, go.width = o.width, go.max_disparity = o.max_disparity;
  go.gpu_class = !rt.info().is_cpu;
  go.compute_units = rt.info().compute_units;
  const Architecture arch = o.architecture == Architecture::Auto ? Architecture::StackHourglass : o.architecture;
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
    c.skipped = t.skipped;
    c.best_tiles = model::describe_tiles(t.best);
    c.default_tiles = model::describe_tiles(t.default_tiles);
    entries[t.key] = t.best;
    report.layers.push_back(c);
    if (on_layer) on_layer(c);
  }, model::TuneScope{o.only, o.build_only});
  if (!o.build_only) model::TileCache::store(report.cache_path, rt.info(), entries);
  return report;
}

void Model::warm_kernel_cache(const std::string& checkpoint_path, const ModelOptions& options, int height, int width,
                       const InferOptions& infer) {
  // Every program this process built came from the driver's cache: the cache is warm, nothing to do.
  bool cold = false;
  ModelOptions o = options;
  o.on_cold_build = [&cold, user = options.on_cold_build] {
    cold = true;
    if (user) user();
  };
  Impl m(checkpoint_path, o, /*reverse=*/true);
  if (!cold) return;
  model::GraphOptions go = graph_options(height, width, infer, options.precision, m.loaded);
  model::validate_size(m.loaded.arch, go);
  model::Plan& p =
      m.plans.get(m.rt, m.loaded.arch, go, m.loaded.weights_bytes, m.loaded.layers, m.loaded.node_tiles, /*reverse=*/true);
  const cv::Mat zeros(height, width, CV_8UC3, cv::Scalar::all(0));
  model::execute(m.rt, p, zeros, zeros, /*reverse=*/true);
}

MemoryReport Model::memory(int height, int width, const InferOptions& options) {
  impl_->check_usable();
  // The planner's answer, without allocating an arena or evicting the plans inference uses: the
  // whole-image plan, and what runs (whole, in bands, or not at all with the reason infer throws).
  const model::GraphOptions go = graph_options(height, width, options, impl_->precision, impl_->loaded);
  const model::DeviceLimits limits = model::limits_of(impl_->rt.info());
  const model::DevicePlan p = model::plan_for_device(impl_->loaded.arch, go, impl_->loaded.weights_bytes, limits);
  MemoryReport r;
  r.arena_bytes = p.memory.arena_bytes, r.lower_bound_bytes = p.memory.lower_bound_bytes;
  r.unshared_bytes = p.memory.unshared_bytes, r.weights_bytes = impl_->loaded.weights_bytes;
  r.device_name = impl_->rt.info().name;
  r.fit_problem = p.fit_problem;
  r.fits_device = r.fit_problem.empty();
  describe_execution(model::choose_execution(impl_->loaded.arch, go, impl_->loaded.weights_bytes, limits,
                                             {options.max_memory_bytes, options.band_rows}),
                     r);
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
