// psmnet-cl: the command line. Every failure inside the library is a psmnet::Error; it is caught once
// here, printed as one line, and turned into a non-zero exit code.
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "cli/eval_command.hpp"
#include "cli/infer_outputs.hpp"
#include "io/array_io.hpp"
#include "psmnet/psmnet.hpp"

namespace fs = std::filesystem;
using psmnet::Error;
using psmnet::ErrorCode;

namespace {

enum ExitCode { kOk = 0, kUsage = 2, kInput = 3, kCheckpoint = 4, kDevice = 5, kInternal = 6 };

int exit_code(ErrorCode c) {
  switch (c) {
    case ErrorCode::InvalidArgument:
    case ErrorCode::Io:
    case ErrorCode::BadImage: return kInput;
    case ErrorCode::BadCheckpoint: return kCheckpoint;
    case ErrorCode::Device:
    case ErrorCode::OpenCL: return kDevice;
  }
  return kInternal;
}

std::string lower_extension(const std::string& path) {
  std::string ext = fs::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  return ext;
}

// Decode cap: OpenCV allocates the whole image from the size a file's header declares, so a few bytes can
// ask for gigabytes (its default cap is 2^30 pixels = 3 GiB as BGR). We lower it to what any image the
// network can run on needs: 32768 a side (validate_size's limit) and 8192 x 8192 = 67,108,864 pixels.
// OpenCV 4.6 reads OPENCV_IO_MAX_IMAGE_{WIDTH,HEIGHT,PIXELS} once, into namespace-scope constants of
// loadsave.cpp initialised while libopencv_imgcodecs is loaded, i.e. before main: a setenv in main is
// ignored. So main sets them and re-executes itself once (enforce_decode_cap).
constexpr const char* kMaxSide = "32768";
constexpr const char* kMaxPixels = "67108864";
const std::string kCapText = "at most 32768 pixels a side and 67108864 pixels (8192x8192) in all";

bool env_is(const char* name, const char* value) {
  const char* v = std::getenv(name);
  return v && std::strcmp(v, value) == 0;
}

void enforce_decode_cap(char** argv) {
  if (env_is("OPENCV_IO_MAX_IMAGE_WIDTH", kMaxSide) && env_is("OPENCV_IO_MAX_IMAGE_HEIGHT", kMaxSide) &&
      env_is("OPENCV_IO_MAX_IMAGE_PIXELS", kMaxPixels))
    return;  // already in force (this is the re-executed process)
  if (std::getenv("PSMNET_DECODE_CAP_REEXEC")) return;  // the re-exec did not take effect: do not loop
  setenv("OPENCV_IO_MAX_IMAGE_WIDTH", kMaxSide, 1);
  setenv("OPENCV_IO_MAX_IMAGE_HEIGHT", kMaxSide, 1);
  setenv("OPENCV_IO_MAX_IMAGE_PIXELS", kMaxPixels, 1);
  setenv("PSMNET_DECODE_CAP_REEXEC", "1", 1);
  execv("/proc/self/exe", argv);
  // exec failed (no /proc): go on under OpenCV's own, higher cap.
}

// Runs f with file descriptor 2 sent to a temporary file and returns what was written there: decoders
// (libpng: "libpng error: ...") print to stderr, which would break the one-line error rule.
template <typename F>
std::string capture_stderr(F f) {
  std::fflush(stderr);
  FILE* tmp = std::tmpfile();
  const int saved = tmp ? dup(2) : -1;
  if (saved < 0 || dup2(fileno(tmp), 2) < 0) {
    if (saved >= 0) close(saved);
    if (tmp) std::fclose(tmp);
    f();
    return "";
  }
  auto restore = [&] {
    std::fflush(stderr);
    dup2(saved, 2);
    close(saved);
  };
  try {
    f();
  } catch (...) {
    restore();
    std::fclose(tmp);
    throw;
  }
  restore();
  std::string text;
  std::rewind(tmp);
  char buf[512];
  for (std::size_t n; (n = std::fread(buf, 1, sizeof buf, tmp)) > 0;) text.append(buf, n);
  std::fclose(tmp);
  return text;
}

std::string first_line(const std::string& s) {
  std::size_t b = s.find_first_not_of(" \n\r\t");
  if (b == std::string::npos) return "";
  std::size_t e = s.find_first_of("\n\r", b);
  return s.substr(b, e == std::string::npos ? std::string::npos : e - b);
}

cv::Mat read_image(const std::string& path) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) throw Error(ErrorCode::Io, "cannot open image '" + path + "'");
  if (fs::file_size(path, ec) == 0) throw Error(ErrorCode::BadImage, "'" + path + "' is empty (0 bytes), not an image");
  cv::Mat m;
  bool over_cap = false;
  // Decoder chatter goes to the error line when decoding fails; warnings of a decoded image are dropped.
  std::string said = capture_stderr([&] {
    try {
      // 8-bit BGR whatever the file holds: grey is replicated, alpha dropped, 16-bit reduced to its high byte.
      m = cv::imread(path, cv::IMREAD_COLOR);
    } catch (const cv::Exception& e) {
      over_cap = std::strstr(e.what(), "CV_IO_MAX_IMAGE_") != nullptr;
      m.release();
    }
  });
  if (over_cap)
    throw Error(ErrorCode::BadImage, "'" + path + "' declares an image larger than the decode cap (" + kCapText + ")");
  if (m.empty()) {
    std::string why = first_line(said);
    throw Error(ErrorCode::BadImage, "'" + path + "' is not a readable image" + (why.empty() ? "" : " (" + why + ")"));
  }
  return m;
}

