// OpenCL runtime: device discovery and selection, one context + in-order queue, program builds from the
// kernels embedded in the library (cached per source and options), buffers, and optional profiling.
// Every failed call throws psmnet::Error(ErrorCode::OpenCL) naming the call; build errors carry the log.
#pragma once
#include <cstddef>
#include <functional>
#include <map>
#include <set>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "cl/opencl.hpp"
#include "cl/program_cache.hpp"
#include "psmnet/compile_share.hpp"

namespace psmnet::ocl {

// Throws psmnet::Error naming `call` and the OpenCL error code when err != CL_SUCCESS.
void check(cl_int err, const std::string& call);
const char* error_name(cl_int err);

struct DeviceInfo {
  int index = 0;            // position in the flattened list of all devices of all platforms
  std::string platform;
  std::string name;
  std::string vendor;
  std::string type;         // "CPU", "GPU", "ACCELERATOR", "OTHER"
  std::string version;
  std::string driver_version;  // CL_DRIVER_VERSION
  std::size_t global_mem_bytes = 0;
  std::size_t max_alloc_bytes = 0;
  std::size_t base_addr_align_bytes = 0;
  std::size_t global_mem_cache_bytes = 0;  // CL_DEVICE_GLOBAL_MEM_CACHE_SIZE (PoCL: the last-level cache)
  std::size_t max_work_group_size = 0;
  std::size_t local_mem_bytes = 0;      // CL_DEVICE_LOCAL_MEM_SIZE
  unsigned native_float_width = 0;      // CL_DEVICE_NATIVE_VECTOR_WIDTH_FLOAT: PoCL 8 on AVX2, 16 on AVX-512
  unsigned compute_units = 0;
  bool is_cpu = false;                  // the device class the kernels' tiles and launch shapes are chosen for
  bool class_forced = false;            // is_cpu and the GPU limits come from PSMNET_DEVICE_CLASS
  bool is_default = false;              // the device the empty selector takes
};

// Every device of every platform, in a stable order, and one note per platform that was skipped because
// it could not list its devices (any clGetDeviceIDs error but CL_DEVICE_NOT_FOUND): such a platform
// hides no other. Empty when no OpenCL platform is installed.
//
// PSMNET_DEVICE_CLASS=gpu (or cpu) makes every device that class for tile, work-group and algorithm
// choices, so the GPU paths run on PoCL and Oclgrind in tests; gpu also clamps the limits to a GPU's:
// at most 256 work-items per group, 48 KiB of local memory, a quarter of the global memory per buffer.
// PSMNET_DEVICE_MEMORY=BYTES caps every device's global memory and largest buffer at BYTES, as a smaller
// device has them (tests and checks of what a small GPU does: where the whole image no longer fits).
// PSMNET_INJECT_CL_ERROR=clGetDeviceIDs:<platform substring> makes that platform's clGetDeviceIDs fail.
struct DeviceDiscovery {
  std::vector<DeviceInfo> devices;
  std::vector<std::string> notes;  // "platform 'X' skipped: clGetDeviceIDs failed: CL_... (-5)"
};
DeviceDiscovery discover_devices();
std::vector<DeviceInfo> list_devices();
// The device Runtime(selector) would take (same rule, same errors), without making a context.
DeviceInfo find_device(const std::string& selector);

// Private memory per work-item a GPU-class launch may use (CL_KERNEL_PRIVATE_MEM_SIZE, checked by
// Runtime::enqueue): 2 KiB, within a GPU's registers per thread. PoCL reports 1 KiB whatever the kernel, so
// on PoCL the stock-clang CTest's nvptx build is what holds the GPU tiles to it.
constexpr std::size_t kGpuPrivateBytes = 2048;

// One launch as the op asked for it (Runtime::record_launches).
struct Launch {
  std::string kernel, label;
  std::vector<std::size_t> global, local;  // local empty: cl::NullRange
};

// One kernel enqueue recorded while profiling is on.
struct ProfiledKernel {
  std::string label;
  std::string kernel;  // its function name: an op's launches by kernel (a Winograd form's transforms, GEMM)
  cl::Event event;
  double seconds() const;  // device time, CL_PROFILING_COMMAND_END - START; a failure names the label
};

class Runtime {
 public:
  // selector: "" = the default device (the first GPU, else the first CPU, else the first device); a number =
  // that index of list_devices();
  // otherwise a case-insensitive substring of "platform device" names. Unknown selectors throw Device.
  explicit Runtime(const std::string& selector = "", bool profiling = false);
  ~Runtime();  // waits for what is queued
  Runtime(Runtime&&) = default;  // the moved-from one holds no queue
  Runtime& operator=(Runtime&&) = delete;

  const DeviceInfo& info() const { return info_; }
  const cl::Context& context() const { return context_; }
  const cl::CommandQueue& queue() const { return queue_; }
  bool profiling() const { return profiling_; }

  // A kernel from kernels/<program>.cl built with `options` (e.g. "-DTILE_CO=8"). Builds are cached in
  // this object, and across processes in the program binary cache where the driver keeps none
  // (cl/program_cache.hpp).
  cl::Kernel kernel(const std::string& program, const std::string& kernel_name,
                    const std::string& options = "");

