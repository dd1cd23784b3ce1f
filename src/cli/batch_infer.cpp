#include "cli/batch_infer.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include "cli/cli_io.hpp"
#include "cli/progress.hpp"
#include "io/files.hpp"
#include "model/architecture.hpp"

namespace fs = std::filesystem;

namespace psmnet::cli {
namespace {

bool is_image_file(const fs::path& p) {
  static const std::set<std::string> exts = {".png", ".jpg", ".jpeg", ".ppm", ".pgm", ".bmp", ".tif", ".tiff", ".webp"};
  return exts.count(lower_extension(p.string())) > 0;
}

[[noreturn]] void invalid(const std::string& m) { throw Error(ErrorCode::InvalidArgument, m); }

std::vector<Pair> from_folders(const BatchInputs& b) {
  std::error_code ec;
  for (const std::string* d : {&b.left_dir, &b.right_dir})
    if (!fs::is_directory(*d, ec)) throw Error(ErrorCode::Io, "folder '" + *d + "' does not exist");
  std::vector<Pair> pairs;
  for (const auto& e : fs::directory_iterator(b.left_dir, ec)) {
    if (!e.is_regular_file() || !is_image_file(e.path())) continue;
    Pair p;
    p.name = e.path().stem().string();
    p.left = e.path().string();
    fs::path r = fs::path(b.right_dir) / e.path().filename();
    p.right = fs::is_regular_file(r, ec) ? r.string() : "";
    pairs.push_back(p);
  }
  if (pairs.empty()) throw Error(ErrorCode::Io, "folder '" + b.left_dir + "' holds no images");
  return pairs;
}

std::vector<Pair> from_list(const BatchInputs& b) {
  io::check_input_file(b.list, "--list", io::kMaxTextInputBytes);  // not a FIFO, nor /dev/zero
  std::ifstream in(b.list);
  if (!in) throw Error(ErrorCode::Io, "cannot open list file '" + b.list + "'");
  const fs::path base = fs::path(b.list).parent_path();
  auto resolve = [&](const std::string& p) { return fs::path(p).is_absolute() ? p : (base / p).string(); };
  std::vector<Pair> pairs;
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    std::istringstream words(line);
    std::string left, right, extra;
    if (!(words >> left) || left[0] == '#') continue;  // blank line or comment
    if (!(words >> right) || (words >> extra))
      invalid("list file '" + b.list + "' line " + std::to_string(n) + ": expected two paths, 'left right'");
    Pair p;
    p.name = fs::path(left).stem().string();
    p.left = resolve(left);
    p.right = resolve(right);
    pairs.push_back(p);
  }
  if (pairs.empty()) invalid("list file '" + b.list + "' names no pairs");
  return pairs;
}

}  // namespace

void add_batch_options(CLI::App& infer, BatchInputs& b) {
  infer.add_option("--left-dir", b.left_dir, "Many pairs: folder of left images (right images: same names in --right-dir)");
  infer.add_option("--right-dir", b.right_dir, "Many pairs: folder of right images");
  infer.add_option("--list", b.list, "Many pairs: a text file of 'left right' lines (relative to the file's folder; # comments)");
  infer.add_option("--out-dir", b.out_dir, "Many pairs: folder for <left name>.<format> disparities (created if missing)");
  infer.add_option("--format", b.format, "Many pairs: pfm, png or npy")->check(CLI::IsMember({"pfm", "png", "npy"}))->capture_default_str();
}

std::vector<Pair> collect_pairs(const BatchInputs& b) {
  const bool folders = !b.left_dir.empty() || !b.right_dir.empty();
  if (b.out_dir.empty() || (folders && !b.list.empty()) || (folders && (b.left_dir.empty() || b.right_dir.empty())) ||
      (!folders && b.list.empty()))
    invalid("many pairs need --left-dir, --right-dir and --out-dir, or --list and --out-dir");
  std::vector<Pair> pairs = folders ? from_folders(b) : from_list(b);
  std::sort(pairs.begin(), pairs.end(), [](const Pair& a, const Pair& c) { return a.name < c.name; });
  for (std::size_t i = 1; i < pairs.size(); ++i)
    if (pairs[i].name == pairs[i - 1].name)
      invalid("two pairs would both write '" + pairs[i].name + "." + b.format + "' ('" + pairs[i - 1].left + "' and '" +
              pairs[i].left + "')");
  return pairs;
}

void run_batch(Model& model, const InferOptions& options, const BatchInputs& b, const std::vector<Pair>& pairs) {
  // Options wrong for every pair fail once here, not as one skip per pair.
  model::GraphOptions go;
  go.height = go.width = 256;
  go.max_disparity = options.max_disparity;
  model::validate_size(model.architecture() == Architecture::Basic ? model::Arch::Basic : model::Arch::StackHourglass, go);
  std::error_code ec;
  fs::create_directories(b.out_dir, ec);
  if (!fs::is_directory(b.out_dir, ec)) throw Error(ErrorCode::Io, "cannot create --out-dir '" + b.out_dir + "'");
  Progress progress(pairs.size());
  std::vector<std::string> skipped;
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    const Pair& p = pairs[i];
    progress.draw(i);
    const std::string out = (fs::path(b.out_dir) / (p.name + "." + b.format)).string();
    std::string line = "[" + std::to_string(i + 1) + "/" + std::to_string(pairs.size()) + "] " + p.name + ": ";
    auto t0 = std::chrono::steady_clock::now();
    try {
      if (p.right.empty()) throw Error(ErrorCode::Io, "no right image named like '" + p.left + "' in '" + b.right_dir + "'");
      cv::Mat left = read_image(p.left);
      cv::Mat right = read_image(p.right);
      if (left.size() != right.size())
        throw Error(ErrorCode::InvalidArgument, "left and right images differ in size");
      cv::Mat disp = model.infer(left, right, options);
      write_disparity(out, disp);
      char buf[96];
      std::snprintf(buf, sizeof buf, "%dx%d %.2f s -> ", left.cols, left.rows,
                    std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
      line += buf + out;
    } catch (const Error& e) {
      // Bad files of one pair skip that pair; device, OpenCL and checkpoint failures end the run.
      if (e.code() != ErrorCode::Io && e.code() != ErrorCode::BadImage && e.code() != ErrorCode::InvalidArgument) throw;
      line += std::string("skipped: ") + e.what();
      skipped.push_back(p.name + ": " + e.what());
    }
    progress.clear();
    std::printf("%s\n", line.c_str());
    std::fflush(stdout);
  }
  progress.clear();
  if (!skipped.empty()) {
    std::printf("Skipped (%zu):\n", skipped.size());
    for (const auto& s : skipped) std::printf("  %s\n", s.c_str());
    throw Error(ErrorCode::Io, std::to_string(skipped.size()) + " of " + std::to_string(pairs.size()) +
                                   " pairs skipped (listed above)");
  }
}

}  // namespace psmnet::cli
