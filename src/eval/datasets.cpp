#include "eval/datasets.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>

#include <opencv2/imgcodecs.hpp>

#include "io/array_io.hpp"
#include "io/calib.hpp"
#include "psmnet/error.hpp"

namespace fs = std::filesystem;

namespace psmnet::eval {
namespace {

bool is_file(const fs::path& p) {
  std::error_code ec;
  return fs::is_regular_file(p, ec);
}
bool is_dir(const fs::path& p) {
  std::error_code ec;
  return fs::is_directory(p, ec);
}

std::vector<fs::path> sorted_files(const fs::path& dir, const std::string& suffix) {
  std::vector<fs::path> out;
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    std::string n = it->path().filename().string();
    if (n.size() >= suffix.size() && n.compare(n.size() - suffix.size(), suffix.size(), suffix) == 0 &&
        is_file(it->path()))
      out.push_back(it->path());
  }
  std::sort(out.begin(), out.end());
  return out;
}

void need_dir(const fs::path& p, const std::string& what) {
  if (!is_dir(p)) throw Error(ErrorCode::Io, what + " folder '" + p.string() + "' not found");
}

void require(Sample& s, const std::string& path, const std::string& what) {
  if (!is_file(path)) s.missing.push_back(what + " '" + path + "'");
}

// KITTI 2015 and 2012: same scheme, different folder names.
std::vector<Sample> list_kitti(const fs::path& root, const char* left, const char* right, const char* occ,
                               const char* noc) {
  fs::path base = is_dir(root / "training" / left) ? root / "training" : root;
  need_dir(base / left, std::string("left image (") + left + ")");
  need_dir(base / right, std::string("right image (") + right + ")");
  if (!is_dir(base / occ))
    throw Error(ErrorCode::Io, std::string("ground truth folder '") + (base / occ).string() +
                                   "' not found (the testing split has no ground truth)");
  bool has_noc = is_dir(base / noc);
  std::vector<Sample> out;
  for (auto& l : sorted_files(base / left, "_10.png")) {
    Sample s;
    std::string file = l.filename().string();
    s.name = l.stem().string();
    s.left = l.string();
    s.right = (base / right / file).string();
    s.gt = (base / occ / file).string();
    require(s, s.right, "right image");
    require(s, s.gt, "ground truth");
    if (has_noc) {
      s.gt_noc = (base / noc / file).string();
      require(s, s.gt_noc, "non-occluded ground truth");
    }
    out.push_back(std::move(s));
  }
  if (out.empty()) throw Error(ErrorCode::Io, "no *_10.png images in '" + (base / left).string() + "'");
  return out;
}

std::vector<Sample> list_middlebury(const fs::path& root) {
  need_dir(root, "Middlebury");
  std::vector<fs::path> scenes;
  // root itself may be one scene
  if (is_file(root / "im0.png")) scenes.push_back(root);
  std::error_code ec;
  for (fs::directory_iterator it(root, ec), end; !ec && it != end; it.increment(ec)) {
    const fs::path& p = it->path();
    if (is_dir(p) && (is_file(p / "im0.png") || is_file(p / "im1.png") || is_file(p / "disp0GT.pfm")))
      scenes.push_back(p);
  }
  std::sort(scenes.begin(), scenes.end());
  std::vector<Sample> out;
  for (auto& d : scenes) {
    Sample s;
    s.name = d.filename().string();
    if (s.name.empty() || s.name == ".") s.name = fs::absolute(d).filename().string();
    s.left = (d / "im0.png").string();
    s.right = (d / "im1.png").string();
    // MiddEval3 names it disp0GT.pfm; the full-size 2014 release disp0.pfm.
    s.gt = (d / (is_file(d / "disp0GT.pfm") || !is_file(d / "disp0.pfm") ? "disp0GT.pfm" : "disp0.pfm")).string();
    require(s, s.left, "left image");
    require(s, s.right, "right image");
    require(s, s.gt, "ground truth");
    if (is_file(d / "mask0nocc.png")) {
      s.gt_noc = (d / "mask0nocc.png").string();
      s.noc_is_mask = true;
    }
    if (is_file(d / "calib.txt")) {
      try {
        s.calib = read_middlebury_calib((d / "calib.txt").string());
      } catch (const Error& e) {
        if (e.code() != ErrorCode::InvalidArgument && e.code() != ErrorCode::Io) throw;
        s.unusable = e.what();
      }
    }
    out.push_back(std::move(s));
  }
  if (out.empty()) throw Error(ErrorCode::Io, "no Middlebury scene (a folder with im0.png) in '" + root.string() + "'");
  return out;
}

std::vector<Sample> list_sceneflow(const fs::path& root) {
  fs::path frames = root / "frames_cleanpass", disp = root / "disparity";
  need_dir(frames, "Scene Flow frames_cleanpass");
  need_dir(disp, "Scene Flow disparity");
  std::vector<fs::path> left_dirs;
  std::error_code ec;
  for (fs::recursive_directory_iterator it(frames, ec), end; !ec && it != end; it.increment(ec))
    if (it->path().filename() == "left" && is_dir(it->path())) left_dirs.push_back(it->path());
  std::sort(left_dirs.begin(), left_dirs.end());
  std::vector<Sample> out;
  for (auto& ld : left_dirs) {
    fs::path rel = fs::relative(ld.parent_path(), frames);  // e.g. TRAIN/A/0000
    for (auto& l : sorted_files(ld, ".png")) {
      Sample s;
      s.name = (rel / l.stem()).generic_string();
      s.left = l.string();
      s.right = (ld.parent_path() / "right" / l.filename()).string();
      s.gt = (disp / rel / "left" / (l.stem().string() + ".pfm")).string();
      require(s, s.right, "right image");
      require(s, s.gt, "ground truth");
      out.push_back(std::move(s));
    }
  }
  if (out.empty()) throw Error(ErrorCode::Io, "no left/*.png images under '" + frames.string() + "'");
  return out;
}

cv::Mat read_pfm_mat(const std::string& path) {
  io::FloatArray a = io::read_pfm(path);
  cv::Mat m(a.shape[0], a.shape[1], CV_32F);
  std::copy(a.data.begin(), a.data.end(), m.ptr<float>());
  return m;
}

// Invalid (non-finite or <= 0) -> 0.
void zero_invalid(cv::Mat& m) {
  for (int y = 0; y < m.rows; ++y) {
    float* p = m.ptr<float>(y);
    for (int x = 0; x < m.cols; ++x)
      if (!(std::isfinite(p[x]) && p[x] > 0.f)) p[x] = 0.f;
  }
}

}  // namespace

