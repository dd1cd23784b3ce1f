// psmnet-cl: the command line. Every failure inside the library is a psmnet::Error; it is caught once
// here, printed as one line, and turned into a non-zero exit code.
#include <sys/wait.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "cli/bench_command.hpp"
#include "cli/build_helper.hpp"
#include "cli/eval_command.hpp"
#include "cli/batch_infer.hpp"
#include "cli/cli_io.hpp"
#include "cli/infer_outputs.hpp"
#include "cli/path_guard.hpp"
#include "cli/selftest_command.hpp"
#include "io/array_io.hpp"
#include "psmnet/psmnet.hpp"

namespace fs = std::filesystem;
using psmnet::Error;
using psmnet::ErrorCode;

using namespace psmnet::cli;

namespace {

// An Error exits with psmnet::exit_code(e.code()) (3, 4 or 5: include/psmnet/error.hpp).
enum ExitCode { kOk = 0, kUsage = 2, kInternal = 6 };

// An OpenCL failure may be a broken driver or kernel cache: point at the check, after the first line
// (build errors carry their log below it).
std::string with_hint(const Error& e) {
  std::string m = e.what();
  if (e.code() != ErrorCode::OpenCL) return m;
  const std::string hint = " (to check this device's kernels: psmnet-cl selftest)";
  const auto nl = m.find('\n');
  return nl == std::string::npos ? m + hint : m.substr(0, nl) + hint + m.substr(nl);
}

// what() of an exception that is not ours (cv::Exception ends in a newline) as one line.
std::string one_line(std::string s) {
  while (!s.empty() && (s.back() == '\n' || s.back() == '\r' || s.back() == ' ')) s.pop_back();
  for (char& c : s)
    if (c == '\n' || c == '\r') c = ' ';
  return s;
}

std::string mib(std::size_t bytes) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.1f MiB", double(bytes) / (1 << 20));
  return buf;
}

std::string gib_text(std::size_t bytes) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.2f GiB", double(bytes) / double(1ull << 30));
  return buf;
}

// plan in bands (or --max-memory): what will run, the bands, their halo and memory, and the compute against a whole run.
void print_execution(const psmnet::MemoryReport& r) {
  std::cout << "  budget:       " << gib_text(r.budget_bytes) << (r.device_name.empty() ? "" : " on " + r.device_name) << "\n";
  if (!r.fits_device) {
    std::cout << "  execution:    does not fit: " << r.fit_problem << "\n";
    return;
  }
  std::cout << "  execution:    " << r.execution << "\n";
  if (r.bands > 0)
    std::cout << "  bands:        " << r.bands << " of " << r.band_rows << " rows at 1/4 resolution (" << 4 * r.band_rows
              << " image rows), halo " << r.halo_rows << " rows, window " << r.window_rows << " rows\n"
              << "  per band:     arena " << mib(r.band_arena_bytes) << "; features arena " << mib(r.features_arena_bytes)
              << " (before the bands)\n"
              << "  compute:      " << r.compute_ratio << "x a whole-image run\n";
  std::cout << "  device total: " << gib_text(r.total_bytes) << " (the larger arena + weights + images)\n";
}

// Runs this executable again with `args` (stdout and stderr shared) and returns its exit status.
int run_self(const std::vector<std::string>& args) {
  std::vector<char*> argv{const_cast<char*>("/proc/self/exe")};
  for (auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  std::cout << std::flush;
  const pid_t pid = fork();
  if (pid < 0) throw Error(ErrorCode::Device, "fork failed: " + std::string(std::strerror(errno)));
  if (pid == 0) {
    execv("/proc/self/exe", argv.data());
    _exit(127);
  }
  int status = 0;
  while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  return WIFEXITED(status) ? WEXITSTATUS(status) : kInternal;
}

}  // namespace

