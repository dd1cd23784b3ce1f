// File input and output shared by the CLI's subcommands: images decoded under a size cap with decoder
// chatter folded into the one error line, and disparity maps written atomically by extension.
#pragma once
#include <opencv2/core.hpp>
#include <string>

#include "psmnet/psmnet.hpp"

namespace psmnet::cli {

// Lowers OpenCV's decode cap (see cli_io.cpp) by setting its variables and re-executing the program once.
void enforce_decode_cap(char** argv);

std::string lower_extension(const std::string& path);

// --model's value by the library's name table (psmnet::parse_architecture; CLI11 has checked the set).
psmnet::Architecture parse_arch(const std::string& s);

// 8-bit BGR whatever the file holds. Throws psmnet::Error (Io: missing; BadImage: empty, over the decode
// cap, undecodable) with a one-line message naming the file.
cv::Mat read_image(const std::string& path);

// --out must end in .pfm, .png or .npy, in an existing folder, and not be a folder.
void check_output_path(const std::string& path);

// Where a command's --json goes: a file (written atomically at the end) or, for "-", standard output.
// With "-", standard output is kept for the JSON alone: from construction on, file descriptor 1 is sent to
// standard error, so everything else the command prints (tables, progress, notes) appears there.
class JsonOutput {
 public:
  explicit JsonOutput(std::string path);
  ~JsonOutput();
  JsonOutput(const JsonOutput&) = delete;
  JsonOutput& operator=(const JsonOutput&) = delete;
  bool to_stdout() const { return stdout_fd_ >= 0; }
  // Writes text (a JSON document) to the file or to the original standard output.
  void write(const std::string& text) const;

 private:
  std::string path_;
  int stdout_fd_ = -1;  // the original standard output while diverted
};

// .pfm (float32), .npy (float32) or .png (KITTI uint16 = d * 256), through a temporary file + rename.
void write_disparity(const std::string& path, const cv::Mat& disparity);

}  // namespace psmnet::cli
