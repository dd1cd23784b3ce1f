#include "cli/batch_infer.hpp"

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include <sys/stat.h>

#include <opencv2/imgcodecs.hpp>

#include "cli/cli_io.hpp"
#include "cli/path_guard.hpp"
#include "cli/progress.hpp"
#include "io/array_io.hpp"
#include "io/files.hpp"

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
  // By identity (device and inode), so "ld", "./ld/" and a symlink to it are one folder.
  if (file_identity(b.left_dir) == file_identity(b.right_dir))
    invalid("--left-dir '" + b.left_dir + "' and --right-dir '" + b.right_dir +
            "' are the same folder: every image would be paired with itself");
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

fs::path absolute_folder(const std::string& file) {
  std::error_code ec;
  return fs::absolute(file, ec).lexically_normal().parent_path();
}

bool is_below(const fs::path& p, const fs::path& folder) {
  const fs::path rel = p.lexically_relative(folder);
  return !rel.empty() && *rel.begin() != "..";
}

// Pair names of a list: the left file's stem when all left images share one folder (outputs side by side,
// as for --left-dir), else its path below the list's folder (below the deepest shared folder when some
// lie outside it), so <scene>/im0.png and <other>/im0.png give <scene>/im0 and <other>/im0.
void name_by_relative_path(std::vector<Pair>& pairs, const fs::path& list_folder) {
  std::vector<fs::path> folders;
  for (const Pair& p : pairs) folders.push_back(absolute_folder(p.left));
  const bool one_folder = std::all_of(folders.begin(), folders.end(), [&](const fs::path& f) { return f == folders[0]; });
  std::error_code ec;
  fs::path base = fs::absolute(list_folder.empty() ? fs::path(".") : list_folder, ec).lexically_normal();
  if (!base.empty() && base.filename().empty()) base = base.parent_path();  // "a/b/" -> "a/b"
  if (!std::all_of(folders.begin(), folders.end(), [&](const fs::path& f) { return f == base || is_below(f, base); })) {
    base = folders[0];
    for (const fs::path& f : folders)
      while (f != base && !is_below(f, base)) base = base.parent_path();
  }
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    const fs::path stem = fs::path(pairs[i].left).stem();
    pairs[i].name = one_folder ? stem.generic_string() : (folders[i].lexically_relative(base) / stem).lexically_normal().generic_string();
  }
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
    std::vector<std::string> w;  // the words before a comment
    for (std::string word; words >> word && word[0] != '#';) w.push_back(word);
    if (w.empty()) continue;  // blank line or comment
    if (w.size() != 2)
      invalid("list file '" + b.list + "' line " + std::to_string(n) + ": expected two paths, 'left right'");
    const std::string &left = w[0], &right = w[1];
    Pair p;
    p.left = resolve(left);
    p.right = resolve(right);
    pairs.push_back(p);
  }
  if (pairs.empty()) invalid("list file '" + b.list + "' names no pairs");
  name_by_relative_path(pairs, base);
  return pairs;
}

// A full disk (or quota): every later output would fail the same way.
bool no_space_left(const Error& e) {
  const std::string m = e.what();
  return e.code() == ErrorCode::Io &&
         (m.find(std::strerror(ENOSPC)) != std::string::npos || m.find(std::strerror(EDQUOT)) != std::string::npos);
}

const char* file_kind(mode_t m) {
  return S_ISDIR(m) ? "a folder" : S_ISFIFO(m) ? "a FIFO" : S_ISCHR(m) ? "a character device" : S_ISBLK(m) ? "a block device"
         : S_ISSOCK(m) ? "a socket" : "not a regular file";
}

