#include "cli/shard.hpp"

#include <cerrno>
#include <climits>
#include <cstdlib>

#include "psmnet/error.hpp"

namespace psmnet::cli {
namespace {

[[noreturn]] void invalid(const std::string& m) { throw Error(ErrorCode::InvalidArgument, m); }

// A whole decimal number in [lo, INT_MAX], else nullopt-like false.
bool parse_int(const std::string& s, long lo, int& out) {
  if (s.empty() || s.size() > 10) return false;
  for (char c : s)
    if (c < '0' || c > '9') return false;
  long v = std::strtol(s.c_str(), nullptr, 10);
  if (v < lo || v > INT_MAX) return false;
  out = int(v);
  return true;
}

int env_int(const EnvLookup& env, const char* name, long lo) {
  const char* v = env(name);
  if (!v) invalid(std::string("--shard auto: ") + name + " is not set");
  int out = 0;
  if (!parse_int(v, lo, out)) invalid(std::string("--shard auto: ") + name + "='" + v + "' is not a whole number >= " + std::to_string(lo));
  return out;
}

Shard checked(int index, int count, const std::string& from) {
  if (count < 1) invalid(from + ": the shard count must be at least 1");
  if (index < 0 || index >= count)
    invalid(from + ": shard index " + std::to_string(index) + " is not in 0.." + std::to_string(count - 1));
  return {index, count};
}

}  // namespace

CLI::Validator whole_number_at_least(long lo) {
  return CLI::Validator(
      [lo](std::string& s) {
        int v = 0;
        return parse_int(s, lo, v) ? std::string()
                                   : "'" + s + "' is not a whole number from " + std::to_string(lo) + " to " +
                                         std::to_string(INT_MAX);
      },
      "INT>=" + std::to_string(lo));
}

void add_shard_options(CLI::App& sub, ShardOptions& o) {
  sub.add_option("--shard", o.spec,
                 "Run only shard K of N (0-based: items K, K+N, ... of the sorted list), or 'auto' from Slurm's "
                 "SLURM_ARRAY_TASK_* or Kubernetes' JOB_COMPLETION_INDEX (with --shard-count)")
      ->each([&o](const std::string&) { o.spec_given = true; });
  sub.add_option("--shard-count", o.shard_count, "With --shard auto and JOB_COMPLETION_INDEX: the number of shards (the Job's completions)")
      ->check(whole_number_at_least(1));
}

Shard resolve_shard(const ShardOptions& o, const EnvLookup& env) {
  if (!o.given()) {
    if (o.shard_count > 0) invalid("--shard-count needs --shard auto");
    return {};
  }
  if (o.spec.find_first_not_of(" \t\r\n") == std::string::npos)
    invalid("--shard '" + o.spec + "' is empty: expected K/N (0 <= K < N, e.g. 0/4) or auto (was it set from an unset variable?)");
  if (o.spec != "auto") {
    if (o.shard_count > 0) invalid("--shard-count goes with --shard auto, not --shard " + o.spec);
    auto slash = o.spec.find('/');
    int k = 0, n = 0;
    if (slash == std::string::npos || !parse_int(o.spec.substr(0, slash), 0, k) || !parse_int(o.spec.substr(slash + 1), 1, n))
      invalid("--shard '" + o.spec + "': expected K/N (0 <= K < N, e.g. 0/4) or auto");
    return checked(k, n, "--shard " + o.spec);
  }
  if (env("SLURM_ARRAY_TASK_ID")) {
    if (o.shard_count > 0) invalid("--shard auto under Slurm takes the count from SLURM_ARRAY_TASK_COUNT: drop --shard-count");
    if (env("SLURM_ARRAY_TASK_STEP") && env_int(env, "SLURM_ARRAY_TASK_STEP", 1) != 1)
      invalid(std::string("--shard auto: SLURM_ARRAY_TASK_STEP=") + env("SLURM_ARRAY_TASK_STEP") +
              ": a stepped array (--array=A-B:S) does not number its tasks 0..N-1; submit with step 1, or use --shard K/N");
    int id = env_int(env, "SLURM_ARRAY_TASK_ID", 0), min = env_int(env, "SLURM_ARRAY_TASK_MIN", 0);
    int count = env_int(env, "SLURM_ARRAY_TASK_COUNT", 1);
    return checked(id - min, count, "--shard auto (Slurm: SLURM_ARRAY_TASK_ID - SLURM_ARRAY_TASK_MIN of SLURM_ARRAY_TASK_COUNT)");
  }
  if (env("JOB_COMPLETION_INDEX")) {
    if (o.shard_count <= 0) invalid("--shard auto with JOB_COMPLETION_INDEX (Kubernetes) needs --shard-count N (the Job's completions)");
    int index = env_int(env, "JOB_COMPLETION_INDEX", 0);
    return checked(index, o.shard_count, "--shard auto (Kubernetes: JOB_COMPLETION_INDEX of --shard-count)");
  }
  invalid("--shard auto: neither SLURM_ARRAY_TASK_ID (Slurm array) nor JOB_COMPLETION_INDEX (Kubernetes Indexed Job) is set");
}

std::string shard_note(const Shard& s, std::size_t selected, std::size_t total) {
  if (s.count == 1) return "";
  return "shard " + std::to_string(s.index) + "/" + std::to_string(s.count) + ": " + std::to_string(selected) + " of " +
         std::to_string(total);
}

}  // namespace psmnet::cli
