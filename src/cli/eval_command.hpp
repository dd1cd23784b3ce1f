// psmnet-cl eval: runs a checkpoint over a benchmark's training split (KITTI 2015/2012, Scene Flow,
// Middlebury) and reports EPE, D1 and bad-1/2/3, for all and for non-occluded pixels.
#pragma once
#include <CLI/CLI.hpp>
#include <string>

namespace psmnet::cli {

struct EvalOptions {
  std::string dataset, root, weights, device, out_dir, json;
  int max_disparity = 192;
  bool align_corners = false;
  int limit = 0;
};

// Registers the "eval" subcommand on app; its options are parsed into o (which must outlive parsing).
void add_eval_command(CLI::App& app, EvalOptions& o);

// Runs it (call when app.got_subcommand("eval")). Every failure is a psmnet::Error; samples whose files
// are missing or unreadable are skipped, listed at the end, and then reported as an Error(Io) (exit 3)
// after the CSV and JSON of the others are written.
void run_eval_command(const EvalOptions& o);

}  // namespace psmnet::cli
