#include "cli/bench_command.hpp"

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "cli/cli_io.hpp"
#include "cli/path_guard.hpp"
#include "io/array_io.hpp"
#include "psmnet/psmnet.hpp"

extern char** environ;

namespace fs = std::filesystem;

namespace psmnet::cli {
namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// A deterministic textured pair: the right image is noise, the left the same noise shifted by 1/16 of
// the width (time does not depend on the content; a real shift keeps the disparities plausible).
void synthetic_pair(int h, int w, cv::Mat& left, cv::Mat& right) {
  right.create(h, w, CV_8UC3);
  cv::RNG rng(20181);
  rng.fill(right, cv::RNG::UNIFORM, 0, 256);
  left.create(h, w, CV_8UC3);
  const int shift = std::max(1, w / 16);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) left.at<cv::Vec3b>(y, x) = right.at<cv::Vec3b>(y, std::max(0, x - shift));
}

psmnet::ModelOptions model_options(const BenchOptions& o, const std::string& device, bool profiling) {
  psmnet::ModelOptions mo;
  mo.device = device;
  mo.architecture = parse_arch(o.model);
  mo.profiling = profiling;
  mo.precision = psmnet::parse_precision(o.precision);
  return mo;
}

psmnet::InferOptions infer_options(const BenchOptions& o) {
  psmnet::InferOptions io;
  io.max_disparity = o.max_disparity;
  io.align_corners = o.align_corners;
  io.max_memory_bytes = o.max_memory.empty() ? 0 : psmnet::parse_memory_size(o.max_memory);
  io.band_rows = o.band_rows;
  return io;
}

// What one device measured.
struct DeviceResult {
  psmnet::DeviceDescription device;
  psmnet::Architecture architecture = psmnet::Architecture::Auto;
  std::string tile_cache;  // the tile cache file used ("" = built-in tiles)
  std::string tile_cache_note;  // "" or why the tiles are those of another driver version
  std::string tile_database_entry;  // "" or the shipped database entry used for the classes the cache lacks
  int database_classes = 0;
  int tuned_classes = 0;
  std::vector<double> times;
  std::vector<double> whole_times;  // --compare-whole: the whole-image runs, one after each banded run
  double load_s = 0, build_s = 0, first_infer_s = 0;
  psmnet::PeakReport peak;
  psmnet::MemoryReport memory;
  std::vector<psmnet::LayerProfile> layers;  // seconds = median over the timed runs
  nlohmann::json startup;                    // --startup: cold/warm second-process times
};

// --startup: this program again, in a new process (`bench --startup-probe`), wall time from spawn to
// exit. cache_dir non-empty: the kernel cache pointed at it (an empty folder = a cold start): PoCL's own, or
// psmnet-cl's program binary cache for other drivers.
double spawn_probe(const BenchOptions& o, int device_index, bool is_pocl, const std::string& cache_dir,
                   nlohmann::json& reply) {
  std::vector<std::string> args = {"psmnet-cl", "bench", "--startup-probe", "--weights", o.weights,
                                   "--height", std::to_string(o.height), "--width", std::to_string(o.width),
                                   "--max-disparity", std::to_string(o.max_disparity), "--model", o.model,
                                   "--device", std::to_string(device_index), "--precision", o.precision};
  if (o.align_corners) args.push_back("--align-corners");
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  std::vector<std::string> env_strings;
  const std::string var = is_pocl ? "POCL_CACHE_DIR=" : "PSMNET_PROGRAM_CACHE=";
  for (char** e = environ; *e; ++e)
    if (cache_dir.empty() || std::strncmp(*e, var.c_str(), var.size()) != 0) env_strings.emplace_back(*e);
  if (!cache_dir.empty()) env_strings.push_back(var + cache_dir);
  std::vector<char*> envp;
  for (auto& e : env_strings) envp.push_back(e.data());
  envp.push_back(nullptr);

  const fs::path out_file = fs::temp_directory_path() / ("psmnet-bench-probe-" + std::to_string(::getpid()) + ".json");
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, out_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
  const auto t0 = Clock::now();
  pid_t pid = 0;
  const int rc = posix_spawn(&pid, "/proc/self/exe", &actions, nullptr, argv.data(), envp.data());
  posix_spawn_file_actions_destroy(&actions);
  if (rc != 0) throw Error(ErrorCode::Io, std::string("bench --startup: cannot start a second process: ") + std::strerror(rc));
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  const double wall = since(t0);
  std::string text;
  {
    std::ifstream in(out_file);
    std::getline(in, text);
  }
  std::error_code ec;
  fs::remove(out_file, ec);
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0)
    throw Error(ErrorCode::Device, "bench --startup: the second process failed (status " + std::to_string(status) + ")");
  reply = nlohmann::json::parse(text, nullptr, false);
  if (reply.is_discarded()) throw Error(ErrorCode::Device, "bench --startup: the second process printed no result");
  return wall;
}

