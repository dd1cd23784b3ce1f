// Refuses a run whose outputs would write over one of its own inputs, or two of whose outputs name one
// file, before anything is read or written. Files that exist are compared by device and inode (so
// symlinks, hard links, "./x" and "x" are the same file); paths that do not exist yet by their normalised
// absolute form (symlinked folders resolved).
#pragma once
#include <map>
#include <string>

namespace psmnet::cli {

class PathGuard {
 public:
  // flag: the option the path came from, as the user typed it (e.g. "--left", "--out-dir"). Empty paths
  // are ignored.
  void input(const std::string& flag, const std::string& path);
  // Throws psmnet::Error(InvalidArgument) at once when path is the same file as an input or an output
  // registered before, naming both flags and both paths.
  void output(const std::string& flag, const std::string& path);

 private:
  struct Named {
    std::string flag, path;
    bool is_output = false;
  };
  std::map<std::string, Named> seen_;  // file identity -> the first flag and path that named it
};

// The identity PathGuard compares: "dev:ino" for an existing file (symlinks followed), else "path:" and
// the normalised absolute path. Exposed for tests.
std::string file_identity(const std::string& path);

}  // namespace psmnet::cli