void check_output_path(const std::string& path) {
  std::string ext = lower_extension(path);
  if (ext != ".pfm" && ext != ".png" && ext != ".npy")
    throw Error(ErrorCode::InvalidArgument, "--out '" + path + "' must end in .pfm, .png or .npy");
  fs::path dir = fs::path(path).parent_path();
  std::error_code ec;
  if (!dir.empty() && !fs::is_directory(dir, ec))
    throw Error(ErrorCode::Io, "--out folder '" + dir.string() + "' does not exist");
  if (fs::is_directory(path, ec)) throw Error(ErrorCode::Io, "--out '" + path + "' is a directory");
}

// Writes through a temporary file that is renamed at the end: a failure never leaves a partial file.
void write_disparity(const std::string& path, const cv::Mat& disp) {
  std::string ext = lower_extension(path);
  if (ext == ".pfm") {
    psmnet::io::write_pfm(path, disp.rows, disp.cols, disp.ptr<float>());
  } else if (ext == ".npy") {
    psmnet::io::FloatArray a;
    a.shape = {disp.rows, disp.cols};
    a.data.assign(disp.ptr<float>(), disp.ptr<float>() + disp.total());
    psmnet::io::write_npy(path, a);
  } else {
    // KITTI convention: uint16 = disparity * 256, rounded; 0 means invalid.
    cv::Mat u16;
    disp.convertTo(u16, CV_16U, 256.0);
    std::vector<uchar> png;
    if (!cv::imencode(".png", u16, png)) throw Error(ErrorCode::Io, "cannot encode '" + path + "' as PNG");
    psmnet::io::write_file_atomic(path, std::string(png.begin(), png.end()));
  }
}

psmnet::Architecture parse_arch(const std::string& s) {
  if (s == "stackhourglass") return psmnet::Architecture::StackHourglass;
  if (s == "basic") return psmnet::Architecture::Basic;
  return psmnet::Architecture::Auto;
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

}  // namespace