nlohmann::json measure_startup(const BenchOptions& o, int device_index, bool is_pocl) {
  nlohmann::json j;
  nlohmann::json reply;
  {
    // Cold: the kernel cache (PoCL's, or the program binary cache) in a fresh empty folder (removed
    // afterwards); then warm with the user's cache, which the cold run does not fill.
    char tmpl[] = "/tmp/psmnet-bench-cold-XXXXXX";
    if (!::mkdtemp(tmpl)) throw Error(ErrorCode::Io, "bench --startup: cannot create a temporary folder");
    const double cold = spawn_probe(o, device_index, is_pocl, tmpl, reply);
    std::error_code ec;
    fs::remove_all(tmpl, ec);
    j["cold_start_s"] = cold;
    j["cold_build_s"] = reply.value("build_s", 0.0);
    j["cold_first_infer_s"] = reply.value("first_infer_s", 0.0);
  }
  const double warm = spawn_probe(o, device_index, is_pocl, "", reply);
  j["warm_start_s"] = warm;
  j["warm_build_s"] = reply.value("build_s", 0.0);
  j["warm_load_s"] = reply.value("load_s", 0.0);
  j["warm_first_infer_s"] = reply.value("first_infer_s", 0.0);
  return j;
}

DeviceResult bench_device(const BenchOptions& o, const std::string& selector, const cv::Mat& left, const cv::Mat& right) {
  DeviceResult r;
  const psmnet::InferOptions io = infer_options(o);
  auto t0 = Clock::now();
  psmnet::Model model(o.weights, model_options(o, selector, true));
  r.load_s = since(t0);
  r.build_s = model.kernel_build_seconds();
  r.device = model.device();
  r.architecture = model.architecture();
  r.tile_cache = model.tile_cache_path();
  r.tuned_classes = model.tuned_layer_classes();
  r.tile_cache_note = model.tile_cache_note();
  r.tile_database_entry = model.tile_database_entry();
  r.database_classes = model.database_layer_classes();
  t0 = Clock::now();
  (void)model.infer(left, right, io);
  r.first_infer_s = since(t0);
  for (int i = 1; i < o.warmup; ++i) (void)model.infer(left, right, io);
  // --compare-whole: a second Model runs the whole image (its own plan and arena, so neither run
  // re-plans), warmed up as this one, each of its runs right after a banded one (the host's drift hits both).
  std::unique_ptr<psmnet::Model> whole;
  psmnet::InferOptions whole_io = io;
  whole_io.max_memory_bytes = 0, whole_io.band_rows = 0;
  if (o.compare_whole) {
    const psmnet::MemoryReport banded = model.memory(o.height, o.width, io), w = model.memory(o.height, o.width, whole_io);
    if (banded.bands == 0)
      throw Error(ErrorCode::InvalidArgument, "--compare-whole: this run is not banded (" + banded.execution +
                                                  "); give --max-memory or --band-rows");
    if (w.bands != 0 || !w.fits_device)
      throw Error(ErrorCode::Device, "--compare-whole: the whole image does not fit the device (" + w.execution + ")");
    whole = std::make_unique<psmnet::Model>(o.weights, model_options(o, selector, true));
    for (int i = 0; i < std::max(1, o.warmup); ++i) (void)whole->infer(left, right, whole_io);
  }
  std::vector<std::vector<psmnet::LayerProfile>> runs;
  for (int i = 0; i < o.repeat; ++i) {
    t0 = Clock::now();
    (void)model.infer(left, right, io);
    r.times.push_back(since(t0));
    runs.push_back(model.last_profile());
    if (whole) {
      t0 = Clock::now();
      (void)whole->infer(left, right, whole_io);
      r.whole_times.push_back(since(t0));
    }
  }
  r.layers = runs.at(0);
  for (std::size_t k = 0; k < r.layers.size(); ++k) {
    std::vector<double> s;
    for (const auto& run : runs) s.push_back(run.at(k).seconds);
    r.layers[k].seconds = median(s);
    for (std::size_t j = 0; j < r.layers[k].kernels.size(); ++j) {
      std::vector<double> ks;
      for (const auto& run : runs)
        if (j < run.at(k).kernels.size()) ks.push_back(run.at(k).kernels[j].seconds);
      r.layers[k].kernels[j].seconds = median(ks);
    }
  }
  r.memory = model.memory(o.height, o.width, io);
  r.peak = psmnet::measure_peak(std::to_string(r.device.index));
  if (o.startup) r.startup = measure_startup(o, r.device.index, r.device.platform.find("Portable") != std::string::npos);
  return r;
}