  cl::Buffer alloc(std::size_t bytes, cl_mem_flags flags = CL_MEM_READ_WRITE) const;
  cl::Buffer upload(const void* data, std::size_t bytes, cl_mem_flags flags = CL_MEM_READ_ONLY) const;
  template <typename T>
  cl::Buffer upload(const std::vector<T>& v, cl_mem_flags flags = CL_MEM_READ_ONLY) const {
    return upload(v.data(), v.size() * sizeof(T), flags);
  }
  void write(const cl::Buffer& buf, std::size_t offset_bytes, std::size_t bytes, const void* src) const;
  void read(const cl::Buffer& buf, std::size_t offset_bytes, std::size_t bytes, void* dst) const;

  // Enqueue an NDRange; `label` names the op in errors and in the profile. local may be cl::NullRange.
  //
  // Fault injection, for testing error paths (a device loss or CL_OUT_OF_RESOURCES cannot be forced):
  // when the environment variable PSMNET_INJECT_CL_ERROR is set at construction, to an op label, or to
  // "clFinish" or "clEnqueueReadBuffer", that call fails with CL_OUT_OF_RESOURCES as if the device
  // had returned it (the message says it was injected); "label@N" fails that op's N-th and later launches.
  // Unset: no cost beyond one string compare.
  void enqueue(const cl::Kernel& kernel, const cl::NDRange& global, const cl::NDRange& local,
               const std::string& label);
  // enqueue with a fixed work-group shape (CPU 4 x 4 x 1, GPU 8 x 8 x 1; 2D: 8 x 4 / 16 x 16) and the
  // global size rounded up to it; the kernel must exit for the extra work-items. Why not NullRange:
  // PoCL compiles one work-group function per local size, so its choice made every new input size pay
  // seconds of compiles, and for small grids it picked work-groups of thousands of items whose private
  // tiles overflowed the worker thread's stack (a crash in deconv3d at 256x256).
  void enqueue_fixed(const cl::Kernel& kernel, const cl::NDRange& global, const std::string& label);
  void finish() const;

  // Tests of launch shapes: every launch from now on is appended to *into (nullptr: stop recording) and,
  // with execute false, not enqueued, so a large input's shapes are checked in milliseconds.
  void record_launches(std::vector<Launch>* into, bool execute) { launches_ = into, execute_ = execute; }

  // Profiling: the kernels enqueued since the last take, with their events (empty unless profiling).
  std::vector<ProfiledKernel> take_profile();

  // Seconds spent building programs so far (cold or warm, depending on the PoCL or the binary cache).
  double build_seconds() const { return build_seconds_; }
  // Called once, right after the first program build that took long enough (kColdBuildSeconds) to have
  // missed the driver's own cache: the sign of a first run, when the compiles ahead will take seconds.
  // An exception from it is swallowed (it may only print or start helpers, never fail a build).
  void on_cold_build(std::function<void()> hook) { cold_build_hook_ = std::move(hook); }
  // A build from PoCL's cache takes 0.05-0.1 s on a 2-core Xeon, a compile from source 0.3-2 s.
  static constexpr double kColdBuildSeconds = 0.25;
  // Another process compiling the same network (psmnet::CompileShare): each program build and each first
  // launch of a kernel at a work-group size is claimed first; a first launch then runs alone on the queue
  // (the driver compiles when it runs), so that a claim is made when its compile starts.
  void share_compiles(CompileShare share) { share_ = std::move(share); }

 private:
  DeviceInfo info_;
  cl::Device device_;
  cl::Context context_;
  cl::CommandQueue queue_;
  bool profiling_ = false;
  std::map<std::pair<std::string, std::string>, cl::Program> programs_;
  std::vector<ProfiledKernel> profile_;
  double build_seconds_ = 0.0;
  ProgramCache program_cache_;
  std::string inject_;  // PSMNET_INJECT_CL_ERROR at construction ("" = none), without an "@N"
  int inject_from_ = 1, inject_count_ = 0;  // fail from the inject_from_-th launch of that label on
  std::function<void()> cold_build_hook_;
  bool trace_ = false;  // PSMNET_TRACE_BUILDS: time each program build and each first enqueue on stderr
  std::string program_log_;  // PSMNET_PROGRAM_LOG: a file that gets "program<TAB>options<TAB>kernel" per kernel made
  std::set<std::string> traced_;
  CompileShare share_;
  std::map<cl_program, std::string> program_keys_;  // "program.cl options" of each program built here
  std::map<std::string, bool> launched_;            // the share's launch keys asked for: false = skipped
  std::vector<Launch>* launches_ = nullptr;
  bool execute_ = true;
};

// Sets kernel arguments first, first + 1, ... to args in order; a failure throws naming `what` (the op
// and its label). Returns the index after the last one set.
template <typename... Args>
cl_uint set_args_from(cl::Kernel& k, cl_uint first, const std::string& what, const Args&... args) {
  cl_uint i = first;
  auto one = [&](const auto& v) {
    const cl_int err = k.setArg(i++, v);
    if (err != CL_SUCCESS) check(err, "clSetKernelArg(" + what + ", arg " + std::to_string(i - 1) + ")");
  };
  (one(args), ...);
  return i;
}
// All of a kernel's arguments from 0.
template <typename... Args>
cl_uint set_args(cl::Kernel& k, const std::string& what, const Args&... args) {
  return set_args_from(k, 0, what, args...);
}

// Round n up to a multiple of m (m > 0).
inline std::size_t round_up(std::size_t n, std::size_t m) { return (n + m - 1) / m * m; }

}  // namespace psmnet::ocl