int main(int argc, char** argv) {
  enforce_decode_cap(argv);
  CLI::App app{"psmnet-cl: PSMNet stereo disparity on OpenCL devices"};
  app.require_subcommand(1);
  app.set_version_flag("--version", std::string("psmnet-cl ") + PSMNET_VERSION);

  // devices
  auto* devices = app.add_subcommand("devices", "List OpenCL devices with the index --device takes");
  devices->footer("Example: psmnet-cl devices");

  // plan
  int plan_h = 0, plan_w = 0, plan_d = 192;
  std::string plan_model = "stackhourglass", plan_device;
  bool plan_json = false;
  auto* plan = app.add_subcommand("plan", "Print the device memory plan for an input size (no weights needed)");
  plan->add_option("--height", plan_h, "Image height in pixels")->required();
  plan->add_option("--width", plan_w, "Image width in pixels")->required();
  plan->add_option("--max-disparity", plan_d, "Maximum disparity D (multiple of 4; of 16 for stackhourglass)")
      ->capture_default_str();
  plan->add_option("--model", plan_model, "stackhourglass or basic")
      ->check(CLI::IsMember({"stackhourglass", "basic"}))
      ->capture_default_str();
  plan->add_option("--device", plan_device, "Device index or name substring (default: first CPU device)");
  plan->add_flag("--json", plan_json, "Print JSON: arena_bytes, lower_bound_bytes, unshared_bytes, weights_bytes");
  plan->footer("Example: psmnet-cl plan --height 384 --width 1248 --max-disparity 192 --json");

  // infer
  std::string weights, left_path, right_path, out_path, model_name = "auto", device;
  int max_disp = 192;
  bool align_corners = false;
  auto* infer = app.add_subcommand("infer", "Compute the disparity of a rectified stereo pair");
  infer->add_option("--weights", weights, "PyTorch checkpoint (*.tar from torch.save, zip or legacy format)")->required();
  infer->add_option("--left", left_path, "Left image")->required();
  infer->add_option("--right", right_path, "Right image")->required();
  infer->add_option("--out", out_path, "Output disparity: .pfm (float32), .png (KITTI uint16 = d*256), .npy (float32)")
      ->required();
  infer->add_option("--max-disparity", max_disp, "Maximum disparity D (multiple of 4; of 16 for stackhourglass)")
      ->capture_default_str();
  infer->add_flag("--align-corners", align_corners,
                  "Upsample with align_corners=True (checkpoints trained under PyTorch 0.4.0, e.g. the original KITTI release)");
  infer->add_option("--model", model_name, "auto, stackhourglass or basic")
      ->check(CLI::IsMember({"auto", "stackhourglass", "basic"}))
      ->capture_default_str();
  infer->add_option("--device", device, "Device index or name substring (default: first CPU device)");
  psmnet::cli::InferOutputs extra;
  extra.add_options(*infer);
  infer->footer("Example: psmnet-cl infer --weights pretrained_model_KITTI2015.tar --left L.png --right R.png --out disp.png");

  psmnet::cli::add_eval_command(app);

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
      auto list = psmnet::list_devices();
      if (list.empty()) throw Error(ErrorCode::Device, "no OpenCL device found (is pocl-opencl-icd installed?)");
      for (auto& d : list)
        std::cout << d.index << ": " << d.platform << " / " << d.name << " [" << d.type << ", "
                  << mib(d.global_mem_bytes) << "]\n";
    } else if (*plan) {
      auto r = psmnet::plan_memory(parse_arch(plan_model), plan_h, plan_w, plan_d, plan_device);
      if (plan_json) {
        nlohmann::json j{{"arena_bytes", r.arena_bytes},
                         {"lower_bound_bytes", r.lower_bound_bytes},
                         {"unshared_bytes", r.unshared_bytes},
                         {"weights_bytes", r.weights_bytes}};
        std::cout << j.dump(2) << "\n";
      } else {
        std::cout << plan_model << " " << plan_w << "x" << plan_h << " D=" << plan_d << "\n"
                  << "  arena:        " << r.arena_bytes << " bytes (" << mib(r.arena_bytes) << ")\n"
                  << "  lower bound:  " << r.lower_bound_bytes << " bytes (" << mib(r.lower_bound_bytes) << ")\n"
                  << "  no sharing:   " << r.unshared_bytes << " bytes (" << mib(r.unshared_bytes) << ")\n"
                  << "  weights:      " << r.weights_bytes << " bytes (" << mib(r.weights_bytes) << ")\n"
                  << "  arena / lower bound: " << double(r.arena_bytes) / double(r.lower_bound_bytes) << "\n";
        if (!r.device_name.empty())
          std::cout << "  device:       " << (r.fits_device ? r.device_name + ": fits" : "does not fit: " + r.fit_problem)
                    << "\n";
      }
    } else if (*infer) {
      check_output_path(out_path);
      extra.validate();
      cv::Mat left = read_image(left_path);
      cv::Mat right = read_image(right_path);
      if (left.size() != right.size())
        throw Error(ErrorCode::InvalidArgument, "left and right images differ in size: " + std::to_string(left.cols) +
                                                    "x" + std::to_string(left.rows) + " vs " +
                                                    std::to_string(right.cols) + "x" + std::to_string(right.rows));
      extra.set_image_size(left.cols, left.rows);
      psmnet::ModelOptions mo;
      mo.device = device;
      mo.architecture = parse_arch(model_name);
      psmnet::InferOptions io;
      io.max_disparity = max_disp;
      io.align_corners = align_corners;
      auto t0 = std::chrono::steady_clock::now();
      psmnet::Model model(weights, mo);
      auto t1 = std::chrono::steady_clock::now();
      psmnet::InferResult res;
      if (extra.wants_confidence())
        res = model.infer_full(left, right, io);
      else
        res.disparity = model.infer(left, right, io);
      const cv::Mat& disp = res.disparity;
      auto t2 = std::chrono::steady_clock::now();
      write_disparity(out_path, disp);
      extra.write(left, disp, res.confidence, max_disp);
      double mn, mx;
      cv::minMaxLoc(disp, &mn, &mx);
      std::fprintf(stderr, "%s: %dx%d, %s model on %s, load %.2f s (kernel builds %.2f s), infer %.2f s, disparity %.2f..%.2f\n",
                   out_path.c_str(), left.cols, left.rows, psmnet::architecture_name(model.architecture()),
                   model.device().name.c_str(), std::chrono::duration<double>(t1 - t0).count(),
                   model.kernel_build_seconds(), std::chrono::duration<double>(t2 - t1).count(), mn, mx);
    } else if (app.got_subcommand("eval")) {
      psmnet::cli::run_eval_command();
    }
  } catch (const Error& e) {
    std::cerr << "psmnet-cl: " << e.what() << "\n";
    return exit_code(e.code());
  } catch (const std::bad_alloc&) {
    std::cerr << "psmnet-cl: out of host memory\n";
    return kInternal;
  } catch (const std::exception& e) {
    std::cerr << "psmnet-cl: internal error: " << one_line(e.what()) << "\n";
    return kInternal;
  }
  return kOk;
}
