// PSMNet's head as one kernel (kernels/regression.cl): trilinear upsampling of the final 1/4-resolution
// cost to maxdisp x H x W (PyTorch F.interpolate(mode="trilinear"), either align_corners), softmax over
// disparities and the expected disparity sum_d d * p_d, with the crop of PSMNet's top/right padding, without
// materialising the full-resolution volume. Optionally also the confidence max_d p_d.
#pragma once
#include <string>

#include "cl/runtime.hpp"
#include "ops/tensor.hpp"
#include "ops/tile_schema.hpp"

namespace psmnet::ops {

// A work-item's output pixels along W (`vec`: the kernel's -DVEC, one per vector lane: 1, 4, 8 or 16) and
// the work-group shape wg_x x wg_y (work-items along W x output rows). 0 = the device default: on CPUs
// vec 16 in groups of 8 x 1 (PoCL does not vectorise this loop-heavy kernel across work-items by itself),
// on GPUs vec 1 in groups of 64 x 1. The fields and their -D options: DisparityRegression::schema().
struct RegressionTiles {
  int vec = 0;
  int wg_x = 0, wg_y = 0;
};

// A band of the cost's rows (model/bands): the cost holds rows row0 .. row0 + cost.h - 1 of a global_h4-row
// map, and the source rows of each output row are computed in the whole map (so the upsample samples where
// a whole-image run does). Output row oy is full-resolution row oy + first_row of the whole (padded) map;
// only `rows` rows are computed (<= the disparity view's rows). The default {0 rows}: the whole map, rows
// from top_pad, as many as the disparity view has.
struct RegressionRows {
  int global_h4 = 0;  // 0: not a band
  int row0 = 0;
  int first_row = 0;
  int rows = 0;
};

class DisparityRegression {
 public:
  // Most coarse disparity levels (D4 = maxdisp / 4): the network's max disparity 1024 (validate_size).
  // The kernel holds D4 values per pixel in a private array of -DMAX_D4 and 4 * MAX_D4 taps in local
  // memory (16 bytes each, 16 KiB at 256): it is built for 64 levels, and again for the next multiple of 64
  // when a cost is deeper.
  static constexpr int kMaxCoarseLevels = 256;
  static constexpr int kLevelsStep = 64;

  // `tiles` (0 fields: the device default) is checked as tile_problem does: InvalidArgument if refused.
  DisparityRegression(ocl::Runtime& rt, bool align_corners, const RegressionTiles& tiles = {});

  bool align_corners() const { return align_corners_; }
  int vec() const { return tiles_.vec; }
  const RegressionTiles& tiles() const { return tiles_; }  // the tile actually used (0 fields resolved)

  static const TileSchema<RegressionTiles>& schema();
  // The tile with its 0 fields replaced by the device's defaults.
  static RegressionTiles resolve(const ocl::DeviceInfo& device, const RegressionTiles& tiles);
  // What `tune` times: the default, then the schema's tries that fit the device.
  static std::vector<RegressionTiles> candidates(const ocl::DeviceInfo& device);
  // "" when this op can run a (resolved) tile on the device, else why not.
  static std::string tile_problem(const ocl::DeviceInfo& device, const RegressionTiles& tiles);
  // Most output pixels a work-group may cover (wg_x * wg_y * vec): see tile_problem.
  static constexpr int kMaxGroupPixels = 1024;

  // cost: 1 x D4 x H4 x W4 (the final 1/4-resolution cost), D4 <= kMaxCoarseLevels; maxdisp == 4 * D4.
  // The full-resolution map is H x W = 4*H4 x 4*W4; output pixel (oy, ox) of disparity (1 x 1 x out_h x out_w)
  // is full-resolution pixel (oy + top_pad, ox), so out_h + top_pad <= H and out_w <= W (PSMNet crops its
  // top padding and the columns right of out_w). confidence (same shape, or nullptr) gets max_d p_d.
  // validate throws InvalidArgument naming label and the shapes unless they are so; run only enqueues (it
  // builds the deeper program first when the cost has more levels than the kernels hold).
  // With a band (band.global_h4 > 0) top_pad is ignored: band.first_row says where the rows are, and the
  // band's source rows must lie within the cost's rows (or the cost reach the map's edge there).
  void validate(const TensorView& cost, int maxdisp, int top_pad, const TensorView& disparity,
                const TensorView* confidence, const std::string& label, const RegressionRows& band = {}) const;
  void run(ocl::Runtime& rt, const TensorView& cost, int maxdisp, int top_pad, const TensorView& disparity,
           const TensorView* confidence, const std::string& label, const RegressionRows& band = {});

  // The first and last coarse row (of a global_h4-row map) that full-resolution row y samples.
  static void source_rows(int y, int global_h4, bool align_corners, int* first, int* last);

 private:
  void build(ocl::Runtime& rt, int levels);
  static void validate_band(const TensorView& cost, const TensorView& disparity, const std::string& what,
                            const RegressionRows& band);

  bool align_corners_;
  RegressionTiles tiles_;
  int levels_ = 0;  // the MAX_D4 the kernels were built with
  cl::Kernel kernel_, kernel_conf_;
};

}  // namespace psmnet::ops
