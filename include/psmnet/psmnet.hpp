// psmnet-cl public API: load a PyTorch PSMNet checkpoint once, infer disparity for many stereo pairs on
// an OpenCL device. Plans (memory layout) and compiled kernels are cached per input size.
//
// Thread safety: one Model must not be used from two threads at once (its plans, arena and queue are
// shared by its calls; guard it with a mutex if you must share it); separate Model objects, each with its
// own OpenCL context and queue, may run concurrently in different threads (tests/test_outputs.cpp checks
// two Models in two std::threads against the reference). The free functions may be called from any thread.
#pragma once
#include <cstddef>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "psmnet/compile_share.hpp"
#include "psmnet/error.hpp"

namespace psmnet {

enum class Architecture { Auto, StackHourglass, Basic };

// How intermediate tensors are held on the device. Fp16Storage keeps most tensors of the 3D part (where
// the memory peak is) as IEEE half, read and written with vload_half/vstore_half (core OpenCL, no
// cl_khr_fp16 needed): about half the arena. The feature net, the few 3D tensors whose rounding matters
// most (docs/ARCHITECTURE.md, "fp16 storage"), the costs the regression reads, the disparity and the
// confidence stay float, as do the weights; all arithmetic, the softmax and the regression are float.
enum class Precision { Fp32, Fp16Storage };
// "fp32", "fp16-storage"; parse_precision throws Error(InvalidArgument) for any other name.
const char* precision_name(Precision p);
Precision parse_precision(const std::string& name);

struct ModelOptions {
  std::string device;                        // "" = the default device (the first GPU, else the first CPU); an index or a name substring
  Architecture architecture = Architecture::Auto;  // Auto: read from the checkpoint's keys
  bool profiling = false;                    // record per-kernel OpenCL profiling events
  // Register tiles tuned by `psmnet-cl tune` (psmnet::tune): "" = the default cache file
  // ($PSMNET_TILE_CACHE, else $XDG_CACHE_HOME or ~/.cache: psmnet-cl/tiles.json) when it exists;
  // "none" = the built-in defaults only; else a path. Layers the cache does not name take the shipped tile
  // database's entry for the device's family (tiles/database.json; not with "none", nor with
  // PSMNET_TILE_DATABASE=off), else the built-in defaults.
  // A cache file that exists but is not one throws Error(InvalidArgument) naming it.
  std::string tile_cache;
  // Called once, from the thread that builds, when a program build misses the driver's on-disk kernel
  // cache (it took longer than a cached build does): a first run on this device, whose compiles take
  // seconds. The CLI prints a progress line there and, when an idle CPU can take it, starts a helper
  // process that runs Model::warm_kernel_cache beside it. An exception it throws is ignored. Empty = nothing.
  std::function<void()> on_cold_build;
  // A first run shared with another process compiling the same network (infer and its build helper):
  // see compile_share.hpp. Empty = this process compiles what it needs, alone.
  CompileShare compile_share;
  Precision precision = Precision::Fp32;  // of the intermediate tensors (see Precision)
  // Called before each band of a banded inference (InferOptions::max_memory_bytes) with the band's index
  // and the band count: the CLI prints a progress line on a terminal. Empty = nothing.
  std::function<void(int band, int bands)> on_band;
};

// psmnet::tune: the fastest register tiles of each layer class on a device, stored in a tile cache.
struct TuneOptions {
  Architecture architecture = Architecture::StackHourglass;
  int height = 256, width = 512, max_disparity = 192;  // the size whose layer shapes are timed
  std::string device;                                  // as ModelOptions::device
  std::string cache_path;                              // "" = the default cache file (see ModelOptions)
  std::string only;        // tune only the layer classes whose key contains this ("" = all)
  bool build_only = false; // build every candidate's program and time none; the cache is not written
};
struct TunedLayerClass {
  std::string key;          // e.g. "conv3d 32->32 s1"
  std::string example;      // the layer it was timed at (its most expensive one), e.g. "dres0.2"
  std::string best_tiles, default_tiles;
  double best_ms = 0, default_ms = 0;  // device time of one launch at the tuned size
  int candidates = 0;
  std::vector<std::string> skipped;  // candidates the device could not build or run, each with its error
};
struct TuneReport {
  std::string device_name, cache_path;
  std::vector<TunedLayerClass> layers;
};
// Times every candidate (seconds to minutes), then writes the winners for this device into the cache
// (merged with this device's earlier entries; other devices' entries are kept). on_layer, when given, sees each class as it is done.
TuneReport tune(const TuneOptions& options, const std::function<void(const TunedLayerClass&)>& on_layer = {});

struct InferOptions {
  int max_disparity = 192;  // D, a multiple of 4 (of 16 for stackhourglass)
  // Interpolation semantics of the SPP and disparity upsampling: true for checkpoints trained under
  // PyTorch 0.4.0 (the original KITTI / Scene Flow releases), false for later ones. Not in the file.
  bool align_corners = false;
  // Device bytes one inference may use (0: the device's memory). When the whole image does not fit the
  // device or this budget, the 3D part runs exactly in bands of rows (features once on the whole image,
  // then band by band with a halo of the 3D part's receptive field; docs/ARCHITECTURE.md, "Bands").
  std::size_t max_memory_bytes = 0;
  // Own rows per band at 1/4 resolution (>= 4), forcing banded execution even where the whole image fits
  // (tests, bench); 0 = automatic (whole when it fits, else the largest band that fits).
  int band_rows = 0;
};

// Strict memory sizes for max_memory_bytes: "2G", "300M", "1.6G", "4096K", "123456789" (K, M, G, T are
// powers of 1024; an optional B after the suffix). Anything else, 0 included: Error(InvalidArgument).
std::size_t parse_memory_size(const std::string& text);

// What Model::infer_full returns: both CV_32F, the input's size.
struct InferResult {
  cv::Mat disparity;   // expected disparity sum_d d * p_d, in pixels of the input
  cv::Mat confidence;  // peak softmax probability max_d p_d per pixel, in (0, 1] (1 / max_disparity .. 1)
};

struct MemoryReport {
  std::size_t arena_bytes = 0;        // the one device buffer holding every intermediate tensor
  std::size_t lower_bound_bytes = 0;  // max over steps of the bytes alive at that step
  std::size_t unshared_bytes = 0;     // what the intermediates would need without any sharing
  std::size_t weights_bytes = 0;      // device bytes of the folded weights and biases
  // Against the device (plan_memory: the selected one, when any device exists) and the budget
  // (InferOptions::max_memory_bytes): whether an inference of this size runs, whole or in bands. An input
  // whose whole-image plan does not fit runs in bands (fits_whole false, bands > 0, fits_device true);
  // only where even the smallest band does not fit is fits_device false, with fit_problem the one-line
  // reason Model::infer throws (what the whole image and the smallest band need, and the largest input of
  // this aspect ratio that fits whole). An input within the 32768-pixel limit whose whole-image layers
  // exceed the kernels' 32-bit offsets has arena_bytes, lower_bound_bytes and unshared_bytes 0 (not planned).
  std::string device_name;            // "" when no device was consulted
  bool fits_device = true;
  std::string fit_problem;
  // execution: "runs whole" or "runs in 6 bands of 128 rows ..., 1.7x the compute of a whole-image run".
  std::size_t budget_bytes = 0;        // the limit checked: min(device memory, max_memory_bytes)
  bool fits_whole = true;              // the whole-image plan fits the budget (else bands, or nothing)
  int bands = 0;                       // 0: whole image
  int band_rows = 0;                   // own rows per band at 1/4 resolution (the last may have fewer)
  int halo_rows = 0;                   // rows above and below a band's own rows (1/4 resolution)
  int window_rows = 0;                 // rows of a band's window: own + halos, aligned (1/4 resolution)
  std::size_t features_arena_bytes = 0, band_arena_bytes = 0;  // banded: the two arenas (one alive at a time)
  std::size_t total_bytes = 0;         // device bytes of what runs: the larger arena + weights + images
  double compute_ratio = 1;            // FLOPs of the run / FLOPs of a whole-image run
  std::string execution;
};

// One op of an inference, as ModelOptions::profiling records it (Model::last_profile).
struct LayerProfile {
  std::string label;        // unique op name, e.g. "left.feature_extraction.layer2.3.conv1", "dres0.0"
  std::string op;           // conv2d, conv3d, costvolume_conv3d, costvolume_split, deconv3d, avgpool, upsample, regression, preprocess
  double seconds = 0;       // device time between the kernel's OpenCL START and END events
  double flops = 0;         // direct-convolution FLOPs (multiply-add = 2); 0 for ops without MACs
  std::size_t bytes = 0;    // bytes read + written, weights included, with no reuse across ops assumed
  double performed_flops = 0;  // what the op's form multiplies and adds: flops for a direct conv, about a
                               // quarter for a Winograd form (its GEMM; the transforms are not counted)
  struct Kernel {
    std::string name;  // the OpenCL kernel function, e.g. wino_input, wino3d_gemm_output
    double seconds = 0;
  };
  std::vector<Kernel> kernels;  // seconds by kernel, in first-launch order (they sum to seconds)
  std::string performed_kernel;  // the one of kernels that performs performed_flops ("": all of them)
};

// The FMA throughput of a device, from a microbenchmark kernel (float16 vectors of independent FMA
// chains, enough work-items for every compute unit): the "peak" that benchmarks compare against.
struct PeakReport {
  int device_index = 0;    // in list_devices()
  std::string device_name;
  double gflops = 0;       // best of the timed launches
  double seconds = 0;      // device time of that launch
};
PeakReport measure_peak(const std::string& device = "");

struct DeviceDescription {
  int index = 0;
  std::string platform, name, type;
  std::size_t global_mem_bytes = 0, max_alloc_bytes = 0;
  bool is_default = false;       // what an empty device selector takes: the first GPU, else the first CPU
  std::string device_class;      // "cpu" or "gpu": the class whose tiles and launch shapes it gets
  bool class_forced = false;     // device_class set by PSMNET_DEVICE_CLASS (tests), not by the device type
};
// Every device, and one note per platform skipped because it failed to list its devices (the others stay).
struct DeviceListing {
  std::vector<DeviceDescription> devices;
  std::vector<std::string> notes;
};
DeviceListing discover_devices();
std::vector<DeviceDescription> list_devices();

// Plan only (no checkpoint, no weights): the memory an inference of this size needs, and whether it fits
// the device.
// max_memory_bytes and band_rows as in InferOptions.
MemoryReport plan_memory(Architecture architecture, int height, int width, int max_disparity,
                         const std::string& device = "", Precision precision = Precision::Fp32,
                         std::size_t max_memory_bytes = 0, int band_rows = 0);

// The size check infer makes before anything runs, without a device or a checkpoint: throws
// Error(InvalidArgument) with its one-line reason when a height x width image (<= 0: the smallest size,
// to check max_disparity alone) cannot run on `architecture` with that max disparity (Auto: the rules
// both architectures share).
void check_input_size(Architecture architecture, int height, int width, int max_disparity);

// The one name table of the architectures: "auto", "stackhourglass", "basic".
const char* architecture_name(Architecture a);
// The inverse of architecture_name; throws Error(InvalidArgument) for any other name.
Architecture parse_architecture(const std::string& name);
// The names in the table's order, without "auto" when with_auto is false (where a concrete network is needed).
std::vector<std::string> architecture_names(bool with_auto = true);

class Model {
 public:
  // Reads and checks the checkpoint (both torch.save formats), folds BatchNorm, uploads the weights.
  explicit Model(const std::string& checkpoint_path, const ModelOptions& options = {});
  ~Model();
  Model(Model&&) noexcept;
  Model& operator=(Model&&) noexcept;