double pct_of(double gflops, double peak) { return peak > 0 ? 100.0 * gflops / peak : 0.0; }

nlohmann::json to_json(const DeviceResult& r) {
  const double med = median(r.times);
  double flops = 0, performed = 0, kernel_s = 0;
  std::size_t bytes = 0;
  nlohmann::json layers = nlohmann::json::array();
  for (const auto& l : r.layers) {
    flops += l.flops, performed += l.performed_flops, kernel_s += l.seconds, bytes += l.bytes;
    const double gf = l.seconds > 0 ? l.flops / l.seconds * 1e-9 : 0.0;
    const double pf = l.seconds > 0 ? l.performed_flops / l.seconds * 1e-9 : 0.0;
    nlohmann::json kernels = nlohmann::json::array();
    for (const auto& k : l.kernels) kernels.push_back({{"name", k.name}, {"ms", k.seconds * 1e3}});
    layers.push_back({{"label", l.label}, {"op", l.op}, {"ms", l.seconds * 1e3}, {"gflop", l.flops * 1e-9},
                      {"gflops", gf}, {"percent_of_peak", pct_of(gf, r.peak.gflops)},
                      {"performed_gflop", l.performed_flops * 1e-9}, {"performed_percent_of_peak", pct_of(pf, r.peak.gflops)},
                      {"bytes", l.bytes}, {"kernels", kernels}, {"performed_kernel", l.performed_kernel}});
  }
  const double gflops = med > 0 ? flops * 1e-9 / med : 0.0;
  nlohmann::json j{{"index", r.device.index}, {"name", r.device.name}, {"platform", r.device.platform},
                   {"type", r.device.type}, {"median_s", med},
                   {"min_s", *std::min_element(r.times.begin(), r.times.end())}, {"times_s", r.times},
                   {"gflop", flops * 1e-9}, {"gflops", gflops}, {"peak_gflops", r.peak.gflops},
                   {"percent_of_peak", pct_of(gflops, r.peak.gflops)}, {"kernel_seconds", kernel_s},
                   {"kernel_gflops", kernel_s > 0 ? flops * 1e-9 / kernel_s : 0.0},
                   {"performed_gflop", performed * 1e-9},
                   {"kernel_performed_percent_of_peak", kernel_s > 0 ? pct_of(performed * 1e-9 / kernel_s, r.peak.gflops) : 0.0},
                   {"bytes", bytes},
                   {"arena_bytes", r.memory.arena_bytes}, {"lower_bound_bytes", r.memory.lower_bound_bytes},
                   {"unshared_bytes", r.memory.unshared_bytes}, {"weights_bytes", r.memory.weights_bytes},
                   {"load_s", r.load_s}, {"build_s", r.build_s}, {"first_infer_s", r.first_infer_s},
                   {"tile_cache", r.tile_cache}, {"tuned_layer_classes", r.tuned_classes},
                   {"tile_cache_note", r.tile_cache_note},
                   {"tile_database_entry", r.tile_database_entry}, {"database_layer_classes", r.database_classes},
                   {"layers", layers}};
  if (!r.memory.execution.empty())  // what ran (whole or bands), with the compute against a whole run
    j["execution"] = {{"summary", r.memory.execution}, {"bands", r.memory.bands}, {"band_rows", r.memory.band_rows},
                      {"compute_ratio", r.memory.compute_ratio}, {"total_bytes", r.memory.total_bytes},
                      {"band_arena_bytes", r.memory.band_arena_bytes},
                      {"features_arena_bytes", r.memory.features_arena_bytes}};
  if (!r.whole_times.empty()) {
    const double whole_med = median(r.whole_times);
    j["compare_whole"] = {{"whole_times_s", r.whole_times}, {"whole_median_s", whole_med},
                          {"time_ratio", whole_med > 0 ? med / whole_med : 0.0},
                          {"compute_ratio", r.memory.compute_ratio}};
  }
  if (!r.startup.is_null()) {
    j["startup"] = r.startup;
    j["startup"]["warm_start_over_run_s"] = r.startup.value("warm_start_s", 0.0) - med;
  }
  return j;
}

