// psmnet-cl infer over many pairs, the model loaded once: two folders of images with the same file
// names (--left-dir, --right-dir) or a list file of "left right" lines (--list), into --out-dir.
#pragma once
#include <CLI/CLI.hpp>
#include <string>
#include <vector>

#include "cli/shard.hpp"
#include "psmnet/psmnet.hpp"

namespace psmnet::cli {

struct BatchInputs {
  std::string left_dir, right_dir, list, out_dir, format = "pfm";
  ShardOptions shard;
  bool skip_existing = false;  // leave outputs that exist alone (whatever weights or D made them)
  // Any many-pairs source or output (--left-dir, --right-dir, --list, --out-dir).
  bool has_source() const { return !left_dir.empty() || !right_dir.empty() || !list.empty() || !out_dir.empty(); }
  // The flags that mean many pairs without naming any (--shard, --shard-count, --skip-existing), as
  // "--shard and --skip-existing"; "" when none is given.
  std::string batch_only_flags() const;
  bool active() const { return has_source() || !batch_only_flags().empty(); }
};

struct Pair {
  // The output's path below --out-dir without extension: the left image's file name without extension
  // when all left images share one folder, else its path relative to the list's folder (or, for images
  // outside it, to the deepest folder they all share), e.g. "Motorcycle/im0".
  std::string name;
  std::string left, right;
};

// Registers --left-dir, --right-dir, --list, --out-dir and --format on the infer subcommand.
void add_batch_options(CLI::App& infer, BatchInputs& b);

// The pairs to run, in name order. Throws psmnet::Error for a bad combination of flags, a missing folder
// or list file, a malformed list line, or two pairs that would write the same output. A left image with
// no right image of the same name in --right-dir is kept with right = "" (reported and skipped later).
// List lines: "left right", blank lines and "# comments" (a word starting with '#' ends the line).
std::vector<Pair> collect_pairs(const BatchInputs& b);

// Where pair p's disparity goes: <out-dir>/<name>.<format>.
std::string output_path(const BatchInputs& b, const Pair& p);

// Refuses (psmnet::Error(InvalidArgument)) before anything runs an output that is one of the run's input
// files (an image, the list, the weights) or another output, and an --out-dir that is an existing file.
void check_batch_paths(const BatchInputs& b, const std::vector<Pair>& pairs, const std::string& weights);

// The pairs of this shard (--shard K/N or auto): pairs K, K+N, ... of the sorted list; all when not
// sharded. Apply after collect_pairs, whose collision check covers the whole list.
std::vector<Pair> select_batch_shard(const BatchInputs& b, const std::vector<Pair>& pairs);

// Infers every pair with one model, writing <out-dir>/<name>.<format> (sub-folders made as needed); a pair whose images are missing
// or unreadable, or of different sizes, is named on its line and skipped. A progress bar with ETA on a
// terminal, one line per pair otherwise. Throws psmnet::Error(Io) at the end when any pair was skipped
// (after the others are written); device and checkpoint errors stop the run, and so does an output that
// fails with "No space left on device" (the rest would fail the same way). --skip-existing leaves a pair
// whose output exists alone.
void run_batch(Model& model, const InferOptions& options, const BatchInputs& b, const std::vector<Pair>& pairs);

}  // namespace psmnet::cli
