// psmnet-cl eval: runs a checkpoint over a benchmark's training split (KITTI 2015/2012, Scene Flow,
// Middlebury) and reports EPE, D1 and bad-1/2/3, for all and for non-occluded pixels.
#pragma once
#include <CLI/CLI.hpp>

namespace psmnet::cli {

// Registers the "eval" subcommand and its options on app.
void add_eval_command(CLI::App& app);

// Runs it (call when app.got_subcommand("eval")). Every failure is a psmnet::Error; samples whose files
// are missing or unreadable are skipped, listed at the end, and then reported as an Error(Io) (exit 3)
// after the CSV and JSON of the others are written.
void run_eval_command();

}  // namespace psmnet::cli