void print_report(const BenchOptions& o, const nlohmann::json& d) {
  const double peak = d["peak_gflops"];
  std::printf("\n%s / %s [%s]\n", d["platform"].get<std::string>().c_str(), d["name"].get<std::string>().c_str(),
              d["type"].get<std::string>().c_str());
  if (o.layers) {
    std::printf("  %-52s %-17s %9s %8s %8s %6s %9s\n", "layer", "op", "ms", "GFLOP", "GFLOP/s", "%peak", "MB");
    for (const auto& l : d["layers"])
      std::printf("  %-52s %-17s %9.3f %8.3f %8.1f %6.1f %9.2f\n", l["label"].get<std::string>().c_str(),
                  l["op"].get<std::string>().c_str(), l["ms"].get<double>(), l["gflop"].get<double>(),
                  l["gflops"].get<double>(), l["percent_of_peak"].get<double>(), l["bytes"].get<double>() / 1e6);
  }
  // Time share by op type; "performed": what the op's form multiplies and adds (a Winograd form's GEMM),
  // against the peak: how busy the FMA units were, where GFLOP/s (the direct conv's FLOPs) is how fast.
  struct OpSum {
    double ms = 0, gflop = 0, performed = 0;
  };
  std::map<std::string, OpSum> by_op;
  for (const auto& l : d["layers"]) {
    OpSum& e = by_op[l["op"].get<std::string>()];
    e.ms += l["ms"].get<double>(), e.gflop += l["gflop"].get<double>(), e.performed += l["performed_gflop"].get<double>();
  }
  const double kernel_ms = d["kernel_seconds"].get<double>() * 1e3;
  std::printf("  by op:\n");
  for (const auto& [op, e] : by_op)
    std::printf("    %-18s %9.1f ms %5.1f%%  %8.2f GFLOP %8.1f GFLOP/s %5.1f%% of peak, performed %5.1f%%\n", op.c_str(),
                e.ms, kernel_ms > 0 ? 100 * e.ms / kernel_ms : 0.0, e.gflop, e.ms > 0 ? e.gflop / e.ms * 1e3 : 0.0,
                e.ms > 0 ? pct_of(e.gflop / e.ms * 1e3, peak) : 0.0, e.ms > 0 ? pct_of(e.performed / e.ms * 1e3, peak) : 0.0);
  // Where each op's time goes by kernel (a Winograd form: its input transform, GEMM, output transform), and
  // the performed FLOPs against the peak in the kernel that performs them.
  std::map<std::pair<std::string, std::string>, OpSum> by_kernel;
  for (const auto& l : d["layers"]) {
    const std::string performer = l["performed_kernel"].get<std::string>();
    for (const auto& k : l["kernels"]) {
      OpSum& e = by_kernel[{l["op"].get<std::string>(), k["name"].get<std::string>()}];
      e.ms += k["ms"].get<double>();
      if (k["name"] == performer || (performer.empty() && l["kernels"].size() == 1)) e.performed += l["performed_gflop"].get<double>();
    }
  }
  std::printf("  by kernel:\n");
  for (const auto& [key, e] : by_kernel) {
    std::printf("    %-18s %-20s %9.1f ms %5.1f%%", key.first.c_str(), key.second.c_str(), e.ms,
                kernel_ms > 0 ? 100 * e.ms / kernel_ms : 0.0);
    if (e.performed > 0 && e.ms > 0) std::printf("  performed %5.1f%% of peak", pct_of(e.performed / e.ms * 1e3, peak));
    std::printf("\n");
  }
  std::printf("  end to end: median %.3f s, min %.3f s over %zu runs (after %d warm-up)\n", d["median_s"].get<double>(),
              d["min_s"].get<double>(), d["times_s"].size(), o.warmup);
  std::printf("  compute: %.1f GFLOP, %.1f GFLOP/s end to end (%.1f%% of the measured %.1f GFLOP/s FMA peak); "
              "kernels alone %.3f s = %.1f GFLOP/s\n",
              d["gflop"].get<double>(), d["gflops"].get<double>(), d["percent_of_peak"].get<double>(), peak,
              d["kernel_seconds"].get<double>(), d["kernel_gflops"].get<double>());
  std::printf("  bytes moved (no reuse across ops): %.2f GB\n", d["bytes"].get<double>() / 1e9);
  const double arena = d["arena_bytes"].get<double>(), lb = d["lower_bound_bytes"].get<double>();
  std::printf("  memory: arena %.1f MiB = %.3f x lower bound %.1f MiB; weights %.1f MiB; arena + weights %.1f MiB "
              "(no sharing: %.1f MiB)\n",
              arena / (1 << 20), lb > 0 ? arena / lb : 0.0, lb / (1 << 20), d["weights_bytes"].get<double>() / (1 << 20),
              (arena + d["weights_bytes"].get<double>()) / (1 << 20), d["unshared_bytes"].get<double>() / (1 << 20));
  if (d.contains("execution"))
    std::printf("  execution: %s; device memory %.1f MiB\n", d["execution"]["summary"].get<std::string>().c_str(),
                d["execution"]["total_bytes"].get<double>() / (1 << 20));
  if (d.contains("compare_whole")) {
    const auto& c = d["compare_whole"];
    std::printf("  bands against the whole image: median %.3f s against %.3f s = %.2fx the time for %.2fx the "
                "compute (%zu interleaved rounds)\n",
                d["median_s"].get<double>(), c["whole_median_s"].get<double>(), c["time_ratio"].get<double>(),
                c["compute_ratio"].get<double>(), c["whole_times_s"].size());
  }
  const std::string db = d.value("tile_database_entry", "");
  if (!d["tile_cache"].get<std::string>().empty())
    std::printf("  tiles: %d layer classes from %s\n", d["tuned_layer_classes"].get<int>(),
                d["tile_cache"].get<std::string>().c_str());
  if (!db.empty())
    std::printf("  tiles: %d layer classes from the shipped database entry '%s' (tiles/database.json)\n",
                d.value("database_layer_classes", 0), db.c_str());
  if (d["tile_cache"].get<std::string>().empty() && db.empty())
    std::printf("  tiles: built-in defaults (no tile cache, no database entry for this device; see psmnet-cl tune)\n");
  if (d.contains("tile_cache_note") && !d["tile_cache_note"].get<std::string>().empty())
    std::printf("  tiles: %s\n", d["tile_cache_note"].get<std::string>().c_str());
  std::printf("  start: load %.2f s (kernel builds %.2f s), first inference %.2f s\n", d["load_s"].get<double>(),
              d["build_s"].get<double>(), d["first_infer_s"].get<double>());
  if (d.contains("startup")) {
    const auto& s = d["startup"];
    if (s.contains("cold_start_s"))
      std::printf("  second process, kernel cache empty: %.2f s to the first disparity (kernel builds %.2f s, first "
                  "inference %.2f s)\n",
                  s["cold_start_s"].get<double>(), s["cold_build_s"].get<double>(), s["cold_first_infer_s"].get<double>());
    std::printf("  second process, kernel cache present: %.2f s to the first disparity (kernel builds %.2f s, first "
                "inference %.2f s) = warm run + %.2f s\n",
                s["warm_start_s"].get<double>(), s["warm_build_s"].get<double>(), s["warm_first_infer_s"].get<double>(),
                s["warm_start_over_run_s"].get<double>());
  }
}