// Why the existing regular file `path` is not a finished disparity of its format ("" when it is one): a
// run killed mid-write leaves no partial file (atomic writes), but a 0-byte file, a stray file or one a
// disk error cut short is not a result.
std::string not_a_result(const std::string& path, const std::string& format, std::uintmax_t bytes) {
  if (bytes == 0) return "it is empty (0 bytes)";
  try {
    if (format == "pfm") {
      if (io::read_pfm(path).shape.size() != 2) return "it is not a one-channel PFM";
    } else if (format == "npy") {
      if (io::read_npy(path).shape.size() != 2) return "it is not a 2-D .npy";
    } else {
      cv::Mat m;
      try {
        m = cv::imread(path, cv::IMREAD_UNCHANGED);
      } catch (const cv::Exception&) {
        m.release();
      }
      if (m.empty()) return "it is not a readable PNG";
      if (m.type() != CV_16UC1) return "it is not a 16-bit one-channel PNG";
    }
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

void report_skipped(const std::vector<std::string>& skipped) {
  if (skipped.empty()) return;
  std::printf("Skipped (%zu):\n", skipped.size());
  for (const auto& s : skipped) std::printf("  %s\n", s.c_str());
  std::fflush(stdout);
}

}  // namespace

std::string BatchInputs::batch_only_flags() const {
  std::vector<std::string> f;
  if (shard.given()) f.push_back("--shard");
  if (shard.shard_count > 0) f.push_back("--shard-count");
  if (skip_existing) f.push_back("--skip-existing");
  std::string s;
  for (std::size_t i = 0; i < f.size(); ++i) s += (i == 0 ? "" : i + 1 == f.size() ? " and " : ", ") + f[i];
  return s;
}

void add_batch_options(CLI::App& infer, BatchInputs& b) {
  infer.add_option("--left-dir", b.left_dir, "Many pairs: folder of left images (right images: same names in --right-dir)");
  infer.add_option("--right-dir", b.right_dir, "Many pairs: folder of right images");
  infer.add_option("--list", b.list, "Many pairs: a text file of 'left right' lines (relative to the file's folder; # comments)");
  infer.add_option("--out-dir", b.out_dir,
                   "Many pairs: folder for <left name>.<format> disparities (created if missing); left images of a "
                   "--list in several folders give <folder below the list's>/<left name>.<format>");
  infer.add_option("--format", b.format, "Many pairs: pfm, png or npy")->check(CLI::IsMember({"pfm", "png", "npy"}))->capture_default_str();
  add_shard_options(infer, b.shard);
  infer.add_flag("--skip-existing", b.skip_existing,
                 "Many pairs: leave outputs that already exist alone when they are a non-empty regular file that reads "
                 "as a disparity of --format (not checked: which weights or D made them); others are inferred again");
}

std::vector<Pair> select_batch_shard(const BatchInputs& b, const std::vector<Pair>& pairs) {
  const Shard s = resolve_shard(b.shard, [](const char* n) { return std::getenv(n); });
  std::vector<Pair> mine = select_shard(pairs, s);
  if (const std::string note = shard_note(s, mine.size(), pairs.size()); !note.empty()) std::printf("%s pairs\n", note.c_str());
  return mine;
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

std::string output_path(const BatchInputs& b, const Pair& p) {
  return (fs::path(b.out_dir) / (p.name + "." + b.format)).string();
}

void check_batch_paths(const BatchInputs& b, const std::vector<Pair>& pairs, const std::string& weights) {
  std::error_code ec;
  if (fs::exists(b.out_dir, ec) && !fs::is_directory(b.out_dir, ec))
    throw Error(ErrorCode::Io, "--out-dir '" + b.out_dir + "' is a file, not a folder");
  const bool folders = b.list.empty();
  PathGuard guard;
  guard.input("--weights", weights);
  guard.input("--list", b.list);
  for (const Pair& p : pairs) {
    guard.input(folders ? "--left-dir" : "--list", p.left);
    guard.input(folders ? "--right-dir" : "--list", p.right);
  }
  for (const Pair& p : pairs) guard.output("--out-dir", output_path(b, p));
}

void run_batch(Model& model, const InferOptions& options, const BatchInputs& b, const std::vector<Pair>& pairs) {
  // Options wrong for every pair fail once here, not as one skip per pair.
  check_input_size(model.architecture(), 0, 0, options.max_disparity);
  std::error_code ec;
  fs::create_directories(b.out_dir, ec);
  if (!fs::is_directory(b.out_dir, ec)) throw Error(ErrorCode::Io, "cannot create --out-dir '" + b.out_dir + "'");
  for (const Pair& p : pairs) {  // sub-folders of names like "Motorcycle/im0"
    const fs::path dir = fs::path(output_path(b, p)).parent_path();
    fs::create_directories(dir, ec);
    if (!fs::is_directory(dir, ec)) throw Error(ErrorCode::Io, "cannot create folder '" + dir.string() + "' in --out-dir");
  }
  Progress progress(pairs.size());
  std::vector<std::string> skipped;
  std::string stopped;  // a full disk: every later pair would fail the same way
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    const Pair& p = pairs[i];
    progress.draw(i);
    const std::string out = output_path(b, p);
    std::string line = "[" + std::to_string(i + 1) + "/" + std::to_string(pairs.size()) + "] " + p.name + ": ";
    auto t0 = std::chrono::steady_clock::now();
    struct stat st {};
    std::string redo;  // why an existing output is inferred again
    if (b.skip_existing && ::stat(out.c_str(), &st) == 0) {
      const std::string why = S_ISREG(st.st_mode) ? not_a_result(out, b.format, std::uintmax_t(st.st_size)) : "";
      if (S_ISREG(st.st_mode) && why.empty()) {
        progress.clear();
        std::printf("%sexists, left alone -> %s\n", line.c_str(), out.c_str());
        std::fflush(stdout);
        continue;
      }
      if (!S_ISREG(st.st_mode)) {  // never written through (a FIFO would block): the pair is skipped
        const std::string m = "'" + out + "' exists and is " + file_kind(st.st_mode) + ", not a ." + b.format +
                              " file: move it away";
        skipped.push_back(p.name + ": " + m);
        progress.clear();
        std::printf("%sskipped: %s\n", line.c_str(), m.c_str());
        std::fflush(stdout);
        continue;
      }
      redo = "'" + out + "' exists but is not a finished ." + b.format + " (" + why + "): inferred again; ";
    }
    line += redo;
    try {
      if (p.right.empty()) throw Error(ErrorCode::Io, "no right image named like '" + p.left + "' in '" + b.right_dir + "'");
      cv::Mat left = read_image(p.left);
      cv::Mat right = read_image(p.right);
      if (left.size() != right.size())
        throw Error(ErrorCode::InvalidArgument, "left and right images differ in size");
      cv::Mat disp = model.infer(left, right, options);
      try {
        write_disparity(out, disp);
      } catch (const Error& e) {
        if (!no_space_left(e)) throw;
        stopped = std::string(e.what()) + ": stopped at pair " + std::to_string(i + 1) + " of " +
                  std::to_string(pairs.size()) + ", the rest not run (rerun with --skip-existing)";
        break;  // leaves the try too: a full disk is not a skip
      }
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
  if (!stopped.empty()) {
    report_skipped(skipped);
    throw Error(ErrorCode::Io, stopped);
  }
  if (!skipped.empty()) {
    report_skipped(skipped);
    throw Error(ErrorCode::Io, std::to_string(skipped.size()) + " of " + std::to_string(pairs.size()) +
                                   " pairs skipped (listed above)");
  }
}

}  // namespace psmnet::cli
