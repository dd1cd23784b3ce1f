#include "cli/eval_report.hpp"

#include <cmath>
#include <cstdio>
#include <iostream>

namespace psmnet::cli {

std::string fmt(const char* f, double v) {
  if (!std::isfinite(v)) return "n/a";
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

std::string pct(double fraction) { return std::isfinite(fraction) ? fmt("%.3f", 100.0 * fraction) + "%" : "n/a"; }

nlohmann::json json_metrics(const eval::Metrics& m) {
  auto v = [](double x) { return std::isfinite(x) ? nlohmann::json(x) : nlohmann::json(nullptr); };
  return {{"epe", v(m.epe)}, {"d1", v(m.d1)},     {"bad1", v(m.bad1)},
          {"bad2", v(m.bad2)}, {"bad3", v(m.bad3)}, {"count", m.count}};
}

nlohmann::json json_sums(const eval::MetricsAccumulator& a) {
  return {{"abs_sum", a.abs_sum}, {"count", a.count}, {"d1", a.d1}, {"bad1", a.bad1}, {"bad2", a.bad2}, {"bad3", a.bad3}};
}

void print_summary(const std::string& dataset, std::size_t evaluated,
                   const SkippedList& skipped, const eval::Metrics& sum_all,
                   const eval::Metrics& sum_noc, bool with_noc) {
  auto row = [](const char* label, const eval::Metrics& m) {
    char buf[256];
    std::snprintf(buf, sizeof buf, "  %-4s %10s %9s %9s %9s %9s %12zu\n", label, fmt("%.4f", m.epe).c_str(),
                  pct(m.d1).c_str(), pct(m.bad1).c_str(), pct(m.bad2).c_str(), pct(m.bad3).c_str(), m.count);
    return std::string(buf);
  };
  std::cout << "\nSummary: " << dataset << ", " << evaluated << " evaluated, " << skipped.size()
            << " skipped; pooled over the valid ground-truth pixels of all images\n";
  char head[256];
  std::snprintf(head, sizeof head, "  %-4s %10s %9s %9s %9s %9s %12s\n", "", "EPE", "D1", "bad-1", "bad-2", "bad-3", "pixels");
  std::cout << head << row("all", sum_all);
  if (with_noc)
    std::cout << row("noc", sum_noc);
  else
    std::cout << "  noc  n/a (no non-occluded ground truth in these samples)\n";
  if (!skipped.empty()) {
    std::cout << "Skipped (" << skipped.size() << "):\n";
    for (auto& [name, why] : skipped) std::cout << "  " << name << ": " << why << "\n";
  }
  std::cout << std::flush;
}

// "3 of 7 samples skipped (listed above): a, b, c"
std::string skipped_message(const SkippedList& skipped, std::size_t of) {
  std::string names;
  for (std::size_t k = 0; k < skipped.size() && k < 5; ++k) names += (k ? ", " : "") + skipped[k].first;
  if (skipped.size() > 5) names += ", ...";
  return std::to_string(skipped.size()) + " of " + std::to_string(of) + " samples skipped (listed above): " + names;
}

const std::vector<const char*>& run_identity_keys() {
  static const std::vector<const char*> keys = {"dataset",       "root_canonical", "weights_sha256",
                                                "architecture",  "max_disparity",  "align_corners",
                                                "precision",     "limit",          "psmnet_cl_version",
                                                "dataset_samples"};
  return keys;
}

}  // namespace psmnet::cli