void run_startup_probe(const BenchOptions& o) {
  cv::Mat left, right;
  synthetic_pair(o.height, o.width, left, right);
  auto t0 = Clock::now();
  psmnet::Model model(o.weights, model_options(o, o.device, false));
  const double load = since(t0);
  t0 = Clock::now();
  (void)model.infer(left, right, infer_options(o));
  nlohmann::json j{{"load_s", load}, {"build_s", model.kernel_build_seconds()}, {"first_infer_s", since(t0)}};
  std::cout << j.dump() << std::endl;
}

}  // namespace

void add_bench_command(CLI::App& app, BenchOptions& o) {
  auto* c = app.add_subcommand("bench", "Time inference per device: end to end, per layer, GFLOP/s vs the device's peak, memory");
  c->add_option("--weights", o.weights, "PyTorch checkpoint (*.tar)")->required();
  c->add_option("--height", o.height, "Image height in pixels")->capture_default_str();
  c->add_option("--width", o.width, "Image width in pixels")->capture_default_str();
  c->add_option("--max-disparity", o.max_disparity, "Maximum disparity D (multiple of 4; of 16 for stackhourglass; at most 1024)")->capture_default_str();
  c->add_option("--model", o.model, "auto, stackhourglass or basic")
      ->check(CLI::IsMember(psmnet::architecture_names()))
      ->capture_default_str();
  c->add_flag("--align-corners", o.align_corners, "Upsample with align_corners=True");
  c->add_option("--device", o.device, "Device index, name substring, or 'all' (default: the first GPU, else the first CPU)");
  c->add_option("--precision", o.precision, "fp32 (default) or fp16-storage: the 3D part's tensors held as half, arithmetic in float (about half the arena)")->check(CLI::IsMember(std::vector<std::string>{"fp32", "fp16-storage"}))->capture_default_str();
  c->add_option("--max-memory", o.max_memory, "Device memory budget (bytes, or with K, M, G: 2G, 300M): above it the 3D part runs exactly in bands of rows (time it against a run without)");
  c->add_option("--band-rows", o.band_rows, "Force bands of this many rows at 1/4 resolution (>= 4)")->check(CLI::Range(4, 8192));
  c->add_flag("--compare-whole", o.compare_whole,
              "With --max-memory or --band-rows: also time the whole image, each of its runs after a banded one, and "
              "report the time and compute ratios");
  c->add_option("--repeat", o.repeat, "Timed inferences per device")->check(CLI::Range(1, 1000))->capture_default_str();
  c->add_option("--warmup", o.warmup, "Untimed inferences first (the first one also builds the size's plan)")
      ->check(CLI::Range(1, 100))
      ->capture_default_str();
  c->add_option("--json", o.json, "Write the results as JSON to this file ('-': standard output, and the tables go to stderr)");
  c->add_flag("--startup", o.startup,
              "Also time a second process to its first disparity, with PoCL's kernel cache empty (cold) and present (warm)");
  c->add_flag("!--no-layers", o.layers, "Do not print the per-layer table");
  c->add_flag("--startup-probe", o.startup_probe, "internal: what --startup runs")->group("");
  c->footer("Example: psmnet-cl bench --weights pretrained_model_KITTI2015.tar --height 384 --width 1248 --device all --json bench.json");
}

