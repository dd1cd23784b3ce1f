// The executor: one inference on a plan, one loop over the graph's nodes calling each node's op (op
// table), then the outputs read back; the device time per node when profiling; the input checks.
#pragma once
#include <map>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "cl/runtime.hpp"
#include "model/plan_cache.hpp"
#include "psmnet/psmnet.hpp"

namespace psmnet::model {

// Throws InvalidArgument unless left and right are both 8-bit BGR or both finite float RGB, of one size.
void check_pair(const cv::Mat& left, const cv::Mat& right);

// Enqueues every node of the plan and waits for them (continuous images of the plan's size).
// reverse: enqueue the ops last to first (for warm_kernel_cache, whose results are discarded).
void execute(ocl::Runtime& rt, Plan& p, const cv::Mat& left, const cv::Mat& right, bool reverse = false);

// After execute: the disparity map, and (if not null) the confidence map and the named outputs.
cv::Mat read_outputs(ocl::Runtime& rt, const Plan& p, cv::Mat* confidence,
                     std::map<std::string, std::vector<float>>* intermediates);

// Device time per graph node of the run just finished (a profiling runtime; labels are unique).
std::vector<LayerProfile> collect_profile(ocl::Runtime& rt, const graph::Graph& g);

}  // namespace psmnet::model
