#include "model/executor.hpp"

#include <algorithm>
#include <cmath>

#include "ops/half.hpp"

namespace psmnet::model {

namespace {

// A NaN or an infinity would spread through every convolution around it and come out as a NaN disparity
// with no error, so a float image holding one is refused here, before anything is enqueued. Finite
// values outside [0, 1] are taken as they are.
void check_finite(const cv::Mat& m, const char* which) {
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

std::vector<float> read_view(ocl::Runtime& rt, const TensorView& v) {
  if (v.storage == Storage::Half) {
    std::vector<std::uint16_t> h(v.elements());
    rt.read(*v.buffer, std::size_t(v.offset) * 2, v.bytes(), h.data());
    return ops::floats_from_halves(h);
  }
  std::vector<float> out(v.elements());
  rt.read(*v.buffer, std::size_t(v.offset) * sizeof(float), v.bytes(), out.data());
  return out;
}

}  // namespace

void check_pair(const cv::Mat& left, const cv::Mat& right) {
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

void execute(ocl::Runtime& rt, Plan& p, const cv::Mat& left, const cv::Mat& right, bool reverse) {
  const graph::Graph& g = p.graph;
  const bool is_float = left.type() == CV_32FC3;
  const float* float_images[2] = {nullptr, nullptr};
  if (is_float) {
    float_images[0] = left.ptr<float>(0), float_images[1] = right.ptr<float>(0);
  } else {
    rt.write(p.images[0], 0, std::size_t(g.height) * g.width * 3, left.data);
    rt.write(p.images[1], 0, std::size_t(g.height) * g.width * 3, right.data);
  }
  for (std::size_t n = 0; n < g.nodes.size(); ++n) {
    const std::size_t i = reverse ? g.nodes.size() - 1 - n : n;
    NodeIo io{g, g.nodes[i], p.views, p.images, is_float ? float_images : nullptr, std::size_t(g.width) * 3};
    p.ops[i]->enqueue(rt, io);
  }
  try {
    rt.finish();
  } catch (const Error& e) {
    // The in-order queue reports a failed kernel here without saying which: name the inference.
    throw Error(e.code(), std::string(e.what()) + " after enqueueing the " + std::to_string(g.nodes.size()) +
                              " ops of a " + std::to_string(g.width) + "x" + std::to_string(g.height) +
                              " inference (one of them failed on the device)");
  }
}

cv::Mat read_outputs(ocl::Runtime& rt, const Plan& p, cv::Mat* confidence,
                     std::map<std::string, std::vector<float>>* intermediates) {
  const graph::Graph& g = p.graph;
  cv::Mat disp(g.height, g.width, CV_32F);
  rt.read(p.arena, p.memory.offsets[g.disparity], disp.total() * sizeof(float), disp.data);
  if (confidence) {
    cv::Mat conf(g.height, g.width, CV_32F);
    rt.read(p.arena, p.memory.offsets[g.confidence], conf.total() * sizeof(float), conf.data);
    *confidence = conf;
  }
  if (intermediates)
    for (const auto& [name, t] : g.named_outputs) (*intermediates)[name] = read_view(rt, p.views[t]);
  return disp;
}

std::vector<LayerProfile> collect_profile(ocl::Runtime& rt, const graph::Graph& g) {
  std::map<std::string, double> seconds;
  std::map<std::string, std::vector<LayerProfile::Kernel>> kernels;
  for (const auto& k : rt.take_profile()) {
    const double s = k.seconds();
    seconds[k.label] += s;
    auto& ks = kernels[k.label];
    auto it = std::find_if(ks.begin(), ks.end(), [&](const LayerProfile::Kernel& x) { return x.name == k.kernel; });
    if (it == ks.end()) ks.push_back({k.kernel, s});
    else it->seconds += s;
  }
  std::vector<LayerProfile> profile;
  for (const graph::Node& n : g.nodes)
    profile.push_back({n.label, graph::op_name(n.type), seconds[n.label], n.flops, n.bytes, n.performed_flops,
                       kernels[n.label], n.performed_kernel});
  return profile;
}

}  // namespace psmnet::model
