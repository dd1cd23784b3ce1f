#include "cl/program_cache.hpp"

#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>

#include "cl/runtime.hpp"
#include "io/files.hpp"
#include "psmnet/error.hpp"

namespace psmnet::ocl {

namespace fs = std::filesystem;

namespace {

constexpr char kMagic[8] = {'P', 'S', 'M', 'P', 'R', 'G', '0', '1'};

std::uint64_t fnv1a(const unsigned char* p, std::size_t n, std::uint64_t h = 1469598103934665603ull) {
  for (std::size_t i = 0; i < n; ++i) h = (h ^ p[i]) * 1099511628211ull;
  return h;
}
std::uint64_t fnv1a(const std::string& s) { return fnv1a(reinterpret_cast<const unsigned char*>(s.data()), s.size()); }

void put_u64(std::string& out, std::uint64_t v) {
  for (int i = 0; i < 8; ++i) out += char((v >> (8 * i)) & 0xff);
}

bool get_u64(const std::string& in, std::size_t& pos, std::uint64_t& v) {
  if (in.size() - pos < 8) return false;
  v = 0;
  for (int i = 0; i < 8; ++i) v |= std::uint64_t(static_cast<unsigned char>(in[pos + i])) << (8 * i);
  pos += 8;
  return true;
}

[[noreturn]] void throw_build_failure(cl_int err, const cl::Program& prog, const cl::Device& device,
                                      const std::string& name, const std::string& options) {
  std::string log = prog.getBuildInfo<CL_PROGRAM_BUILD_LOG>(device);
  throw Error(ErrorCode::OpenCL, "clBuildProgram(" + name + ".cl, '" + options + "') failed: " + error_name(err) + " (" +
                                     std::to_string(err) + ")\nbuild log:\n" + log);
}

// The program's binary for its one device; empty when the driver offers none.
std::vector<unsigned char> binary_of(const cl::Program& prog) {
  std::vector<std::size_t> sizes;
  if (prog.getInfo(CL_PROGRAM_BINARY_SIZES, &sizes) != CL_SUCCESS || sizes.size() != 1 || sizes[0] == 0) return {};
  std::vector<unsigned char> bin(sizes[0]);
  unsigned char* ptr = bin.data();
  if (clGetProgramInfo(prog(), CL_PROGRAM_BINARIES, sizeof(ptr), &ptr, nullptr) != CL_SUCCESS) return {};
  return bin;
}

}  // namespace

std::string ProgramCache::default_dir() {
  if (const char* d = std::getenv("PSMNET_PROGRAM_CACHE")) return std::string(d) == "off" ? "" : d;
  const std::string home = io::user_cache_dir();
  return home.empty() ? "" : home + "/psmnet-cl/programs";
}

bool ProgramCache::wanted_for(const DeviceInfo& info) {
  return info.platform.find("Portable Computing Language") == std::string::npos &&
         info.platform.find("Oclgrind") == std::string::npos;
}

std::string program_cache_key(const DeviceInfo& info, const std::string& source, const std::string& options) {
  return info.platform + '\n' + info.name + '\n' + info.version + '\n' + info.driver_version + '\n' + options +
         '\n' + source;
}

std::string ProgramCache::path_for(const std::string& key) const {
  char name[32];
  std::snprintf(name, sizeof name, "%016llx.bin", static_cast<unsigned long long>(fnv1a(key)));
  return dir_ + "/" + name;
}

std::optional<std::vector<unsigned char>> ProgramCache::load(const std::string& key) const {
  if (!enabled()) return std::nullopt;
  std::ifstream in(path_for(key), std::ios::binary);
  if (!in) return std::nullopt;
  const std::string all((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::size_t pos = sizeof kMagic;
  std::uint64_t key_len = 0, bin_len = 0, sum = 0;
  if (all.size() < pos || all.compare(0, pos, kMagic, pos) != 0) return std::nullopt;
  if (!get_u64(all, pos, key_len) || all.size() - pos < key_len || all.compare(pos, key_len, key) != 0 ||
      key_len != key.size())
    return std::nullopt;
  pos += key_len;
  if (!get_u64(all, pos, bin_len) || all.size() - pos < bin_len) return std::nullopt;
  std::vector<unsigned char> bin(all.begin() + std::ptrdiff_t(pos), all.begin() + std::ptrdiff_t(pos + bin_len));
  pos += bin_len;
  if (!get_u64(all, pos, sum) || pos != all.size() || sum != fnv1a(bin.data(), bin.size())) return std::nullopt;
  return bin;
}

void ProgramCache::store(const std::string& key, const std::vector<unsigned char>& binary) const {
  if (!enabled() || binary.empty()) return;
  std::error_code ec;
  fs::create_directories(dir_, ec);
  std::string out(kMagic, sizeof kMagic);
  put_u64(out, key.size());
  out += key;
  put_u64(out, binary.size());
  out.append(reinterpret_cast<const char*>(binary.data()), binary.size());
  put_u64(out, fnv1a(binary.data(), binary.size()));
  // Another process may build the same program at the same time: each writes its own temporary file and
  // the rename makes one of the (equal) entries whole in one step.
  const std::string path = path_for(key), tmp = path + ".tmp" + std::to_string(::getpid());
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    if (!f || !f.write(out.data(), std::streamsize(out.size())) || !f.flush()) {
      fs::remove(tmp, ec);
      return;
    }
  }
  fs::rename(tmp, path, ec);
  if (ec) fs::remove(tmp, ec);
}

cl::Program build_program(const cl::Context& context, const cl::Device& device, const DeviceInfo& info,
                          const std::string& name, const std::string& source, const std::string& options,
                          const ProgramCache& cache, bool* from_cache) {
  if (from_cache) *from_cache = false;
  const std::string key = cache.enabled() ? program_cache_key(info, source, options) : std::string();
  if (cache.enabled()) {
    if (auto bin = cache.load(key)) {
      cl_int err = CL_SUCCESS;
      std::vector<cl_int> status;
      cl::Program prog(context, std::vector<cl::Device>{device}, cl::Program::Binaries{*bin}, &status, &err);
      if (err == CL_SUCCESS && status.size() == 1 && status[0] == CL_SUCCESS && prog.build(std::vector<cl::Device>{device}, options.c_str()) == CL_SUCCESS) {
        if (from_cache) *from_cache = true;
        return prog;
      }
      // A binary the driver refuses (another driver build behind the same version string): rebuild below.
    }
  }
  cl_int err = CL_SUCCESS;
  cl::Program prog(context, source, false, &err);
  check(err, "clCreateProgramWithSource(" + name + ")");
  err = prog.build(std::vector<cl::Device>{device}, options.c_str());
  if (err != CL_SUCCESS) throw_build_failure(err, prog, device, name, options);
  if (cache.enabled()) cache.store(key, binary_of(prog));
  return prog;
}

}  // namespace psmnet::ocl
