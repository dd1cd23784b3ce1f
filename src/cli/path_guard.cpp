#include "cli/path_guard.hpp"

#include <sys/stat.h>

#include <filesystem>

#include "psmnet/error.hpp"

namespace fs = std::filesystem;

namespace psmnet::cli {

std::string file_identity(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) == 0)
    return std::to_string(static_cast<unsigned long long>(st.st_dev)) + ":" +
           std::to_string(static_cast<unsigned long long>(st.st_ino));
  // Not there yet: weakly_canonical resolves the part that exists (a symlinked folder) and removes
  // "." and ".." from the rest.
  std::error_code ec;
  fs::path p = fs::weakly_canonical(fs::absolute(path, ec), ec);
  if (ec) p = fs::absolute(path, ec).lexically_normal();
  return "path:" + p.string();
}

void PathGuard::input(const std::string& flag, const std::string& path) {
  if (path.empty()) return;
  seen_.emplace(file_identity(path), Named{flag, path, false});
}

void PathGuard::output(const std::string& flag, const std::string& path) {
  if (path.empty() || path == "-") return;  // "-": standard output
  // A device or FIFO (/dev/null, /dev/stdout) is written through, never replaced: two outputs may share it.
  struct stat st {};
  if (::stat(path.c_str(), &st) == 0 && !S_ISREG(st.st_mode) && !S_ISDIR(st.st_mode)) return;
  auto [it, fresh] = seen_.emplace(file_identity(path), Named{flag, path, true});
  if (fresh) return;
  const Named& first = it->second;
  throw Error(ErrorCode::InvalidArgument,
              flag + " '" + path + "' is the same file as " + first.flag + " '" + first.path + "': " +
                  (first.is_output ? "two outputs of one run cannot share a file" : "an output must not overwrite an input"));
}

}  // namespace psmnet::cli
