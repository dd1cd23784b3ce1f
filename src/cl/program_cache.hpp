// A program binary cache for OpenCL drivers that keep none of their own: Intel's CPU runtime rebuilt every
// program in every process (6-7 s of builds per start). The binaries (clGetProgramInfo(CL_PROGRAM_BINARIES))
// are stored one file per key, the key being platform, device, driver version, build options and the full
// source text, in $PSMNET_PROGRAM_CACHE, else $XDG_CACHE_HOME/psmnet-cl/programs, else
// ~/.cache/psmnet-cl/programs. Written atomically (temporary file + rename); an entry that does not read
// back whole (truncated, another key, a bad checksum, a binary the driver refuses) is ignored and rebuilt.
// Never used on PoCL, whose own kernel cache also keeps the work-group functions it compiles per launch
// shape, nor on Oclgrind, a simulator whose builds are cheap.
#pragma once
#include <optional>
#include <string>
#include <vector>

#include "cl/opencl.hpp"

namespace psmnet::ocl {

struct DeviceInfo;

class ProgramCache {
 public:
  // dir "" = disabled: load finds nothing, store keeps nothing.
  explicit ProgramCache(std::string dir = "") : dir_(std::move(dir)) {}

  // The folder from the environment (above); "" when PSMNET_PROGRAM_CACHE=off or no home is known.
  static std::string default_dir();
  // Whether a device's driver needs this cache: false for PoCL and Oclgrind.
  static bool wanted_for(const DeviceInfo& info);

  bool enabled() const { return !dir_.empty(); }
  const std::string& dir() const { return dir_; }
  // The file that holds `key`'s entry (a hash of the key; the entry repeats the whole key).
  std::string path_for(const std::string& key) const;

  std::optional<std::vector<unsigned char>> load(const std::string& key) const;
  // Best effort: a cache that cannot be written only costs the next process a rebuild.
  void store(const std::string& key, const std::vector<unsigned char>& binary) const;

 private:
  std::string dir_;
};

// The cache key of one program build.
std::string program_cache_key(const DeviceInfo& info, const std::string& source, const std::string& options);

// Builds `source` with `options` for `device`: from the cache's binary when it holds a good one, else from
// source, storing the binary for next time. A failed source build throws psmnet::Error naming `name` and
// the options, with the build log. *from_cache (when given) says which way it went.
cl::Program build_program(const cl::Context& context, const cl::Device& device, const DeviceInfo& info,
                          const std::string& name, const std::string& source, const std::string& options,
                          const ProgramCache& cache, bool* from_cache = nullptr);

}  // namespace psmnet::ocl