Dataset parse_dataset(const std::string& name) {
  if (name == "kitti2015") return Dataset::Kitti2015;
  if (name == "kitti2012") return Dataset::Kitti2012;
  if (name == "sceneflow") return Dataset::SceneFlow;
  if (name == "middlebury") return Dataset::Middlebury;
  throw Error(ErrorCode::InvalidArgument,
              "unknown dataset '" + name + "' (kitti2015, kitti2012, sceneflow or middlebury)");
}

const char* dataset_name(Dataset d) {
  switch (d) {
    case Dataset::Kitti2015: return "kitti2015";
    case Dataset::Kitti2012: return "kitti2012";
    case Dataset::SceneFlow: return "sceneflow";
    case Dataset::Middlebury: return "middlebury";
  }
  return "?";
}

MiddleburyCalib read_middlebury_calib(const std::string& path) {
  const io::MiddleburyCalib f = io::read_middlebury_calib_file(path);
  // eval needs the keys the general reader leaves optional (ndisp for the --max-disparity note).
  auto need = [&](const auto& v, const char* key) {
    if (!v) io::throw_calib_error(path, key, "is missing");
    return *v;
  };
  MiddleburyCalib c;
  c.focal = f.focal, c.cx = f.cx, c.cy = f.cy;
  c.doffs = need(f.doffs, "doffs");
  c.baseline = f.baseline_mm;
  c.width = need(f.width, "width");
  c.height = need(f.height, "height");
  c.ndisp = need(f.ndisp, "ndisp");
  return c;
}

std::vector<Sample> list_samples(Dataset dataset, const std::string& root_str) {
  fs::path root(root_str);
  if (!is_dir(root)) throw Error(ErrorCode::Io, "--root '" + root_str + "' is not a folder");
  switch (dataset) {
    case Dataset::Kitti2015: return list_kitti(root, "image_2", "image_3", "disp_occ_0", "disp_noc_0");
    case Dataset::Kitti2012: return list_kitti(root, "colored_0", "colored_1", "disp_occ", "disp_noc");
    case Dataset::Middlebury: return list_middlebury(root);
    case Dataset::SceneFlow: return list_sceneflow(root);
  }
  return {};
}

cv::Mat read_kitti_disparity(const std::string& path) {
  if (!is_file(path)) throw Error(ErrorCode::Io, "cannot open '" + path + "'");
  cv::Mat raw;
  try {
    raw = cv::imread(path, cv::IMREAD_ANYDEPTH | cv::IMREAD_GRAYSCALE);
  } catch (const cv::Exception&) {
    raw.release();
  }
  if (raw.empty()) throw Error(ErrorCode::BadImage, "'" + path + "' is not a readable PNG");
  if (raw.depth() != CV_16U)
    throw Error(ErrorCode::BadImage, "'" + path + "' is not a 16-bit KITTI disparity PNG");
  cv::Mat d;
  raw.convertTo(d, CV_32F, 1.0 / 256.0);  // 0 stays 0 = invalid
  return d;
}

GroundTruth load_ground_truth(Dataset dataset, const Sample& s) {
  GroundTruth g;
  bool kitti = dataset == Dataset::Kitti2015 || dataset == Dataset::Kitti2012;
  g.all = kitti ? read_kitti_disparity(s.gt) : read_pfm_mat(s.gt);
  zero_invalid(g.all);
  if (s.gt_noc.empty()) return g;
  if (!s.noc_is_mask) {
    g.noc = read_kitti_disparity(s.gt_noc);
    if (g.noc.size() != g.all.size())
      throw Error(ErrorCode::InvalidArgument, "'" + s.gt_noc + "' differs in size from '" + s.gt + "'");
    return g;
  }
  cv::Mat mask;
  io::check_input_file(s.gt_noc, "mask");
  try {
    mask = cv::imread(s.gt_noc, cv::IMREAD_GRAYSCALE);
  } catch (const cv::Exception&) {
    mask.release();
  }
  if (mask.empty()) throw Error(ErrorCode::BadImage, "'" + s.gt_noc + "' is not a readable image");
  if (mask.size() != g.all.size())
    throw Error(ErrorCode::InvalidArgument, "'" + s.gt_noc + "' differs in size from '" + s.gt + "'");
  g.noc = g.all.clone();
  g.noc.setTo(0.f, mask != 255);
  return g;
}

}  // namespace psmnet::eval
