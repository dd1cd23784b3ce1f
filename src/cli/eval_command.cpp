#include "cli/eval_command.hpp"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "cli/cli_io.hpp"
#include "cli/eval_report.hpp"
#include "cli/path_guard.hpp"
#include "cli/progress.hpp"
#include "eval/datasets.hpp"
#include "eval/metrics.hpp"
#include "io/array_io.hpp"
#include "io/files.hpp"
#include "io/sha256.hpp"
#include "psmnet/psmnet.hpp"

namespace fs = std::filesystem;

namespace psmnet::cli {
namespace {

using Clock = std::chrono::steady_clock;

cv::Mat read_bgr(const std::string& path) {
  io::check_input_file(path, "image");  // a FIFO would block imread
  cv::Mat m;
  try {
    m = cv::imread(path, cv::IMREAD_COLOR);
  } catch (const cv::Exception&) {
    m.release();
  }
  if (m.empty()) throw Error(ErrorCode::BadImage, "'" + path + "' is not a readable image");
  return m;
}

std::string size_str(const cv::Mat& m) { return std::to_string(m.cols) + "x" + std::to_string(m.rows); }



// "EPE 1.2345 D1 12.345% bad-1 ... (n px)"
std::string metrics_line(const eval::Metrics& m) {
  return "EPE " + fmt("%.4f", m.epe) + " D1 " + pct(m.d1) + " bad-1 " + pct(m.bad1) + " bad-2 " + pct(m.bad2) +
         " bad-3 " + pct(m.bad3) + " (" + std::to_string(m.count) + " px)";
}

std::string csv_num(double v) {
  if (!std::isfinite(v)) return "";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

std::string csv_field(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string q = "\"";
  for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
  return q + "\"";
}

std::string csv_metrics(const eval::Metrics& m) {
  return csv_num(m.epe) + "," + csv_num(m.d1) + "," + csv_num(m.bad1) + "," + csv_num(m.bad2) + "," +
         csv_num(m.bad3) + "," + std::to_string(m.count);
}


// |err| on a fixed 0..8 px scale through the JET colour map; invalid ground truth black.
void write_error_map(const std::string& path, const cv::Mat& disp, const cv::Mat& gt) {
  cv::Mat u8(gt.size(), CV_8U);
  for (int y = 0; y < gt.rows; ++y)
    for (int x = 0; x < gt.cols; ++x) {
      double e = std::fabs(double(disp.at<float>(y, x)) - gt.at<float>(y, x));
      u8.at<uchar>(y, x) = cv::saturate_cast<uchar>(std::isfinite(e) ? e / 8.0 * 255.0 : 255.0);
    }
  cv::Mat colour;
  cv::applyColorMap(u8, colour, cv::COLORMAP_JET);
  colour.setTo(cv::Scalar(0, 0, 0), gt <= 0.f);
  std::vector<uchar> png;
  if (!cv::imencode(".png", colour, png)) throw Error(ErrorCode::Io, "cannot encode '" + path + "' as PNG");
  io::write_file_atomic(path, std::string(png.begin(), png.end()));
}

std::string file_safe(const std::string& name) {
  std::string s = name;
  for (char& c : s)
    if (c == '/' || c == '\\' || c == ' ') c = '_';
  return s;
}

// eval.csv; with --shard K/N (N > 1) eval.shard-K-of-N.csv, so shards sharing an --out-dir keep their rows.
std::string csv_name(const Shard& shard) {
  if (shard.count == 1) return "eval.csv";
  return "eval.shard-" + std::to_string(shard.index) + "-of-" + std::to_string(shard.count) + ".csv";
}

std::string error_map_path(const fs::path& maps_dir, const eval::Sample& s) {
  return (maps_dir / (file_safe(s.name) + ".png")).string();
}

// No output (eval.csv, an error map, --json) may be a dataset file, the weights or another output.
void check_output_paths(const EvalOptions& o, const Shard& shard, const std::vector<eval::Sample>& samples) {
  PathGuard guard;
  guard.input("--weights", o.weights);
  for (const eval::Sample& s : samples) {
    for (const std::string* f : {&s.left, &s.right, &s.gt, &s.gt_noc}) guard.input("--root", *f);
    if (s.calib) guard.input("--root", (fs::path(s.left).parent_path() / "calib.txt").string());  // Middlebury
  }
  if (!o.out_dir.empty()) {
    guard.output("--out-dir", (fs::path(o.out_dir) / csv_name(shard)).string());
    for (const eval::Sample& s : samples) guard.output("--out-dir", error_map_path(fs::path(o.out_dir) / "error_maps", s));
  }
  guard.output("--json", o.json);
}






}  // namespace

void add_eval_command(CLI::App& app, EvalOptions& o) {
  auto* ev = app.add_subcommand("eval", "Evaluate a checkpoint on a dataset with ground truth (EPE, D1, bad-1/2/3)");
  ev->add_option("--dataset", o.dataset, "kitti2015, kitti2012, sceneflow or middlebury")
      ->required()
      ->check(CLI::IsMember({"kitti2015", "kitti2012", "sceneflow", "middlebury"}));
  ev->add_option("--root", o.root,
                 "Dataset folder: KITTI (or its training/), Middlebury (scene folders), Scene Flow (frames_cleanpass + disparity)")
      ->required();
  ev->add_option("--weights", o.weights, "PyTorch checkpoint (*.tar from torch.save)")->required();
  ev->add_option("--max-disparity", o.max_disparity, "Maximum disparity D (multiple of 4; of 16 for stackhourglass; at most 1024)")
      ->capture_default_str();
  ev->add_flag("--align-corners", o.align_corners, "Upsample with align_corners=True (PyTorch 0.4.0 checkpoints)");
  ev->add_option("--device", o.device, "Device index or name substring (default: the first GPU, else the first CPU)");
  ev->add_option("--precision", o.precision, "fp32 (default) or fp16-storage: the 3D part's tensors held as half, arithmetic in float (about half the arena)")->check(CLI::IsMember(std::vector<std::string>{"fp32", "fp16-storage"}));
  ev->add_option("--max-memory", o.max_memory, "Device memory budget (bytes, or with K, M, G: 2G, 300M): scenes above it run exactly in bands of rows");
  ev->add_option("--out-dir", o.out_dir, "Write eval.csv (per image; with --shard K/N: eval.shard-K-of-N.csv) and error_maps/<name>.png (|err| 0..8 px as JET, invalid GT black) here; created if missing");
  ev->add_option("--json", o.json, "Write the summary and per-image metrics as JSON to this file ('-': standard output, and the per-image lines go to stderr)");
  ev->add_option("--limit", o.limit, "Evaluate only the first N samples (in name order)")->check(whole_number_at_least(1));
  add_shard_options(*ev, o.shard);
  ev->footer(
      "Example: psmnet-cl eval --dataset kitti2015 --root data_scene_flow --weights pretrained_model_KITTI2015.tar "
      "--align-corners --out-dir eval_kitti --json eval_kitti.json\n"
      "Metrics are over valid ground truth (finite, > 0), pooled over all pixels of all images; D1 = |err| > 3 px "
      "and > 5 %. Exit 3 when a sample was skipped (missing or unreadable file, a Middlebury scene with a bad calib.txt), "
      "after the others are written. When an error map cannot be written (disk full), the error maps stop, the "
      "evaluation goes on, and the summary, eval.csv and JSON are still written (exit 3).\n"
      "Shards (--shard K/N, after --limit): each --json carries its sums; psmnet-cl eval-merge pools them.");
}

void run_eval_command(const EvalOptions& o) {
  eval::Dataset dataset = eval::parse_dataset(o.dataset);
  const Shard shard = resolve_shard(o.shard, [](const char* n) { return std::getenv(n); });
  std::vector<eval::Sample> samples = eval::list_samples(dataset, o.root);
  std::size_t listed = samples.size();
  if (o.limit > 0 && std::size_t(o.limit) < samples.size()) samples.resize(std::size_t(o.limit));
  const std::size_t before_shard = samples.size();
  samples = select_shard(samples, shard);

  // Everything that needs no weights is checked before the checkpoint is read.
  psmnet::check_input_size(Architecture::Auto, 0, 0, o.max_disparity);
  const std::size_t max_memory_bytes = o.max_memory.empty() ? 0 : parse_memory_size(o.max_memory);
  check_output_paths(o, shard, samples);
  const JsonOutput json(o.json);  // "-": the per-sample lines go to stderr, stdout holds the JSON alone
  std::error_code ec;
  if (!o.json.empty()) {
    fs::path dir = fs::path(o.json).parent_path();
    if (!dir.empty() && !fs::is_directory(dir, ec))
      throw Error(ErrorCode::Io, "--json folder '" + dir.string() + "' does not exist");
  }
  auto unusable = [](const eval::Sample& s) {
    if (!s.unusable.empty()) return s.unusable;
    if (s.missing.empty()) return std::string();
    std::string why = "missing";
    for (std::size_t k = 0; k < s.missing.size(); ++k) why += (k ? ", " : " ") + s.missing[k];
    return why;
  };
  // Nothing to evaluate: say why before loading the model (a one-scene root with a bad calib.txt).
  if (!samples.empty() && std::all_of(samples.begin(), samples.end(), [&](auto& s) { return !unusable(s).empty(); }))
    throw Error(ErrorCode::Io, "no sample can be evaluated: " + samples[0].name + ": " + unusable(samples[0]) +
                                   (samples.size() > 1 ? " (and " + std::to_string(samples.size() - 1) + " more)" : ""));
  fs::path maps_dir;
  if (!o.out_dir.empty()) {
    maps_dir = fs::path(o.out_dir) / "error_maps";
    fs::create_directories(maps_dir, ec);
    if (ec) throw Error(ErrorCode::Io, "cannot create --out-dir '" + maps_dir.string() + "': " + ec.message());
  }

  ModelOptions mo;
  mo.device = o.device;
  mo.precision = parse_precision(o.precision);
  InferOptions io;
  io.max_disparity = o.max_disparity;
  io.align_corners = o.align_corners;
  io.max_memory_bytes = max_memory_bytes;
  Model model(o.weights, mo);
  const std::string weights_sha256 = o.json.empty() ? "" : io::sha256_file(o.weights);
  // Options wrong for every image fail once here, not as one skip per sample.
  check_input_size(model.architecture(), 0, 0, o.max_disparity);

  const std::string note = shard_note(shard, samples.size(), before_shard);
  std::cout << "eval " << o.dataset << ": " << samples.size() << " of " << listed << " samples under '" << o.root
            << "'" << (note.empty() ? "" : " (" + note + ")") << ", " << architecture_name(model.architecture())
            << " model on " << model.device().name << ", max disparity " << o.max_disparity
            << (o.align_corners ? ", align corners" : "") << "\n"
            << std::flush;
  // Middlebury's calib.txt bounds the scene's disparities; the network cannot output more than D.
  int above = 0, max_ndisp = 0;
  for (auto& smp : samples)
    if (smp.calib && smp.calib->ndisp > o.max_disparity) ++above, max_ndisp = std::max(max_ndisp, smp.calib->ndisp);
  if (above)
    std::cout << "note: " << above << " scene(s) have calib.txt ndisp above --max-disparity " << o.max_disparity
              << " (up to " << max_ndisp << "): their larger disparities cannot be predicted\n";

  std::string csv = "name,width,height,seconds,epe,d1,bad1,bad2,bad3,count,noc_epe,noc_d1,noc_bad1,noc_bad2,noc_bad3,noc_count\n";
  nlohmann::json per_image = nlohmann::json::array(), skipped_json = nlohmann::json::array();
  SkippedList skipped;
  eval::MetricsAccumulator total_all, total_noc;
  std::size_t evaluated = 0, with_noc = 0, maps_not_written = 0;
  std::string maps_failure;  // the first failed error map's error: later maps are not attempted
  Progress progress(samples.size());
  progress.draw(0);

  for (std::size_t i = 0; i < samples.size(); ++i) {
    const eval::Sample& s = samples[i];
    std::string tag = "[" + std::to_string(i + 1) + "/" + std::to_string(samples.size()) + "] " + s.name;
    auto skip = [&](const std::string& why) {
      skipped.emplace_back(s.name, why);
      skipped_json.push_back({{"name", s.name}, {"reason", why}});
      progress.clear();
      std::cout << tag << ": skipped: " << why << "\n" << std::flush;
      progress.draw(i + 1);
    };
    if (std::string why = unusable(s); !why.empty()) {
      skip(why);
      continue;
    }
    cv::Mat left, right, disp;
    eval::GroundTruth gt;
    double seconds = 0;
    try {
      left = read_bgr(s.left);
      right = read_bgr(s.right);
      if (left.size() != right.size())
        throw Error(ErrorCode::InvalidArgument, "left " + size_str(left) + " and right " + size_str(right) + " differ in size");
      gt = eval::load_ground_truth(dataset, s);
      if (gt.all.size() != left.size())
        throw Error(ErrorCode::InvalidArgument,
                    "ground truth '" + s.gt + "' is " + size_str(gt.all) + ", the images " + size_str(left));
      auto t0 = Clock::now();
      disp = model.infer(left, right, io);
      seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    } catch (const Error& e) {
      // A bad file or an unusable size skips this sample; a device failure ends the run.
      if (e.code() == ErrorCode::Device || e.code() == ErrorCode::OpenCL || e.code() == ErrorCode::BadCheckpoint) throw;
      skip(e.what());
      continue;
    }
    eval::MetricsAccumulator acc_all, acc_noc;
    acc_all.add(disp, gt.all);
    eval::Metrics m_all = acc_all.finish(), m_noc;
    total_all.add(acc_all);
    bool has_noc = !gt.noc.empty();
    if (has_noc) {
      acc_noc.add(disp, gt.noc);
      m_noc = acc_noc.finish();
      total_noc.add(acc_noc);
      ++with_noc;
    }
    ++evaluated;
    progress.clear();
    std::cout << tag << " " << size_str(left) << " all: " << metrics_line(m_all);
    if (has_noc) std::cout << " | noc: " << metrics_line(m_noc);
    std::cout << " " << fmt("%.2f", seconds) << " s\n" << std::flush;
    csv += csv_field(s.name) + "," + std::to_string(left.cols) + "," + std::to_string(left.rows) + "," +
           csv_num(seconds) + "," + csv_metrics(m_all) + "," + (has_noc ? csv_metrics(m_noc) : std::string(",,,,,")) + "\n";
    nlohmann::json img{{"name", s.name}, {"width", left.cols}, {"height", left.rows}, {"seconds", seconds},
                       {"all", json_metrics(m_all)}, {"noc", has_noc ? json_metrics(m_noc) : nlohmann::json(nullptr)}};
    per_image.push_back(img);
    if (!maps_dir.empty()) {
      // A full disk must not cost the metrics: the maps stop, the evaluation goes on.
      if (!maps_failure.empty()) {
        ++maps_not_written;
      } else {
        try {
          write_error_map(error_map_path(maps_dir, s), disp, gt.all);
        } catch (const Error& e) {
          if (e.code() != ErrorCode::Io) throw;
          maps_failure = e.what();
          ++maps_not_written;
          progress.clear();
          std::cout << tag << ": error map not written: " << e.what() << "; no more error maps, the evaluation goes on\n"
                    << std::flush;
        }
      }
    }
    progress.draw(i + 1);
  }
  progress.clear();

  eval::Metrics sum_all = total_all.finish(), sum_noc = total_noc.finish();
  print_summary(o.dataset, evaluated, skipped, sum_all, sum_noc, with_noc > 0);

  // Each file is tried even when another failed (the JSON may be on another disk than --out-dir).
  std::vector<std::string> failures;
  if (!maps_failure.empty())
    failures.push_back(std::to_string(maps_not_written) + " error map(s) not written: " + maps_failure);
  auto write = [&](const std::string& path, const std::string& bytes) {
    try {
      io::write_file_atomic(path, bytes);
    } catch (const Error& e) {
      if (e.code() != ErrorCode::Io) throw;
      failures.push_back(e.what());
      std::cout << "not written: " << e.what() << "\n" << std::flush;
    }
  };
  if (!o.out_dir.empty()) write((fs::path(o.out_dir) / csv_name(shard)).string(), csv);
  if (!o.json.empty()) {
    // Everything that makes shards comparable (eval-merge refuses shards that differ in any of
    // run_identity_keys()): the root and the weights by identity, not by how they were spelt.
    std::error_code cec;
    const fs::path root_canonical = fs::canonical(o.root, cec);
    nlohmann::json j{{"dataset", o.dataset},
                     {"root", o.root},
                     {"root_canonical", cec ? fs::absolute(o.root, cec).lexically_normal().string() : root_canonical.string()},
                     {"weights", o.weights},
                     {"weights_sha256", weights_sha256},
                     {"architecture", architecture_name(model.architecture())},
                     {"max_disparity", o.max_disparity},
                     {"align_corners", o.align_corners},
                     {"precision", o.precision},
                     {"limit", o.limit > 0 ? nlohmann::json(o.limit) : nlohmann::json(nullptr)},
                     {"psmnet_cl_version", PSMNET_VERSION},
                     {"device", model.device().name},
                     {"shard", {{"index", shard.index}, {"count", shard.count}}},
                     {"dataset_samples", before_shard},
                     {"complete", shard.count == 1},
                     {"samples", samples.size()},
                     {"evaluated", evaluated},
                     {"all", json_metrics(sum_all)},
                     {"noc", with_noc ? json_metrics(sum_noc) : nlohmann::json(nullptr)},
                     {"sums", {{"all", json_sums(total_all)}, {"noc", json_sums(total_noc)}, {"with_noc", with_noc}}},
                     {"skipped", skipped_json},
                     {"images", per_image}};
    json.write(j.dump(2) + "\n");
  }
  if (!skipped.empty()) failures.insert(failures.begin(), skipped_message(skipped, samples.size()));
  if (!failures.empty()) {
    std::string all;
    for (auto& f : failures) all += (all.empty() ? "" : "; ") + f;
    throw Error(ErrorCode::Io, all);
  }
}

}  // namespace psmnet::cli