  Architecture architecture() const;
  DeviceDescription device() const;
  // The plan of an inference of this size on this Model's device; an input that does not fit is reported
  // (fits_device false, fit_problem), not thrown. Throws Error(InvalidArgument) for a size or max
  // disparity the network refuses.
  MemoryReport memory(int height, int width, const InferOptions& options = {});

  // left/right: the same size and type, either
  //   CV_8UC3, BGR, as cv::imread gives it (the network sees x / 255, as the reference's ToTensor), or
  //   CV_32FC3, RGB, values in [0, 1]: taken as the already divided x, with no 8-bit rounding; an image
  //   equal to float(u8) / 255.0f gives the u8 result (convertTo(..., 1.0 / 255) rounds some values 1 ulp
  //   differently, which moves the disparity by up to ~1e-3 px). Every value must be finite: a NaN or
  //   +-Inf anywhere in either image is refused with Error(InvalidArgument) naming the image, the value and
  //   where ("left image holds NaN at (x, y) = (12, 3), channel 0; ..."), before anything is enqueued.
  //   Finite values outside [0, 1] are not checked and are used as given.
  // Returns CV_32F disparity, same size. Other types, sizes or a mix: Error(InvalidArgument).
  // Before allocating a new size's arena, checks it against the device (see MemoryReport::fit_problem)
  // and throws Error(Device) with that line when it does not fit.
  //
  // After an Error: InvalidArgument/Device (refused before anything was enqueued) leave the Model as it
  // was. An Error(OpenCL) from an enqueue, clFinish or a read while running leaves the queue in an
  // unknown state, so the Model is then unusable: every later infer/memory call throws Error(OpenCL)
  // saying so (and repeating the first failure); make a new Model. Nothing aborts.
  cv::Mat infer(const cv::Mat& left, const cv::Mat& right, const InferOptions& options = {});

