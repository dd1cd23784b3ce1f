// Sharding a sorted list of work items (pairs, samples) over the tasks of an array job:
// shard K/N takes items K, K+N, K+2N, ... (0-based). "auto" reads the scheduler's variables:
//   Slurm job arrays     index = SLURM_ARRAY_TASK_ID - SLURM_ARRAY_TASK_MIN, count = SLURM_ARRAY_TASK_COUNT
//                        (SLURM_ARRAY_TASK_STEP other than 1 is refused: the ids would not be 0..N-1)
//   Kubernetes Indexed   index = JOB_COMPLETION_INDEX, count = --shard-count (the Job's completions)
#pragma once
#include <CLI/CLI.hpp>
#include <cstddef>
#include <functional>
#include <string>
#include <vector>

namespace psmnet::cli {

struct Shard {
  int index = 0, count = 1;  // 0 <= index < count
};

struct ShardOptions {
  std::string spec;     // "K/N" or "auto" (unset: everything)
  int shard_count = 0;  // --shard-count, for auto with JOB_COMPLETION_INDEX
  // Whether --shard was on the command line at all: `--shard ""` (an unset "$SLURM_SHARD") is given, and
  // refused as malformed, not taken as "no sharding".
  bool spec_given = false;
  bool given() const { return spec_given || !spec.empty(); }
};

// Registers --shard and --shard-count on a subcommand.
void add_shard_options(CLI::App& sub, ShardOptions& o);

// A CLI11 check for a whole number in [lo, INT_MAX] with our wording ("--FLAG 'abc' is not a whole number
// >= 1"), instead of CLI11's range text with a 300-digit double bound.
CLI::Validator whole_number_at_least(long lo);

// Looks a variable up (std::getenv in the CLI; a map in tests).
using EnvLookup = std::function<const char*(const char*)>;

// The shard o asks for; throws Error(InvalidArgument) naming the flag or variable that is wrong.
Shard resolve_shard(const ShardOptions& o, const EnvLookup& env);

// Items index, index + count, ... of items (already in their sorted order).
template <class T>
std::vector<T> select_shard(const std::vector<T>& items, const Shard& s) {
  std::vector<T> out;
  for (std::size_t i = std::size_t(s.index); i < items.size(); i += std::size_t(s.count)) out.push_back(items[i]);
  return out;
}

// "shard 2/3: 3 of 7" for the run's header line ("" when not sharded).
std::string shard_note(const Shard& s, std::size_t selected, std::size_t total);

}  // namespace psmnet::cli
