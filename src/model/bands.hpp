// Banded execution of the 3D part: the feature net runs once on the whole image, the cost volume, the 3D
// network and the regression run on bands of rows of the 1/4-resolution map, each widened by a halo of at
// least the 3D part's receptive-field radius, so that a band's own rows see exactly the inputs they see in
// a whole-image run; only those rows are written into the disparity.
//
// Alignment: a band's window (own rows + halos) starts at a multiple of 4 rows at 1/4 resolution, so its
// stride-2 grids (1/8, 1/16) fall where the whole image puts them; every window has the same height, so
// one band graph and one arena serve every band (the first and last windows are shifted inwards).
#pragma once
#include <cstddef>
#include <functional>
#include <string>
#include <vector>

#include "graph/graph.hpp"
#include "model/architecture.hpp"
#include "model/fit.hpp"
#include "model/loader.hpp"
#include "model/plan_cache.hpp"
#include "psmnet/psmnet.hpp"

namespace psmnet::model {

// The receptive-field radius of the 3D part in rows at 1/4 resolution: output rows of own row r sample
// feature rows within [r - radius, r + radius]. Derived from the graph's nodes from the cost-volume conv
// to the regression (kernel sizes, strides, dilations, pads, residual inputs; the trilinear upsample's
// one row), as an interval bound per tensor. Throws InvalidArgument when the graph has no 3D part or an
// op of unknown reach there.
int receptive_radius(const graph::Graph& g);

struct Band {
  int own0 = 0, own1 = 0;  // own rows [own0, own1) at 1/4 resolution
  int window0 = 0;         // the window's first row (a multiple of 4); window0 + BandLayout::window rows
  int out0 = 0, out_rows = 0;  // the disparity rows it writes (cropped coordinates)
};

struct BandLayout {
  int rows4 = 0;    // of the whole map at 1/4 resolution (padded)
  int stride = 0;   // own rows per band (the last may have fewer)
  int radius = 0;   // receptive_radius
  int window = 0;   // rows of every band's window: stride + 2 radius, rounded up for alignment
  int out_rows = 0; // most disparity rows a band writes (4 x stride)
  std::vector<Band> bands;
};

// The layout of bands of `stride` own rows (>= 1) over a map of rows4 rows, image height `height` with top
// padding top_pad. A window that would reach the whole map gives one band of all rows.
BandLayout band_layout(int rows4, int height, int top_pad, int stride, int radius);

// What one inference needs, whole or banded, against a device and an optional budget.
struct ExecutionPlan {
  bool banded = false;
  std::size_t budget_bytes = 0;          // min(device memory, the requested budget)
  graph::MemoryPlan whole;               // the whole-image plan (zero when beyond the kernels' indexing)
  bool whole_fits = false;
  BandLayout layout;                     // banded: the bands
  GraphOptions features_options, band_options;  // banded: of the features graph and of one band's graph
  std::size_t features_arena_bytes = 0, band_arena_bytes = 0;
  std::size_t weights_bytes = 0, images_bytes = 0;
  double compute_ratio = 1;  // banded FLOPs / whole-image FLOPs
  std::string problem;       // "" when it runs; else the one-line reason (Error(Device))
  std::string summary;       // "runs whole" or "runs in 6 bands of 128 rows ..., 1.7x the compute of a whole-image run"
  // Device bytes of what runs: the larger arena (one is alive at a time) + weights + images.
  std::size_t total_bytes() const;
};

// Options of choose_execution: a budget (0: the device's memory) and a forced band height (own rows at 1/4
// resolution, >= 4; 0: banded only when the whole image does not fit, with the largest band that fits).
struct BandRequest {
  std::size_t max_memory_bytes = 0;
  int band_rows = 0;
};

// The whole-image plan when it fits the device and the budget (and no band height is forced), else the
// banded plan with the largest band whose arenas + weights + images fit (bands balanced to equal heights);
// problem says why not when even a band of 4 rows does not fit (naming what that needs). Throws
// InvalidArgument for sizes validate_size refuses and for a forced band height below 4.
ExecutionPlan choose_execution(Architecture a, const GraphOptions& o, std::size_t weights_bytes,
                               const DeviceLimits& limits, const BandRequest& request);

// Runs one inference banded as `plan` says: the features plan, then one band plan for every band (through
// `plans`, which is cleared first and between the two so that one arena is alive at a time), the band's
// own disparity (and confidence) rows copied into the result. Features travel through host memory.
// on_band (may be empty) sees (band index, band count) before each band.
cv::Mat run_banded(ocl::Runtime& rt, PlanCache& plans, const LoadedModel& loaded, const ExecutionPlan& plan,
                   const cv::Mat& left, const cv::Mat& right, cv::Mat* confidence,
                   std::vector<LayerProfile>* profile, const std::function<void(int, int)>& on_band);

// Strict "2G", "300M", "1.6G", "4096K", "123456789" (K, M, G, T: powers of 1024; bytes without a suffix,
// an optional B after the suffix): InvalidArgument with a one-line reason for anything else, 0 included.
std::size_t parse_memory_size(const std::string& text);

}  // namespace psmnet::model
