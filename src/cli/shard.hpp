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
  std::string spec;     // "" (everything), "K/N" or "auto"
  int shard_count = 0;  // --shard-count, for auto with JOB_COMPLETION_INDEX
};

// Registers --shard and --shard-count on a subcommand.
void add_shard_options(CLI::App& sub, ShardOptions& o);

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
