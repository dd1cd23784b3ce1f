// psmnet-cl eval: runs a checkpoint over a benchmark's training split (KITTI 2015/2012, Scene Flow,
// Middlebury) and reports EPE, D1 and bad-1/2/3, for all and for non-occluded pixels.
#pragma once
#include <CLI/CLI.hpp>
#include <string>
#include <vector>

#include "cli/shard.hpp"

namespace psmnet::cli {

struct EvalOptions {
  std::string dataset, root, weights, device, out_dir, json, precision = "fp32";
  std::string max_memory;  // --max-memory: "" none, else a size (psmnet::parse_memory_size)
  int max_disparity = 192;
  bool align_corners = false;
  int limit = 0;
  ShardOptions shard;
};

struct EvalMergeOptions {
  std::vector<std::string> inputs;  // eval --json files of the shards
  std::string json;                 // merged JSON ("" = none)
  bool allow_partial = false;       // merge although some shards are missing (output "complete": false)
};

// Registers the "eval" subcommand on app; its options are parsed into o (which must outlive parsing).
void add_eval_command(CLI::App& app, EvalOptions& o);

// Runs it (call when app.got_subcommand("eval")). Every failure is a psmnet::Error; samples whose files
// are missing or unreadable (or a Middlebury scene with a bad calib.txt) are skipped, listed at the end,
// and then reported as an Error(Io) (exit 3) after the CSV and JSON of the others are written. A failed
// error map (disk full) stops the error maps, not the evaluation: the summary, eval.csv and JSON are
// still written, then Error(Io).
void run_eval_command(const EvalOptions& o);

// "eval-merge A.json B.json ... [--json OUT] [--allow-partial]": the pooled metrics of shards from their
// sums (src/cli/eval_merge.cpp). Every file is checked before anything is written: the run identity of
// each shard (run_identity_keys()), every count (a whole number, consistent with the others), each sample
// in one shard only, and every shard of the run present unless allow_partial. Error(InvalidArgument)
// naming the file and the field otherwise.
void add_eval_merge_command(CLI::App& app, EvalMergeOptions& o);
void run_eval_merge_command(const EvalMergeOptions& o);

}  // namespace psmnet::cli
