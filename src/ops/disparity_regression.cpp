#include "ops/disparity_regression.hpp"
#include "ops/op_kind.hpp"

#include <algorithm>
#include <climits>
#include <cmath>

#include "ops/upsample_bilinear.hpp"  // linear_scale
#include "ops/validate.hpp"
#include "psmnet/error.hpp"

namespace psmnet::ops {

const TileSchema<RegressionTiles>& DisparityRegression::schema() {
  static const TileSchema<RegressionTiles> s{
      // Every vector width in one-row groups of several widths (each group computes the disparity taps
      // once, so wider groups share them more); tune then tries its 2D shapes on the best.
      {"vec", "VEC", &RegressionTiles::vec, {1, 4, 8, 16}, {1, 4, 8, 16}},
      {"wg_x", nullptr, &RegressionTiles::wg_x, work_group_sizes(), {4, 8, 16, 32, 64}},
      {"wg_y", nullptr, &RegressionTiles::wg_y, work_group_sizes()},
  };
  return s;
}

RegressionTiles DisparityRegression::resolve(const ocl::DeviceInfo& device, const RegressionTiles& t) {
  const RegressionTiles def{device.is_cpu ? 16 : 1, device.is_cpu ? 8 : 64, 1};
  return with_defaults(schema(), t, def);
}

std::vector<RegressionTiles> DisparityRegression::candidates(const ocl::DeviceInfo& device) {
  return schema_candidates(schema(), resolve(device, {}), device.is_cpu, [&](const RegressionTiles& t) {
    return tile_problem(device, t).empty();  // a GPU's private-memory budget
  });
}

std::string DisparityRegression::tile_problem(const ocl::DeviceInfo& device, const RegressionTiles& t) {
  if (std::string why = ops::tile_problem(schema(), t); !why.empty()) return why;
  if (std::string why = work_group_problem(device, t.wg_x, t.wg_y); !why.empty()) return why;
  const std::size_t items = std::size_t(t.wg_x) * std::size_t(t.wg_y);
  // Each work-item keeps vec x MAX_D4 floats in a private array (up to 16 KiB at vec 16, 256 levels), and
  // PoCL's CPU driver holds a whole work-group's arrays on one worker thread's stack (8 MiB): on PoCL 3.1 a
  // group with 4 MiB of them ran, 8 MiB segfaulted. A group's pixels are bounded so that they stay at most
  // 1 MiB at the deepest build.
  if (items * t.vec > std::size_t(kMaxGroupPixels))
    return "work-group " + std::to_string(t.wg_x) + "x" + std::to_string(t.wg_y) + " at vec " + std::to_string(t.vec) +
           " covers " + std::to_string(items * t.vec) + " pixels (at most " + std::to_string(kMaxGroupPixels) + ")";
  // On a GPU that array is off-chip unless it is small: vec x 64 levels (the first build) within the GPU
  // class's 2 KiB of private memory per work-item (the nvptx build of vec 8 needs 2080 bytes).
  if (!device.is_cpu && std::size_t(t.vec) * kLevelsStep * sizeof(float) >= ocl::kGpuPrivateBytes)
    return "vec " + std::to_string(t.vec) + " keeps " + std::to_string(t.vec * kLevelsStep * sizeof(float)) +
           " bytes of levels per work-item: no room left in a GPU-class device's " +
           std::to_string(ocl::kGpuPrivateBytes) + "-byte private-memory budget";
  return "";
}

// The coarse row of the whole map that full-resolution row y samples first and last (the kernel's
// linear_source, in the same float arithmetic).
void DisparityRegression::source_rows(int y, int global_h4, bool align_corners, int* first, int* last) {
  const float scale = linear_scale(global_h4, 4 * global_h4, align_corners);
  float src = align_corners ? scale * float(y) : scale * (float(y) + 0.5f) - 0.5f;
  if (!align_corners && src < 0.0f) src = 0.0f;
  const int f = std::min(int(std::floor(src)), global_h4 - 1);
  *first = f;
  *last = f + (f < global_h4 - 1 ? 1 : 0);
}

void DisparityRegression::validate_band(const TensorView& cost, const TensorView& disparity, const std::string& what,
                                        const RegressionRows& b) {
  if (b.row0 < 0 || b.row0 + cost.h > b.global_h4 || b.rows < 1 || b.rows > disparity.h || b.first_row < 0 ||
      b.first_row + b.rows > 4 * b.global_h4 || disparity.w > 4 * cost.w)
    invalid(what + ": band rows " + std::to_string(b.first_row) + ".." + std::to_string(b.first_row + b.rows - 1) +
            " of cost rows " + std::to_string(b.row0) + ".." + std::to_string(b.row0 + cost.h - 1) + " of " +
            std::to_string(b.global_h4) + " do not fit the views");
  int first = 0, last = 0, unused = 0;
  source_rows(b.first_row, b.global_h4, false, &first, &unused);
  source_rows(b.first_row + b.rows - 1, b.global_h4, false, &unused, &last);
  int first_ac = 0, last_ac = 0;
  source_rows(b.first_row, b.global_h4, true, &first_ac, &unused);
  source_rows(b.first_row + b.rows - 1, b.global_h4, true, &unused, &last_ac);
  if (std::min(first, first_ac) < b.row0 || std::max(last, last_ac) >= b.row0 + cost.h)
    invalid(what + ": the band's output rows sample cost rows outside rows " + std::to_string(b.row0) + ".." +
            std::to_string(b.row0 + cost.h - 1));
}

DisparityRegression::DisparityRegression(ocl::Runtime& rt, bool align_corners, const RegressionTiles& tiles)
    : align_corners_(align_corners), tiles_(resolve(rt.info(), tiles)) {
  if (std::string why = tile_problem(rt.info(), tiles_); !why.empty())
    invalid("DisparityRegression: bad tile " + tile_string(schema(), tiles_) + ": " + why);
  build(rt, kLevelsStep);
}

void DisparityRegression::build(ocl::Runtime& rt, int levels) {
  const std::string opts = "-DMAX_D4=" + std::to_string(levels) + tile_defines(schema(), tiles_);
  kernel_ = rt.kernel("regression", "disparity_regression", opts);
  kernel_conf_ = rt.kernel("regression", "disparity_regression_conf", opts);
  levels_ = levels;
}

void DisparityRegression::validate(const TensorView& cost, int maxdisp, int top_pad, const TensorView& disparity,
                                   const TensorView* confidence, const std::string& label,
                                   const RegressionRows& band) const {
  check_view(label, "cost", cost);
  check_view(label, "disparity", disparity);
  if (confidence) check_view(label, "confidence", *confidence);
  // The softmax input stays float with fp16 storage (its logits are O(10): half would move them ~1e-2).
  check_storage(label, "cost", cost, Storage::Float);
  check_storage(label, "disparity", disparity, Storage::Float);
  if (confidence) check_storage(label, "confidence", *confidence, Storage::Float);
  const std::string shapes = " (cost " + cost.shape_string() + ", maxdisp " + std::to_string(maxdisp) +
                             ", top_pad " + std::to_string(top_pad) + ", disparity " + disparity.shape_string() +
                             (confidence ? ", confidence " + confidence->shape_string() : std::string()) + ")";
  if (cost.c != 1) invalid(label + ": cost must be 1 x D4 x H4 x W4" + shapes);
  if (cost.d > kMaxCoarseLevels)
    invalid(label + ": at most " + std::to_string(kMaxCoarseLevels) + " coarse disparity levels are supported" +
            shapes);
  if (maxdisp != 4 * cost.d) invalid(label + ": maxdisp must be 4 x the cost's depth" + shapes);
  if (disparity.c != 1 || disparity.d != 1) invalid(label + ": disparity must be 1 x 1 x out_h x out_w" + shapes);
  if (band.global_h4 > 0) {
    validate_band(cost, disparity, label + shapes, band);
  } else if (top_pad < 0 || disparity.h + top_pad > 4 * cost.h || disparity.w > 4 * cost.w)
    invalid(label + ": the crop must fit the full-resolution map of " + std::to_string(4 * cost.h) + "x" +
            std::to_string(4 * cost.w) + " (out_h + top_pad <= H, out_w <= W)" + shapes);
  if (confidence && (confidence->c != 1 || confidence->d != 1 || confidence->h != disparity.h ||
                     confidence->w != disparity.w))
    invalid(label + ": confidence must have the disparity's shape" + shapes);
  if (overlap(cost, disparity) || (confidence && (overlap(cost, *confidence) || overlap(disparity, *confidence))))
    invalid(label + ": outputs overlap the cost or each other" + shapes);
  if (std::size_t(4) * std::max(cost.h, band.global_h4) * 4 * cost.w > std::size_t(INT_MAX))
    invalid(label + ": full-resolution map too large for int indexing" + shapes);
}

void DisparityRegression::run(ocl::Runtime& rt, const TensorView& cost, int maxdisp, int top_pad,
                              const TensorView& disparity, const TensorView* confidence, const std::string& label,
                              const RegressionRows& band) {
  (void)maxdisp;  // validate checked it is 4 x the cost's depth
  // Deeper than the kernels hold: the next multiple of 64 levels (a program of its own, cached by the runtime).
  if (cost.d > levels_) build(rt, (cost.d + kLevelsStep - 1) / kLevelsStep * kLevelsStep);

  cl::Kernel& k = confidence ? kernel_conf_ : kernel_;
  const std::string what = "disparity_regression " + label;
  const bool banded = band.global_h4 > 0;
  const int gh4 = banded ? band.global_h4 : cost.h, rows = banded ? band.rows : disparity.h;
  const cl_uint next = ocl::set_args(
      k, what, *cost.buffer, cl_int(cost.offset), cl_int(cost.d), cl_int(cost.h), cl_int(cost.w), cl_int(gh4),
      cl_int(banded ? band.row0 : 0), cl_int(rows), cl_int(disparity.w), cl_int(banded ? band.first_row : top_pad),
      cl_float(linear_scale(cost.d, 4 * cost.d, align_corners_)), cl_float(linear_scale(gh4, 4 * gh4, align_corners_)),
      cl_float(linear_scale(cost.w, 4 * cost.w, align_corners_)),
      cl_int(align_corners_ ? 1 : 0), *disparity.buffer, cl_int(disparity.offset));
  if (confidence) ocl::set_args_from(k, next, what, *confidence->buffer, cl_int(confidence->offset));
  // Explicit work-groups, the tile's (the kernel shares the d taps per group, so the global size is rounded
  // up). Never cl::NullRange: PoCL then picked groups of thousands of work-items for the full-size map, and
  // their private arrays overflowed its worker stacks (tile_problem bounds a group's pixels).
  const std::size_t lx = tiles_.wg_x, ly = tiles_.wg_y, vec = tiles_.vec;
  const std::size_t gx = ocl::round_up((disparity.w + vec - 1) / vec, lx), gy = ocl::round_up(rows, ly);
  rt.enqueue(k, cl::NDRange(gx, gy), cl::NDRange(lx, ly), label);
}

// --- its op kind ---------------------------------------------------------------------------------------

namespace {

struct RegressionOp : LayerOp {
  DisparityRegression op;
  RegressionOp(ocl::Runtime& rt, bool align_corners, const RegressionTiles& t) : op(rt, align_corners, t) {}
  static RegressionRows rows(const graph::Graph& g) {  // a band's rows in the whole map; {} for a whole image
    if (g.band.global_rows4 == 0) return {};
    return {g.band.global_rows4, g.band.window_row0, g.band.out_row0 + g.top_pad, g.band.out_rows};
  }
  void validate(const NodeIo& io) const override {
    const graph::Graph& g = io.graph;
    op.validate(io.in(0), io.node.param, g.top_pad, io.out(), g.confidence >= 0 ? &io.views[g.confidence] : nullptr,
                io.node.label, rows(g));
  }
  void enqueue(ocl::Runtime& rt, const NodeIo& io) override {
    const graph::Graph& g = io.graph;
    op.run(rt, io.in(0), io.node.param, g.top_pad, io.out(), g.confidence >= 0 ? &io.views[g.confidence] : nullptr,
           io.node.label, rows(g));
  }
};

RegressionTiles regression_tiles(const ocl::DeviceInfo& d, const TileSource& src) {
  return pick_tiles(DisparityRegression::schema(), DisparityRegression::resolve(d, {}), src,
                    [&](const RegressionTiles& x) { return DisparityRegression::tile_problem(d, x); });
}

struct RegressionKind : OpKind {
  RegressionKind() : OpKind(graph::OpType::Regression) {}
  std::string instance_key(const graph::Graph& g, const graph::Node&) const override {
    return std::to_string(int(g.align_corners));
  }
  std::unique_ptr<LayerOp> make_node(ocl::Runtime& rt, const graph::Graph& g, const graph::Node&,
                                     const nlohmann::json& tiles) const override {
    TileSource src;
    src.tiles = &tiles, src.key = "regression";
    return std::make_unique<RegressionOp>(rt, g.align_corners, regression_tiles(rt.info(), src));
  }
  nlohmann::json node_tiles(const ocl::DeviceInfo& d, const TileSource& src) const override {
    return tiles_to_json(DisparityRegression::schema(), regression_tiles(d, src));
  }
  std::string tile_key(const graph::LayerSpec&) const override { return "regression"; }
  std::vector<nlohmann::json> tile_candidates(const ocl::DeviceInfo& d, const graph::LayerSpec&) const override {
    return tiles_as_json(DisparityRegression::schema(), DisparityRegression::candidates(d));
  }
  double flops(const graph::Graph& g, const graph::Node& n) const override {
    const graph::TensorInfo& o = g.tensors[n.output];
    return 4.0 * n.param * o.h * o.w;
  }
  std::optional<RowReach> row_reach(const graph::Graph&, const graph::Node&, int, int) const override {
    // The trilinear upsample reads the coarse rows on both sides of a full-resolution row: one more row.
    return RowReach{1, 1, true};
  }
};

}  // namespace

const OpKind& regression_kind() {
  static const RegressionKind k;
  return k;
}

}  // namespace psmnet::ops
