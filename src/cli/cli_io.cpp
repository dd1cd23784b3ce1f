#include "cli/cli_io.hpp"

#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <utility>
#include <opencv2/imgcodecs.hpp>
#include <vector>

#include "io/array_io.hpp"
#include "psmnet/error.hpp"

namespace fs = std::filesystem;

namespace psmnet::cli {
namespace {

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

}  // namespace

psmnet::Architecture parse_arch(const std::string& s) {
  return psmnet::parse_architecture(s);
}

std::string lower_extension(const std::string& path) {
  std::string ext = fs::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  return ext;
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

cv::Mat read_image(const std::string& path) {
  io::check_input_file(path, "image");  // a FIFO would block imread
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

JsonOutput::JsonOutput(std::string path) : path_(std::move(path)) {
  if (path_ != "-") return;
  std::fflush(stdout);
  stdout_fd_ = ::dup(STDOUT_FILENO);
  if (stdout_fd_ < 0 || ::dup2(STDERR_FILENO, STDOUT_FILENO) < 0)
    throw Error(ErrorCode::Io, std::string("--json -: cannot set standard output aside (") + std::strerror(errno) + ")");
}

JsonOutput::~JsonOutput() {
  if (stdout_fd_ < 0) return;
  std::fflush(stdout);
  ::dup2(stdout_fd_, STDOUT_FILENO);
  ::close(stdout_fd_);
}

void JsonOutput::write(const std::string& text) const {
  if (stdout_fd_ < 0) {
    psmnet::io::write_file_atomic(path_, text);
    return;
  }
  std::fflush(stdout);
  for (std::size_t done = 0; done < text.size();) {
    const ssize_t n = ::write(stdout_fd_, text.data() + done, text.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) throw Error(ErrorCode::Io, std::string("--json -: cannot write standard output (") + std::strerror(errno) + ")");
    done += std::size_t(n);
  }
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


}  // namespace psmnet::cli