int main(int argc, char** argv) {
  enforce_decode_cap(argv);
  psmnet::io::remove_temporaries_on_signal();
  CLI::App app{"psmnet-cl: PSMNet stereo disparity on OpenCL devices"};
  app.require_subcommand(1);
  app.set_version_flag("--version", std::string("psmnet-cl ") + PSMNET_VERSION);

  // devices
  auto* devices = app.add_subcommand("devices", "List OpenCL devices with the index --device takes");
  bool devices_peak = false;
  std::string devices_device;
  auto* peak_flag = devices->add_flag("--peak", devices_peak, "Also measure each device's FMA peak GFLOP/s (a microbenchmark kernel, ~1 s per device, each in a process of its own)");
  devices->add_option("--device", devices_device, "With --peak: only this device (index or name substring)")->needs(peak_flag);
  devices->footer("Example: psmnet-cl devices --peak --device 0");

  // plan
  int plan_h = 0, plan_w = 0, plan_d = 192;
  std::string plan_model = "stackhourglass", plan_device;
  bool plan_json = false;
  auto* plan = app.add_subcommand("plan", "Print the device memory plan for an input size (no weights needed)");
  plan->add_option("--height", plan_h, "Image height in pixels")->required();
  plan->add_option("--width", plan_w, "Image width in pixels")->required();
  plan->add_option("--max-disparity", plan_d, "Maximum disparity D (multiple of 4; of 16 for stackhourglass; at most 1024)")
      ->capture_default_str();
  plan->add_option("--model", plan_model, "stackhourglass or basic")
      ->check(CLI::IsMember(psmnet::architecture_names(/*with_auto=*/false)))
      ->capture_default_str();
  plan->add_option("--device", plan_device, "Device index or name substring (default: the first GPU, else the first CPU)");
  std::string plan_precision = "fp32";
  plan->add_option("--precision", plan_precision, "fp32 (default) or fp16-storage: most of the 3D part's tensors held as half, arithmetic in float (about half the arena)")->check(CLI::IsMember(std::vector<std::string>{"fp32", "fp16-storage"}));
  std::string plan_max_memory;
  int plan_band_rows = 0;
  plan->add_option("--max-memory", plan_max_memory, "Device memory budget (bytes, or with K, M, G: 2G, 300M): above it the 3D part runs exactly in bands of rows");
  plan->add_option("--band-rows", plan_band_rows, "Force bands of this many rows at 1/4 resolution (>= 4)");
  plan->add_flag("--json", plan_json,
                 "Print JSON: arena_bytes, lower_bound_bytes, unshared_bytes, weights_bytes, device, fits_device, fit_problem, execution (bands, halo, memory per band, compute ratio)");
  plan->footer("Example: psmnet-cl plan --height 384 --width 1248 --max-disparity 192 --json");

  // infer
  std::string weights, left_path, right_path, out_path, model_name = "auto", device;
  int max_disp = 192;
  bool align_corners = false;
  std::string precision = "fp32";
  auto* infer = app.add_subcommand("infer", "Compute the disparity of a rectified stereo pair");
  infer->add_option("--weights", weights, "PyTorch checkpoint (*.tar from torch.save, zip or legacy format)")->required();
  infer->add_option("--left", left_path, "Left image");
  infer->add_option("--right", right_path, "Right image");
  infer->add_option("--out", out_path, "Output disparity: .pfm (float32), .png (KITTI uint16 = d*256), .npy (float32)");
  infer->add_option("--max-disparity", max_disp, "Maximum disparity D (multiple of 4; of 16 for stackhourglass; at most 1024)")
      ->capture_default_str();
  infer->add_flag("--align-corners", align_corners,
                  "Upsample with align_corners=True (checkpoints trained under PyTorch 0.4.0, e.g. the original KITTI release)");
  infer->add_option("--model", model_name, "auto, stackhourglass or basic")
      ->check(CLI::IsMember(psmnet::architecture_names()))
      ->capture_default_str();
  infer->add_option("--device", device, "Device index or name substring (default: the first GPU, else the first CPU)");
  bool build_helper = false, no_build_helper = false;
  auto* helper_on = infer->add_flag("--build-helper", build_helper,
                                    "On a first run (empty kernel cache) always also compile in a helper process that "
                                    "goes through the network from its other end (default: only when no earlier run "
                                    "built this device's kernels and a second CPU is idle; more CPU in all)");
  infer->add_flag("--no-build-helper", no_build_helper, "Never start the first-run helper process")->excludes(helper_on);
  infer->add_option("--precision", precision, "fp32 (default) or fp16-storage: most of the 3D part's tensors held as half, arithmetic in float (about half the arena)")->check(CLI::IsMember(std::vector<std::string>{"fp32", "fp16-storage"}));
  std::string infer_max_memory;
  int infer_band_rows = 0;
  infer->add_option("--max-memory", infer_max_memory, "Device memory budget (bytes, or with K, M, G: 2G, 300M): above it the 3D part runs exactly in bands of rows (psmnet-cl plan --max-memory shows how)");
  infer->add_option("--band-rows", infer_band_rows, "Force bands of this many rows at 1/4 resolution (>= 4), e.g. to compare with a whole-image run");
  psmnet::cli::InferOutputs extra;
  extra.add_options(*infer);
  BatchInputs batch;
  add_batch_options(*infer, batch);
  infer->footer("Example: psmnet-cl infer --weights pretrained_model_KITTI2015.tar --left L.png --right R.png --out disp.png\n"
                "Many pairs: psmnet-cl infer --weights CKPT --left-dir image_2 --right-dir image_3 --out-dir disp --format png");

  psmnet::cli::EvalOptions eval_options;
  psmnet::cli::add_eval_command(app, eval_options);
  psmnet::cli::EvalMergeOptions eval_merge_options;
  psmnet::cli::add_eval_merge_command(app, eval_merge_options);
  psmnet::cli::BenchOptions bench_options;
  psmnet::cli::add_bench_command(app, bench_options);

  // tune
  psmnet::TuneOptions tune_options;
  std::string tune_model = "stackhourglass";
  auto* tune = app.add_subcommand("tune", "Time candidate register tiles of every layer class on a device and store the fastest in the tile cache");
  tune->add_option("--height", tune_options.height, "Image height whose layer shapes are timed")->capture_default_str();
  tune->add_option("--width", tune_options.width, "Image width whose layer shapes are timed")->capture_default_str();
  tune->add_option("--max-disparity", tune_options.max_disparity, "Maximum disparity D")->capture_default_str();
  tune->add_option("--model", tune_model, "stackhourglass or basic")
      ->check(CLI::IsMember(psmnet::architecture_names(/*with_auto=*/false)))
      ->capture_default_str();
  tune->add_option("--device", tune_options.device, "Device index or name substring (default: the first GPU, else the first CPU)");
  tune->add_option("--cache", tune_options.cache_path,
                   "Tile cache file (default: $PSMNET_TILE_CACHE, else ~/.cache/psmnet-cl/tiles.json); infer, eval and bench read it");
  tune->add_option("--only", tune_options.only, "Tune only the layer classes whose name contains this, e.g. 'deconv3d'");
  tune->add_flag("--build-only", tune_options.build_only,
                 "Build every candidate's kernel program and time none (does the driver compile them all?); writes no cache");
  tune->footer("Example: psmnet-cl tune --height 384 --width 1248 --max-disparity 192");

  psmnet::cli::SelftestOptions selftest_options;
  auto* selftest = psmnet::cli::add_selftest_command(app, selftest_options);
  psmnet::cli::WarmOptions warm_options;
  auto* warm = psmnet::cli::add_warm_command(app, warm_options);

  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::cerr << "psmnet-cl: " << e.what() << " (see --help)\n";
    return kUsage;
  }

  try {
    if (*devices) {
      psmnet::DeviceListing found = psmnet::discover_devices();
      auto& list = found.devices;
      if (list.empty())
        throw Error(ErrorCode::Device, "no OpenCL device found (" +
                                           (found.notes.empty() ? "is pocl-opencl-icd installed?" : found.notes.front()) + ")");
      if (devices_device.empty())  // not again in the per-device child of --peak
        for (auto& note : found.notes) std::cerr << "psmnet-cl: note: " << note << "\n";
      auto describe = [&](const psmnet::DeviceDescription& d) {
        std::cout << d.index << ": " << d.platform << " / " << d.name << " [" << d.type << ", "
                  << mib(d.global_mem_bytes);
        if (d.class_forced) std::cout << ", " << d.device_class << " class forced";
        std::cout << "]" << (d.is_default ? " (default)" : "");
      };
      if (!devices_device.empty()) {  // --peak --device: this device, measured in this process
        psmnet::PeakReport p = psmnet::measure_peak(devices_device);
        describe(list.at(std::size_t(p.device_index)));
        std::cout << " FMA peak " << std::fixed << std::setprecision(1) << p.gflops << " GFLOP/s\n" << std::flush;
      } else if (devices_peak) {
        // Each device in a process of its own: with two runtimes loaded in one process, the other one's
        // worker threads took up to half of a CPU device's measured peak.
        for (auto& d : list)
          if (int rc = run_self({"devices", "--peak", "--device", std::to_string(d.index)}); rc != 0) return rc;
      } else {
        for (auto& d : list) {
          describe(d);
          std::cout << "\n";
        }
      }
    } else if (*plan) {
      const std::size_t budget = plan_max_memory.empty() ? 0 : psmnet::parse_memory_size(plan_max_memory);
      auto r = psmnet::plan_memory(parse_arch(plan_model), plan_h, plan_w, plan_d, plan_device,
                                    psmnet::parse_precision(plan_precision), budget, plan_band_rows);
      // What runs: whole (the old "device: fits" line), or the bands, or the one-line refusal.
      const bool banded_answer = r.bands > 0 || budget > 0 || plan_band_rows != 0;
      // arena 0: not planned, the input is beyond the kernels' int indexing (fit_problem says so).
      const bool planned = r.arena_bytes > 0;
      auto bytes_or_null = [&](std::size_t b) { return planned ? nlohmann::json(b) : nlohmann::json(nullptr); };
      if (plan_json) {
        nlohmann::json j{{"precision", plan_precision},
                         {"arena_bytes", bytes_or_null(r.arena_bytes)},
                         {"lower_bound_bytes", bytes_or_null(r.lower_bound_bytes)},
                         {"unshared_bytes", bytes_or_null(r.unshared_bytes)},
                         {"weights_bytes", r.weights_bytes}};
        // The device verdict the text prints; null when no device was consulted.
        const bool consulted = !r.device_name.empty();
        j["device"] = consulted ? nlohmann::json(r.device_name) : nlohmann::json(nullptr);
        j["fits_device"] = consulted ? nlohmann::json(r.fits_device) : nlohmann::json(nullptr);
        j["fit_problem"] = consulted ? nlohmann::json(r.fit_problem) : nlohmann::json(nullptr);
        if (consulted) {
          nlohmann::json e{{"summary", r.execution}, {"budget_bytes", r.budget_bytes}, {"bands", r.bands},
                           {"fits_whole", r.fits_whole}, {"total_bytes", r.total_bytes},
                           {"compute_ratio", r.compute_ratio}};
          if (r.bands > 0) {
            e["band_rows"] = r.band_rows, e["halo_rows"] = r.halo_rows, e["window_rows"] = r.window_rows;
            e["features_arena_bytes"] = r.features_arena_bytes, e["band_arena_bytes"] = r.band_arena_bytes;
          }
          j["execution"] = e;
        }
        std::cout << j.dump(2) << "\n";
      } else if (!planned) {
        std::cout << plan_model << " " << plan_w << "x" << plan_h << " D=" << plan_d << ", " << plan_precision << "\n"
                  << "  weights:      " << r.weights_bytes << " bytes (" << mib(r.weights_bytes) << ")\n";
        if (banded_answer)
          std::cout << "  whole image:  beyond the kernels' 32-bit offsets (not planned)\n";
        else
          std::cout << "  device:       does not fit: " << r.fit_problem << "\n";
      } else {
        std::cout << plan_model << " " << plan_w << "x" << plan_h << " D=" << plan_d << ", " << plan_precision << "\n"
                  << "  arena:        " << r.arena_bytes << " bytes (" << mib(r.arena_bytes) << ")\n"
                  << "  lower bound:  " << r.lower_bound_bytes << " bytes (" << mib(r.lower_bound_bytes) << ")\n"
                  << "  no sharing:   " << r.unshared_bytes << " bytes (" << mib(r.unshared_bytes) << ")\n"
                  << "  weights:      " << r.weights_bytes << " bytes (" << mib(r.weights_bytes) << ")\n"
                  << "  arena / lower bound: " << double(r.arena_bytes) / double(r.lower_bound_bytes) << "\n";
        if (!r.device_name.empty() && !banded_answer)
          std::cout << "  device:       " << (r.fits_device ? r.device_name + ": fits" : "does not fit: " + r.fit_problem)
                    << "\n";
      }
      if (!plan_json && !r.device_name.empty() && banded_answer) print_execution(r);
    } else if (*infer) {
      psmnet::ModelOptions mo;
      mo.device = device;
      mo.architecture = parse_arch(model_name);
      mo.precision = psmnet::parse_precision(precision);
      psmnet::InferOptions io;
      io.max_disparity = max_disp;
      io.align_corners = align_corners;
      io.max_memory_bytes = infer_max_memory.empty() ? 0 : psmnet::parse_memory_size(infer_max_memory);
      io.band_rows = infer_band_rows;
      if (batch.active()) {
        if (!left_path.empty() || !right_path.empty() || !out_path.empty()) {
          if (batch.has_source())
            throw Error(ErrorCode::InvalidArgument, "give one pair (--left, --right, --out) or many (--left-dir/--list, --out-dir), not both");
          const std::string flags = batch.batch_only_flags();
          throw Error(ErrorCode::InvalidArgument, flags + (flags.find(' ') == std::string::npos ? " is" : " are") +
                                                      " for many pairs (--left-dir and --right-dir, or --list, with --out-dir), not for one pair (--left, --right, --out)");
        }
        if (extra.wants_any())
          throw Error(ErrorCode::InvalidArgument, "--color, --confidence, --depth and --ply name one file: use them with a single pair");
        // Everything that needs no weights is checked before the checkpoint is read.
        psmnet::check_input_size(mo.architecture, 0, 0, max_disp);
        resolve_shard(batch.shard, [](const char* n) { return std::getenv(n); });  // before the list is read
        std::vector<Pair> all_pairs = collect_pairs(batch);
        check_batch_paths(batch, all_pairs, weights);
        std::vector<Pair> pairs = select_batch_shard(batch, all_pairs);
        psmnet::cli::FirstRun first_run(psmnet::cli::HelperMode::Off, {});  // progress line only
        first_run.prepare(mo);
        psmnet::Model model(weights, mo);
        run_batch(model, io, batch, pairs);
        return kOk;
      }
      if (left_path.empty() || right_path.empty() || out_path.empty())
        throw Error(ErrorCode::InvalidArgument, "infer needs --left, --right and --out (or --left-dir, --right-dir and --out-dir, or --list and --out-dir)");
      check_output_path(out_path);
      {
        // No output may overwrite an input or another output.
        PathGuard guard;
        guard.input("--left", left_path);
        guard.input("--right", right_path);
        guard.input("--weights", weights);
        guard.input("--calib", extra.calib);
        guard.output("--out", out_path);
        guard.output("--color", extra.color);
        guard.output("--confidence", extra.confidence);
        guard.output("--depth", extra.depth);
        guard.output("--ply", extra.ply);
      }
      extra.validate();
      psmnet::check_input_size(mo.architecture, 0, 0, max_disp);
      cv::Mat left = read_image(left_path);
      cv::Mat right = read_image(right_path);
      if (left.size() != right.size())
        throw Error(ErrorCode::InvalidArgument, "left and right images differ in size: " + std::to_string(left.cols) +
                                                    "x" + std::to_string(left.rows) + " vs " +
                                                    std::to_string(right.cols) + "x" + std::to_string(right.rows));
      psmnet::check_input_size(mo.architecture, left.rows, left.cols, max_disp);
      extra.set_image_size(left.cols, left.rows, max_disp);
      using psmnet::cli::HelperMode;
      // Declared before the Model: its helper is stopped after the Model is gone.
      psmnet::cli::FirstRun first_run(build_helper ? HelperMode::On : no_build_helper ? HelperMode::Off : HelperMode::Auto,
                                      {weights, model_name, device, left.rows, left.cols, max_disp, align_corners, 0, precision});
      first_run.prepare(mo);
      if (isatty(2))  // a progress line per band on a terminal
        mo.on_band = [](int band, int bands) { std::fprintf(stderr, "\r\033[Kband %d/%d", band + 1, bands); };
      auto t0 = std::chrono::steady_clock::now();
      psmnet::Model model(weights, mo);
      // Bands: what will happen, before minutes of work (a refusal is one line: infer throws it).
      const psmnet::MemoryReport plan = model.memory(left.rows, left.cols, io);
      const bool banded = plan.fits_device && plan.bands > 0;
      if (plan.fits_device && (banded || io.max_memory_bytes > 0 || io.band_rows != 0))
        std::fprintf(stderr, "%dx%d D=%d: %s (%s of device memory)\n", left.cols, left.rows, max_disp,
                     plan.execution.c_str(), gib_text(plan.total_bytes).c_str());
      auto t1 = std::chrono::steady_clock::now();
      psmnet::InferResult res;
      if (extra.wants_confidence())
        res = model.infer_full(left, right, io);
      else
        res.disparity = model.infer(left, right, io);
      const cv::Mat& disp = res.disparity;
      auto t2 = std::chrono::steady_clock::now();
      if (isatty(2) && banded) std::fprintf(stderr, "\r\033[K");  // the last band's progress line
      write_disparity(out_path, disp);
      extra.write(left, disp, res.confidence, max_disp);
      first_run.succeeded();
      double mn, mx;
      cv::minMaxLoc(disp, &mn, &mx);
      std::fprintf(stderr, "%s: %dx%d, %s model on %s, load %.2f s (kernel builds %.2f s), infer %.2f s, disparity %.2f..%.2f\n",
                   out_path.c_str(), left.cols, left.rows, psmnet::architecture_name(model.architecture()),
                   model.device().name.c_str(), std::chrono::duration<double>(t1 - t0).count(),
                   model.kernel_build_seconds(), std::chrono::duration<double>(t2 - t1).count(), mn, mx);
    } else if (*tune) {
      tune_options.architecture = parse_arch(tune_model);
      bool header = false;
      psmnet::TuneReport r = psmnet::tune(tune_options, [&](const psmnet::TunedLayerClass& c) {
        if (tune_options.build_only) {
          std::printf("%-26s %-40s %d candidates built\n", c.key.c_str(), c.example.c_str(), c.candidates);
          for (const auto& why : c.skipped) std::printf("  skipped (the device cannot build it): %s\n", why.c_str());
          return;
        }
        if (!header)
          std::printf("%-26s %-40s %10s %10s %7s  %s\n", "layer class", "(timed at)", "default ms", "best ms", "gain", "best tiles");
        header = true;
        std::printf("%-26s %-40s %10.3f %10.3f %6.2fx  %s\n", c.key.c_str(), c.example.c_str(), c.default_ms, c.best_ms,
                    c.best_ms > 0 ? c.default_ms / c.best_ms : 0.0, c.best_tiles.c_str());
        for (const auto& why : c.skipped) std::printf("  skipped (the device cannot run it): %s\n", why.c_str());
        std::fflush(stdout);
      });
      if (tune_options.build_only) {
        int built = 0;
        for (const auto& c : r.layers) built += c.candidates;
        std::printf("%d candidates of %zu layer classes built on %s (none timed, no cache written)\n", built,
                    r.layers.size(), r.device_name.c_str());
      } else {
        std::printf("%zu layer classes tuned on %s, written to %s\n", r.layers.size(), r.device_name.c_str(),
                    r.cache_path.c_str());
      }
    } else if (app.got_subcommand("bench")) {
      psmnet::cli::run_bench_command(bench_options);
    } else if (app.got_subcommand("eval")) {
      psmnet::cli::run_eval_command(eval_options);
    } else if (*selftest) {
      return psmnet::cli::run_selftest_command(selftest_options);
    } else if (app.got_subcommand("eval-merge")) {
      psmnet::cli::run_eval_merge_command(eval_merge_options);
    } else if (*warm) {
      return psmnet::cli::run_warm_command(warm_options);
    }
  } catch (const Error& e) {
    std::cerr << "psmnet-cl: " << with_hint(e) << "\n";
    return psmnet::exit_code(e.code());
  } catch (const std::bad_alloc&) {
    std::cerr << "psmnet-cl: out of host memory\n";
    return kInternal;
  } catch (const std::exception& e) {
    std::cerr << "psmnet-cl: internal error: " << one_line(e.what()) << "\n";
    return kInternal;
  }
  return kOk;
}
