// What psmnet-cl eval and eval-merge both print and write: the metrics as text and JSON, the summary
// table, and the fields of an eval --json file that say which run it is (so shards of different runs are
// never merged).
#pragma once
#include <cstddef>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "eval/metrics.hpp"

namespace psmnet::cli {

using SkippedList = std::vector<std::pair<std::string, std::string>>;  // name, reason

// printf of a finite value; "n/a" otherwise.
std::string fmt(const char* f, double v);
// A fraction as "12.345%"; "n/a" when not finite.
std::string pct(double fraction);

nlohmann::json json_metrics(const eval::Metrics& m);
nlohmann::json json_sums(const eval::MetricsAccumulator& a);

void print_summary(const std::string& dataset, std::size_t evaluated, const SkippedList& skipped,
                   const eval::Metrics& sum_all, const eval::Metrics& sum_noc, bool with_noc);

// "3 of 7 samples skipped (listed above): a, b, c"
std::string skipped_message(const SkippedList& skipped, std::size_t of);

// The keys of an eval --json file that must be equal in every shard of one run (eval-merge compares
// them): dataset, root_canonical, weights_sha256, architecture, max_disparity, align_corners, precision,
// limit, psmnet_cl_version, dataset_samples.
const std::vector<const char*>& run_identity_keys();

}  // namespace psmnet::cli