void run_bench_command(const BenchOptions& o) {
  if (o.startup_probe) return run_startup_probe(o);
  // Everything that needs no weights is checked before the checkpoint is read.
  psmnet::check_input_size(parse_arch(o.model), o.height, o.width, o.max_disparity);
  (void)infer_options(o);  // a bad --max-memory: one line before the checkpoint is read
  if (o.compare_whole && o.max_memory.empty() && o.band_rows == 0)
    throw Error(ErrorCode::InvalidArgument, "--compare-whole needs --max-memory or --band-rows (a banded run to compare)");
  {
    PathGuard guard;
    guard.input("--weights", o.weights);
    guard.output("--json", o.json);
  }
  const JsonOutput json(o.json);  // "-": the tables go to stderr, stdout holds the JSON alone
  if (!o.json.empty()) {
    const fs::path parent = fs::path(o.json).parent_path();
    if (!parent.empty() && !fs::is_directory(parent))
      throw Error(ErrorCode::Io, "--json '" + o.json + "': folder '" + parent.string() + "' does not exist");
  }
  std::vector<std::string> selectors;
  if (o.device == "all") {
    for (const auto& d : psmnet::list_devices()) selectors.push_back(std::to_string(d.index));
    if (selectors.empty()) throw Error(ErrorCode::Device, "no OpenCL device found (is pocl-opencl-icd installed?)");
  } else {
    selectors.push_back(o.device);
  }
  cv::Mat left, right;
  synthetic_pair(o.height, o.width, left, right);
  nlohmann::json out{{"height", o.height}, {"width", o.width}, {"max_disparity", o.max_disparity},
                     {"align_corners", o.align_corners}, {"repeat", o.repeat}, {"warmup", o.warmup},
                     {"precision", o.precision}};
  nlohmann::json devices = nlohmann::json::array();
  for (const auto& sel : selectors) {
    DeviceResult r = bench_device(o, sel, left, right);
    nlohmann::json d = to_json(r);
    out["network"] = psmnet::architecture_name(r.architecture);
    print_report(o, d);
    devices.push_back(d);
  }
  std::printf("\n%s %dx%d D=%d %s\n", out["network"].get<std::string>().c_str(), o.width, o.height, o.max_disparity,
              o.precision.c_str());
  for (const auto& d : devices)
    std::printf("  %-40s median %.3f s  min %.3f s  %.1f GFLOP/s  %.1f%% of peak\n", d["name"].get<std::string>().c_str(),
                d["median_s"].get<double>(), d["min_s"].get<double>(), d["gflops"].get<double>(),
                d["percent_of_peak"].get<double>());
  for (const char* k : {"median_s", "min_s", "gflop", "gflops", "peak_gflops", "arena_bytes"}) out[k] = devices[0][k];
  out["devices"] = devices;
  if (!o.json.empty()) json.write(out.dump(2) + "\n");
}

}  // namespace psmnet::cli
