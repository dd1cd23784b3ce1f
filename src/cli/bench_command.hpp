// psmnet-cl bench: warm-up + N timed inferences of the network at one size on each selected device,
// with the per-layer device time (OpenCL profiling events), FLOPs, bytes, % of the device's measured FMA
// peak, the memory plan against its lower bound, kernel build time, and optionally cold/warm process
// start (--startup). A text report on stdout; --json FILE writes the same numbers.
#pragma once
#include <CLI/CLI.hpp>
#include <string>

namespace psmnet::cli {

struct BenchOptions {
  std::string weights, device, json, model = "auto", precision = "fp32";
  std::string max_memory;  // --max-memory: "" none, else a size (psmnet::parse_memory_size)
  int band_rows = 0;       // --band-rows: forced bands (0: as the budget needs)
  bool compare_whole = false;  // --compare-whole: a banded run also timed whole, in interleaved rounds
  int height = 256, width = 512, max_disparity = 192, repeat = 3, warmup = 1;
  bool align_corners = false;
  bool startup = false;        // also time a second process, with the kernel cache empty and present
  bool startup_probe = false;  // internal: load + one inference, print one JSON line (what --startup runs)
  bool layers = true;          // print the per-layer table
};

void add_bench_command(CLI::App& app, BenchOptions& o);
void run_bench_command(const BenchOptions& o);

}  // namespace psmnet::cli