  // Like infer, and also the confidence (see InferResult). Plans with a confidence output are cached
  // separately from infer's; the extra cost is one H x W float map.
  InferResult infer_full(const cv::Mat& left, const cv::Mat& right, const InferOptions& options = {});

  // Like infer, and also returns the named intermediates ("feat_left", "feat_right", "cost_final")
  // as float vectors, for checking against the reference.
  cv::Mat infer_with_intermediates(const cv::Mat& left, const cv::Mat& right, const InferOptions& options,
                                   std::map<std::string, std::vector<float>>& intermediates);

  // Seconds spent compiling OpenCL programs so far.
  double kernel_build_seconds() const;

  // For a helper process on a first run: loads the checkpoint and enqueues the ops of a height x width
  // inference LAST TO FIRST on zero images (results discarded), so that the programs and the work-group
  // functions the driver compiles at a kernel's first launch land in its on-disk cache (PoCL's, shared
  // between processes) while a Model in another process, which goes first to last, compiles the rest.
  // PoCL compiles under one lock per process, so a second process is the way to use a second core.
  // Gains nothing where the driver keeps no cache or it is already warm: when every program it built itself
  // came from the driver's cache, it returns once loaded. With ModelOptions::compile_share it skips the
  // launches the share gives to the other process. Throws as Model and infer do.
  static void warm_kernel_cache(const std::string& checkpoint_path, const ModelOptions& options, int height,
                                int width, const InferOptions& infer = {});

  // With ModelOptions::profiling: the ops of the last infer* call in execution order, with their device
  // times (an op that enqueued several kernels gets their sum). Empty without profiling.
  std::vector<LayerProfile> last_profile() const;

  // The tile cache file whose entries this Model uses and how many layer classes it named ("" and 0:
  // built-in defaults only).
  std::string tile_cache_path() const;
  int tuned_layer_classes() const;
  // "" or one line when the tiles are those of the same device under another driver version
  // (CL_DEVICE_VERSION): they still apply, and re-running `psmnet-cl tune` retunes them.
  std::string tile_cache_note() const;
  // The shipped tile database entry that gave this Model the tiles of the layer classes its cache does not
  // name, e.g. "pocl-avx2", and how many ("" and 0: none matched the device, or none was needed).
  std::string tile_database_entry() const;
  int database_layer_classes() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace psmnet
