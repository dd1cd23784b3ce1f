#include "cl/runtime.hpp"

#include <algorithm>
#include <cctype>
#include <chrono>
#include <mutex>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "cl/kernel_sources.hpp"
#include "psmnet/error.hpp"

namespace psmnet::ocl {

const char* error_name(cl_int err) {
  switch (err) {
#define PSMNET_CL_ERR(e) \
  case e:                \
    return #e;
    PSMNET_CL_ERR(CL_SUCCESS)
    PSMNET_CL_ERR(CL_DEVICE_NOT_FOUND)
    PSMNET_CL_ERR(CL_DEVICE_NOT_AVAILABLE)
    PSMNET_CL_ERR(CL_COMPILER_NOT_AVAILABLE)
    PSMNET_CL_ERR(CL_MEM_OBJECT_ALLOCATION_FAILURE)
    PSMNET_CL_ERR(CL_OUT_OF_RESOURCES)
    PSMNET_CL_ERR(CL_OUT_OF_HOST_MEMORY)
    PSMNET_CL_ERR(CL_PROFILING_INFO_NOT_AVAILABLE)
    PSMNET_CL_ERR(CL_BUILD_PROGRAM_FAILURE)
    PSMNET_CL_ERR(CL_MISALIGNED_SUB_BUFFER_OFFSET)
    PSMNET_CL_ERR(CL_INVALID_VALUE)
    PSMNET_CL_ERR(CL_INVALID_DEVICE)
    PSMNET_CL_ERR(CL_INVALID_CONTEXT)
    PSMNET_CL_ERR(CL_INVALID_COMMAND_QUEUE)
    PSMNET_CL_ERR(CL_INVALID_MEM_OBJECT)
    PSMNET_CL_ERR(CL_INVALID_BUILD_OPTIONS)
    PSMNET_CL_ERR(CL_INVALID_PROGRAM)
    PSMNET_CL_ERR(CL_INVALID_PROGRAM_EXECUTABLE)
    PSMNET_CL_ERR(CL_INVALID_KERNEL_NAME)
    PSMNET_CL_ERR(CL_INVALID_KERNEL)
    PSMNET_CL_ERR(CL_INVALID_ARG_INDEX)
    PSMNET_CL_ERR(CL_INVALID_ARG_VALUE)
    PSMNET_CL_ERR(CL_INVALID_ARG_SIZE)
    PSMNET_CL_ERR(CL_INVALID_KERNEL_ARGS)
    PSMNET_CL_ERR(CL_INVALID_WORK_DIMENSION)
    PSMNET_CL_ERR(CL_INVALID_WORK_GROUP_SIZE)
    PSMNET_CL_ERR(CL_INVALID_WORK_ITEM_SIZE)
    PSMNET_CL_ERR(CL_INVALID_GLOBAL_OFFSET)
    PSMNET_CL_ERR(CL_INVALID_EVENT)
    PSMNET_CL_ERR(CL_INVALID_OPERATION)
    PSMNET_CL_ERR(CL_INVALID_BUFFER_SIZE)
    PSMNET_CL_ERR(CL_INVALID_GLOBAL_WORK_SIZE)
    PSMNET_CL_ERR(CL_PLATFORM_NOT_FOUND_KHR)
#undef PSMNET_CL_ERR
    default:
      return "unknown OpenCL error";
  }
}

void check(cl_int err, const std::string& call) {
  if (err == CL_SUCCESS) return;
  std::ostringstream msg;
  msg << call << " failed: " << error_name(err) << " (" << err << ")";
  throw Error(ErrorCode::OpenCL, msg.str());
}

namespace {

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

std::string trim(std::string s) {
  while (!s.empty() && (s.back() == '\0' || std::isspace(static_cast<unsigned char>(s.back())))) s.pop_back();
  std::size_t b = 0;
  while (b < s.size() && std::isspace(static_cast<unsigned char>(s[b]))) ++b;
  return s.substr(b);
}

std::string type_name(cl_device_type t) {
  if (t & CL_DEVICE_TYPE_CPU) return "CPU";
  if (t & CL_DEVICE_TYPE_GPU) return "GPU";
  if (t & CL_DEVICE_TYPE_ACCELERATOR) return "ACCELERATOR";
  return "OTHER";
}

constexpr const char* kInjectedNote = " [injected by PSMNET_INJECT_CL_ERROR]";

struct Found {
  DeviceInfo info;
  cl::Device device;
};

struct Discovered {
  std::vector<Found> found;
  std::vector<std::string> notes;
};

// PSMNET_DEVICE_CLASS: "gpu" or "cpu" forces that class on every device (runtime.hpp); anything else is
// refused, so that a typo does not silently test the wrong class.
void apply_class_override(DeviceInfo& i) {
  const char* forced = std::getenv("PSMNET_DEVICE_CLASS");
  if (!forced || !*forced) return;
  const std::string c = lower(forced);
  if (c != "gpu" && c != "cpu")
    throw Error(ErrorCode::Device, "PSMNET_DEVICE_CLASS must be \"gpu\" or \"cpu\", got \"" + std::string(forced) + "\"");
  i.class_forced = true;
  i.is_cpu = c == "cpu";
  if (!i.is_cpu) {  // a GPU's limits (DESIGN §6): what the GPU tiles and launch shapes must respect
    i.max_work_group_size = std::min<std::size_t>(i.max_work_group_size, 256);
    i.local_mem_bytes = std::min<std::size_t>(i.local_mem_bytes, 48 * 1024);
    i.max_alloc_bytes = std::min(i.max_alloc_bytes, i.global_mem_bytes / 4);
  }
}

// PSMNET_DEVICE_MEMORY: a byte count that caps every device's global memory and largest buffer, as a smaller
// device has them (runtime.hpp); anything but a positive decimal integer is refused.
void apply_memory_override(DeviceInfo& i) {
  const char* cap = std::getenv("PSMNET_DEVICE_MEMORY");
  if (!cap || !*cap) return;
  const std::string text = cap;
  std::size_t bytes = 0;
  bool ok = text.find_first_not_of("0123456789") == std::string::npos && text.size() <= 19;
  if (ok) bytes = std::stoull(text);
  if (!ok || bytes == 0)
    throw Error(ErrorCode::Device, "PSMNET_DEVICE_MEMORY must be a positive number of bytes, got \"" + text + "\"");
  i.global_mem_bytes = std::min(i.global_mem_bytes, bytes);
  i.max_alloc_bytes = std::min(i.max_alloc_bytes, bytes);
}

// PoCL 3.1 aborts the process (an assertion in pocl_cache.c) when POCL_CACHE_DIR is set but empty:
// refused in one line before the first OpenCL call loads it.
void check_pocl_cache_dir() {
  const char* dir = std::getenv("POCL_CACHE_DIR");
  if (dir && !*dir)
    throw Error(ErrorCode::Device, "POCL_CACHE_DIR is set but empty (PoCL aborts on it): unset it or name a folder");
}

Discovered all_devices() {
  check_pocl_cache_dir();
  // The ICD loader (ocl-icd) loads its vendor list on the first clGetPlatformIDs and is not safe when two
  // threads do that at once: one of them saw no platform (two Models created in two threads). This lock
  // and files.cpp's signal state are the process-wide state, and this one guards a library's, not ours.
  static std::mutex discovery;
  std::lock_guard<std::mutex> lock(discovery);
  std::vector<cl::Platform> platforms;
  cl_int err = cl::Platform::get(&platforms);
  // The ICD loader reports "no platform" as an error code; that means an empty list, not a failure.
  if (err == CL_PLATFORM_NOT_FOUND_KHR || platforms.empty()) return {};
  check(err, "clGetPlatformIDs");
  std::string inject;  // PSMNET_INJECT_CL_ERROR=clGetDeviceIDs:<platform substring>
  if (const char* e = std::getenv("PSMNET_INJECT_CL_ERROR"); e && std::string(e).rfind("clGetDeviceIDs:", 0) == 0)
    inject = lower(std::string(e).substr(15));
  Discovered d;
  for (auto& p : platforms) {
    const std::string platform = trim(p.getInfo<CL_PLATFORM_NAME>());
    std::vector<cl::Device> devices;
    err = p.getDevices(CL_DEVICE_TYPE_ALL, &devices);
    std::string injected;
    if (!inject.empty() && lower(platform).find(inject) != std::string::npos)
      err = CL_OUT_OF_RESOURCES, injected = kInjectedNote;
    if (err == CL_DEVICE_NOT_FOUND) continue;
    if (err != CL_SUCCESS) {  // a broken platform hides only its own devices
      d.notes.push_back("platform '" + platform + "' skipped: clGetDeviceIDs failed: " + error_name(err) + " (" +
                        std::to_string(err) + ")" + injected);
      continue;
    }
    for (auto& dev : devices) {
      Found f;
      f.device = dev;
      DeviceInfo& i = f.info;
      i.index = static_cast<int>(d.found.size());
      i.platform = platform;
      i.name = trim(dev.getInfo<CL_DEVICE_NAME>());
      i.vendor = trim(dev.getInfo<CL_DEVICE_VENDOR>());
      i.version = trim(dev.getInfo<CL_DEVICE_VERSION>());
      i.driver_version = trim(dev.getInfo<CL_DRIVER_VERSION>());
      cl_device_type t = dev.getInfo<CL_DEVICE_TYPE>();
      i.type = type_name(t);
      i.is_cpu = (t & CL_DEVICE_TYPE_CPU) != 0;
      i.global_mem_bytes = dev.getInfo<CL_DEVICE_GLOBAL_MEM_SIZE>();
      i.max_alloc_bytes = dev.getInfo<CL_DEVICE_MAX_MEM_ALLOC_SIZE>();
      i.base_addr_align_bytes = dev.getInfo<CL_DEVICE_MEM_BASE_ADDR_ALIGN>() / 8;
      i.global_mem_cache_bytes = dev.getInfo<CL_DEVICE_GLOBAL_MEM_CACHE_SIZE>();
      i.max_work_group_size = dev.getInfo<CL_DEVICE_MAX_WORK_GROUP_SIZE>();
      i.local_mem_bytes = dev.getInfo<CL_DEVICE_LOCAL_MEM_SIZE>();
      i.native_float_width = dev.getInfo<CL_DEVICE_NATIVE_VECTOR_WIDTH_FLOAT>();
      i.compute_units = dev.getInfo<CL_DEVICE_MAX_COMPUTE_UNITS>();
      apply_class_override(i);
      apply_memory_override(i);
      d.found.push_back(std::move(f));
    }
  }
  // The default device, as OpenCV's T-API picks: the first GPU, else the first CPU, else the first device.
  auto pick = [&](auto pred) {
    for (auto& f : d.found)
      if (pred(f.info)) return &f;
    return static_cast<Found*>(nullptr);
  };
  Found* def = pick([](const DeviceInfo& i) { return i.type == "GPU"; });
  if (!def) def = pick([](const DeviceInfo& i) { return i.type == "CPU"; });
  if (!def && !d.found.empty()) def = &d.found.front();
  if (def) def->info.is_default = true;
  return d;
}

Found select_device(const std::string& selector) {
  Discovered d = all_devices();
  std::vector<Found>& found = d.found;
  if (found.empty()) {
    std::string why = d.notes.empty() ? "is an ICD such as pocl-opencl-icd installed?" : d.notes.front();
    throw Error(ErrorCode::Device, "no OpenCL device found (" + why + ")");
  }
  if (selector.empty()) {
    for (auto& f : found)
      if (f.info.is_default) return f;
    return found.front();
  }
  bool numeric = std::all_of(selector.begin(), selector.end(), [](unsigned char c) { return std::isdigit(c); });
  if (numeric) {
    std::size_t idx = selector.size() > 6 ? found.size() : std::stoul(selector);
    if (idx < found.size()) return found[idx];
    throw Error(ErrorCode::Device, "unknown --device '" + selector + "': there are " + std::to_string(found.size()) +
                                       " device(s), see 'psmnet-cl devices'");
  }
  std::string want = lower(selector);
  for (auto& f : found)
    if (lower(f.info.platform + " " + f.info.name).find(want) != std::string::npos) return f;
  throw Error(ErrorCode::Device, "unknown --device '" + selector + "': no device name contains it, see 'psmnet-cl devices'");
}

// Programs are built from embedded text, so the compiler has no folder to search: `#include "x.cl"`
// lines are replaced here by kernels/x.cl (nested up to a few levels).
std::string expand_includes(const std::string& source, int depth = 0) {
  std::istringstream in(source);
  std::string line, out;
  while (std::getline(in, line)) {
    const std::string prefix = "#include \"";
    if (line.compare(0, prefix.size(), prefix) == 0 && line.size() > prefix.size() + 4 &&
        line.compare(line.size() - 4, 4, ".cl\"") == 0) {
      if (depth >= 4) throw Error(ErrorCode::OpenCL, "kernel includes nest too deep at '" + line + "'");
      std::string name = line.substr(prefix.size(), line.size() - prefix.size() - 4);
      out += expand_includes(kernel_source(name), depth + 1);
    } else {
      out += line;
    }
    out += '\n';
  }
  return out;
}

}  // namespace

DeviceDiscovery discover_devices() {
  Discovered d = all_devices();
  DeviceDiscovery out;
  for (auto& f : d.found) out.devices.push_back(f.info);
  out.notes = std::move(d.notes);
  return out;
}

std::vector<DeviceInfo> list_devices() { return discover_devices().devices; }

DeviceInfo find_device(const std::string& selector) { return select_device(selector).info; }

Runtime::Runtime(const std::string& selector, bool profiling) : profiling_(profiling) {
  if (const char* inject = std::getenv("PSMNET_INJECT_CL_ERROR")) {
    inject_ = inject;
    // "label@N": the N-th and later launches of that op fail (tune's first candidate runs, the rest fail).
    if (const auto at = inject_.rfind('@'); at != std::string::npos && at + 1 < inject_.size() &&
                                            inject_.find_first_not_of("0123456789", at + 1) == std::string::npos) {
      inject_from_ = std::stoi(inject_.substr(at + 1, 6));
      inject_.resize(at);
    }
  }
  trace_ = std::getenv("PSMNET_TRACE_BUILDS") != nullptr;
  if (const char* log = std::getenv("PSMNET_PROGRAM_LOG")) program_log_ = log;
  Found f = select_device(selector);
  info_ = f.info;
  device_ = f.device;
  cl_int err = CL_SUCCESS;
  context_ = cl::Context(device_, nullptr, nullptr, nullptr, &err);
  check(err, "clCreateContext");
  queue_ = cl::CommandQueue(context_, device_, profiling ? CL_QUEUE_PROFILING_ENABLE : 0, &err);
  check(err, "clCreateCommandQueue");
  if (ProgramCache::wanted_for(info_)) program_cache_ = ProgramCache(ProgramCache::default_dir());
}

Runtime::~Runtime() {
  // What is queued finishes before the queue and context go: an error that unwinds past queued launches
  // (or a process that exits right after) must not leave the driver's threads running them meanwhile.
  if (queue_()) (void)queue_.finish();
}

cl::Kernel Runtime::kernel(const std::string& program, const std::string& kernel_name, const std::string& options) {
  auto key = std::make_pair(program, options);
  auto it = programs_.find(key);
  if (it == programs_.end()) {
    const std::string share_key = program + ".cl " + options;
    if (share_.claim) share_.claim(CompileStep::Build, share_key);  // may wait for the other process's build
    auto t0 = std::chrono::steady_clock::now();
    const std::string opts = "-cl-std=CL1.2 " + options;
    cl::Program prog = build_program(context_, device_, info_, program, expand_includes(kernel_source(program)), opts,
                                     program_cache_, nullptr);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (share_.done) share_.done(CompileStep::Build, share_key);
    program_keys_[prog()] = share_key;
    build_seconds_ += seconds;
    if (cold_build_hook_ && seconds >= kColdBuildSeconds) {
      auto hook = std::move(cold_build_hook_);
      cold_build_hook_ = nullptr;
      try {
        hook();
      } catch (...) {
      }
    }
    if (trace_)
      std::fprintf(stderr, "[trace] build %s.cl '%s': %.3f s\n", program.c_str(), options.c_str(),
                   std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    if (std::getenv("PSMNET_BUILD_LOG")) {  // kernel development: show warnings of successful builds
      std::string log = prog.getBuildInfo<CL_PROGRAM_BUILD_LOG>(device_);
      if (log.find_first_not_of(" \n\r\t") != std::string::npos)
        std::fprintf(stderr, "build log of %s.cl '%s':\n%s\n", program.c_str(), opts.c_str(), log.c_str());
    }
    it = programs_.emplace(key, prog).first;
  }
  cl_int err = CL_SUCCESS;
  cl::Kernel k(it->second, kernel_name.c_str(), &err);
  check(err, "clCreateKernel(" + kernel_name + ")");
  if (!program_log_.empty()) {  // tests/stock_clang: every variant and kernel, to compile again with stock clang
    std::ofstream log(program_log_, std::ios::app);
    log << program << '\t' << options << '\t' << kernel_name << '\n';
  }
  return k;
}

cl::Buffer Runtime::alloc(std::size_t bytes, cl_mem_flags flags) const {
  if (bytes == 0) bytes = 4;  // OpenCL forbids empty buffers
  if (bytes > info_.max_alloc_bytes)
    throw Error(ErrorCode::Device, "a buffer of " + std::to_string(bytes) + " bytes exceeds the device's " +
                                       "CL_DEVICE_MAX_MEM_ALLOC_SIZE of " + std::to_string(info_.max_alloc_bytes) + " bytes");
  cl_int err = CL_SUCCESS;
  cl::Buffer buf(context_, flags, bytes, nullptr, &err);
  check(err, "clCreateBuffer(" + std::to_string(bytes) + " bytes)");
  return buf;
}

cl::Buffer Runtime::upload(const void* data, std::size_t bytes, cl_mem_flags flags) const {
  cl::Buffer buf = alloc(bytes, flags);
  if (bytes > 0) write(buf, 0, bytes, data);
  return buf;
}

void Runtime::write(const cl::Buffer& buf, std::size_t offset_bytes, std::size_t bytes, const void* src) const {
  check(queue_.enqueueWriteBuffer(buf, CL_TRUE, offset_bytes, bytes, src), "clEnqueueWriteBuffer");
}

void Runtime::read(const cl::Buffer& buf, std::size_t offset_bytes, std::size_t bytes, void* dst) const {
  if (!inject_.empty() && inject_ == "clEnqueueReadBuffer")
    check(CL_OUT_OF_RESOURCES, std::string("clEnqueueReadBuffer") + kInjectedNote);
  check(queue_.enqueueReadBuffer(buf, CL_TRUE, offset_bytes, bytes, dst), "clEnqueueReadBuffer");
}

void Runtime::enqueue(const cl::Kernel& kernel, const cl::NDRange& global, const cl::NDRange& local,
                      const std::string& label) {
  std::chrono::steady_clock::time_point t0;
  std::string first_use;
  if (trace_) {
    std::string name = kernel.getInfo<CL_KERNEL_FUNCTION_NAME>();
    first_use = name.c_str() + std::string(" ") + std::to_string(std::uintptr_t(kernel.getInfo<CL_KERNEL_PROGRAM>()()));
    for (std::size_t i = 0; i < local.dimensions(); ++i) first_use += " " + std::to_string(local[i]);
    if (!traced_.insert(first_use).second) first_use.clear();
    if (!first_use.empty()) (void)queue_.finish(), t0 = std::chrono::steady_clock::now();
  }
  if (local.dimensions() > 0) {
    // The kernel's own limit (registers, private memory) can be below the device's: a GPU refuses such a
    // launch with CL_INVALID_WORK_GROUP_SIZE; name the tile's group and the limit instead.
    std::size_t items = 1, limit = 0;
    for (std::size_t i = 0; i < local.dimensions(); ++i) items *= local[i];
    if (kernel.getWorkGroupInfo(device_, CL_KERNEL_WORK_GROUP_SIZE, &limit) == CL_SUCCESS && limit > 0 && items > limit)
      throw Error(ErrorCode::Device, "clEnqueueNDRangeKernel(" + label + "): a work-group of " + std::to_string(items) +
                                         " work-items exceeds this kernel's CL_KERNEL_WORK_GROUP_SIZE of " +
                                         std::to_string(limit) + " on this device (choose a smaller tile)");
  }
  if (!info_.is_cpu) {
    // A GPU keeps private arrays it cannot hold in registers in off-chip memory, per work-item: a tile
    // above the budget runs, but slowly (tests/stock_clang checks every GPU-class variant's nvptx build).
    cl_ulong bytes = 0;
    if (kernel.getWorkGroupInfo(device_, CL_KERNEL_PRIVATE_MEM_SIZE, &bytes) == CL_SUCCESS && bytes > kGpuPrivateBytes)
      throw Error(ErrorCode::Device, "clEnqueueNDRangeKernel(" + label + "): this kernel uses " + std::to_string(bytes) +
                                         " bytes of private memory per work-item, above the GPU class's budget of " +
                                         std::to_string(kGpuPrivateBytes) + " (choose a smaller tile)");
  }
  if (launches_) {
    Launch l{kernel.getInfo<CL_KERNEL_FUNCTION_NAME>().c_str(), label, {}, {}};
    for (std::size_t i = 0; i < global.dimensions(); ++i) l.global.push_back(global[i]);
    for (std::size_t i = 0; i < local.dimensions(); ++i) l.local.push_back(local[i]);
    launches_->push_back(std::move(l));
    if (!execute_) return;
  }
  std::string share_key;  // the first launch of this kernel at this work-group size, claimed
  if (share_.claim) {
    std::string key = program_keys_[kernel.getInfo<CL_KERNEL_PROGRAM>()()] + " " +
                      kernel.getInfo<CL_KERNEL_FUNCTION_NAME>().c_str();
    for (std::size_t i = 0; i < local.dimensions(); ++i) key += " " + std::to_string(local[i]);
    auto [it, first] = launched_.emplace(key, true);
    if (first) {
      // What is queued runs (and compiles) first, so the claim is made when this one's compile starts. An
      // error here comes back at the caller's own finish, which names the inference.
      (void)queue_.finish();
      it->second = share_.claim(CompileStep::Launch, key);
      if (it->second) share_key = std::move(key);
    }
    if (!it->second) return;  // the other process compiles it: this one never launches it
  }
  // An injected failure queues nothing, as a real one: a launch left running while the error unwinds would
  // still be compiling (PoCL's worker thread, in LLVM) when the process exits, and crash there.
  if (!inject_.empty() && inject_ == label && ++inject_count_ >= inject_from_)
    check(CL_OUT_OF_RESOURCES, "clEnqueueNDRangeKernel(" + label + ")" + kInjectedNote);
  cl::Event ev;
  cl_int err = queue_.enqueueNDRangeKernel(kernel, cl::NullRange, global, local, nullptr, profiling_ ? &ev : nullptr);
  if (err != CL_SUCCESS) check(err, "clEnqueueNDRangeKernel(" + label + ")");
  if (profiling_) profile_.push_back({label, kernel.getInfo<CL_KERNEL_FUNCTION_NAME>().c_str(), ev});
  if (!share_key.empty()) {
    (void)queue_.finish();
    if (share_.done) share_.done(CompileStep::Launch, share_key);
  }
  if (!first_use.empty()) {
    (void)queue_.finish();
    std::fprintf(stderr, "[trace] first enqueue %s (%s): %.3f s\n", first_use.c_str(), label.c_str(),
                 std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
}

void Runtime::enqueue_fixed(const cl::Kernel& kernel, const cl::NDRange& global, const std::string& label) {
  const bool cpu = info_.is_cpu;
  if (global.dimensions() == 2) {
    const std::size_t lx = cpu ? 8 : 16, ly = cpu ? 4 : 16;
    enqueue(kernel, cl::NDRange(round_up(global[0], lx), round_up(global[1], ly)), cl::NDRange(lx, ly), label);
  } else if (global.dimensions() == 3) {
    const std::size_t l = cpu ? 4 : 8;
    enqueue(kernel, cl::NDRange(round_up(global[0], l), round_up(global[1], l), global[2]), cl::NDRange(l, l, 1), label);
  } else {
    const std::size_t l = cpu ? 16 : 64;
    enqueue(kernel, cl::NDRange(round_up(global[0], l)), cl::NDRange(l), label);
  }
}

void Runtime::finish() const {
  if (!inject_.empty() && inject_ == "clFinish") check(CL_OUT_OF_RESOURCES, std::string("clFinish") + kInjectedNote);
  check(queue_.finish(), "clFinish");
}

double ProfiledKernel::seconds() const {
  cl_ulong start = 0, end = 0;
  check(event.getProfilingInfo(CL_PROFILING_COMMAND_START, &start), "clGetEventProfilingInfo(" + label + ")");
  check(event.getProfilingInfo(CL_PROFILING_COMMAND_END, &end), "clGetEventProfilingInfo(" + label + ")");
  return double(end - start) * 1e-9;
}

std::vector<ProfiledKernel> Runtime::take_profile() {
  std::vector<ProfiledKernel> out;
  out.swap(profile_);
  return out;
}

}  // namespace psmnet::ocl
