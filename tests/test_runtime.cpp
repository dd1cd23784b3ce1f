#include <catch2/catch.hpp>

#include <filesystem>
#include <fstream>
#include <vector>

#include "cl/runtime.hpp"
#include "psmnet/error.hpp"
#include "cli_util.hpp"
#include "test_util.hpp"

using namespace psmnet;

TEST_CASE("runtime selects the first GPU, else the first CPU, of the device list by default", "[runtime]") {
  // The documented rule ("" = the first GPU, else the first CPU, else the first device), worked out from
  // the list here; exactly that device is marked is_default.
  const std::vector<ocl::DeviceInfo> devices = ocl::list_devices();
  REQUIRE(!devices.empty());
  const ocl::DeviceInfo* want = nullptr;
  for (const char* type : {"GPU", "CPU"})
    for (const auto& d : devices)
      if (!want && d.type == type) want = &d;
  if (!want) want = &devices[0];
  int defaults = 0;
  for (const auto& d : devices) defaults += d.is_default ? 1 : 0;
  CHECK(defaults == 1);
  CHECK(want->is_default);
  ocl::Runtime rt("");
  CHECK(rt.info().index == want->index);
  CHECK(rt.info().platform == want->platform);
  CHECK(rt.info().name == want->name);
  CHECK(rt.info().is_cpu == want->is_cpu);
  CHECK(rt.info().global_mem_bytes > 0);
  CHECK(rt.info().base_addr_align_bytes > 0);
}

TEST_CASE("runtime rejects an unknown device selector by name", "[runtime]") {
  CHECK_THROWS_WITH(ocl::Runtime("no-such-device-xyz"), Catch::Contains("unknown --device 'no-such-device-xyz'"));
  CHECK_THROWS_WITH(ocl::Runtime("999"), Catch::Contains("unknown --device '999'"));
}

TEST_CASE("a failed OpenCL call names the call", "[runtime]") {
  CHECK_THROWS_WITH(ocl::check(CL_OUT_OF_RESOURCES, "clEnqueueNDRangeKernel(conv)"),
                    Catch::Contains("clEnqueueNDRangeKernel(conv) failed: CL_OUT_OF_RESOURCES"));
  CHECK_THROWS_WITH(test::runtime().kernel("no_such_program", "k"), Catch::Contains("no_such_program"));
}

namespace {
// A vendors folder with PoCL and Oclgrind as two platforms (the ICD loader reads only it).
std::string two_platforms(const test::TempDir& t) {
  std::filesystem::create_directories(t.path / "vendors");
  std::filesystem::copy_file("/etc/OpenCL/vendors/pocl.icd", t.path / "vendors" / "pocl.icd");
  std::ofstream(t.path / "vendors" / "oclgrind.icd") << "/usr/lib/oclgrind/liboclgrind-rt-icd.so\n";
  return "OCL_ICD_VENDORS='" + (t / "vendors") + "' OPENCV_OPENCL_RUNTIME=disabled";
}
}  // namespace

TEST_CASE("a platform whose clGetDeviceIDs fails is skipped with one note, the others stay", "[runtime][cli]") {
  INFO("needs PoCL and Oclgrind installed (scripts/install-deps.sh)");
  REQUIRE(std::filesystem::exists("/usr/lib/oclgrind/liboclgrind-rt-icd.so"));
  REQUIRE(std::filesystem::exists("/etc/OpenCL/vendors/pocl.icd"));
  test::TempDir t;
  const std::string env = two_platforms(t);
  test::CliResult both = test::run_cli("devices", env);
  INFO(both.out << both.err);
  REQUIRE(both.code == 0);
  REQUIRE(test::count_lines(both.out) == 2);
  CHECK(both.err.empty());
  // Oclgrind's listing fails: PoCL stays, one note names the platform and the error.
  test::CliResult r = test::run_cli("devices", env + " PSMNET_INJECT_CL_ERROR=clGetDeviceIDs:oclgrind");
  INFO(r.out << r.err);
  CHECK(r.code == 0);
  CHECK(test::count_lines(r.out) == 1);
  CHECK(r.out.find("Portable Computing Language") != std::string::npos);
  CHECK(r.out.find("(default)") != std::string::npos);
  CHECK(test::count_lines(r.err) == 1);
  CHECK(r.err.find("platform 'Oclgrind' skipped: clGetDeviceIDs failed: CL_OUT_OF_RESOURCES") != std::string::npos);
  // Inference on the remaining device works; with every platform failing, one line names the first note.
  test::CliResult none = test::run_cli("devices", "PSMNET_INJECT_CL_ERROR=clGetDeviceIDs:portable");
  CHECK(none.code != 0);
  CHECK(test::count_lines(none.err) == 1);
  CHECK(none.err.find("no OpenCL device found (platform 'Portable Computing Language' skipped") != std::string::npos);
}

TEST_CASE("PSMNET_DEVICE_CLASS forces the GPU class with a GPU's limits, and refuses other values", "[runtime]") {
  const ocl::DeviceInfo plain = ocl::find_device("");
  {
    test::ScopedEnv gpu("PSMNET_DEVICE_CLASS", "gpu");
    const ocl::DeviceInfo d = ocl::find_device("");
    CHECK_FALSE(d.is_cpu);
    CHECK(d.class_forced);
    CHECK(d.type == plain.type);  // the device's own type is still reported
    CHECK(d.max_work_group_size <= 256);
    CHECK(d.local_mem_bytes <= 48 * 1024);
    CHECK(d.max_alloc_bytes <= d.global_mem_bytes / 4);
  }
  {
    test::ScopedEnv bad("PSMNET_DEVICE_CLASS", "gpux");
    CHECK_THROWS_WITH(ocl::find_device(""), Catch::Contains("PSMNET_DEVICE_CLASS must be \"gpu\" or \"cpu\", got \"gpux\""));
  }
  test::CliResult r = test::run_cli("devices", "PSMNET_DEVICE_CLASS=gpu");
  CHECK(r.code == 0);
  CHECK(r.out.find("gpu class forced]") != std::string::npos);
}

TEST_CASE("a work-group above the kernel's CL_KERNEL_WORK_GROUP_SIZE is named before the launch", "[runtime]") {
  ocl::Runtime& rt = test::runtime();
  cl::Kernel k = rt.kernel("peak", "fma_peak", "-DNACC=2");
  std::size_t limit = 0;
  REQUIRE(k.getWorkGroupInfo(cl::Device(rt.context().getInfo<CL_CONTEXT_DEVICES>().at(0)), CL_KERNEL_WORK_GROUP_SIZE, &limit) ==
          CL_SUCCESS);
  cl::Buffer out = rt.alloc(2 * limit * sizeof(float));
  ocl::set_args(k, "fma_peak", out, cl_int(1), 0.5f, 0.5f);
  CHECK_THROWS_WITH(rt.enqueue(k, cl::NDRange(2 * limit), cl::NDRange(2 * limit), "probe"),
                    Catch::Contains("a work-group of " + std::to_string(2 * limit) +
                                    " work-items exceeds this kernel's CL_KERNEL_WORK_GROUP_SIZE of " + std::to_string(limit)));
}

TEST_CASE("tune skips a candidate the device fails to run and keeps the default", "[runtime][tiles]") {
  test::TempDir t;
  // Each candidate is launched 4 times (a warm-up, best of 3): from the 5th launch on every one fails.
  test::CliResult r = test::run_cli("tune --height 256 --width 256 --max-disparity 32 --only regression --cache '" +
                                        (t / "c.json") + "'",
                                    "PSMNET_INJECT_CL_ERROR=regression@5");
  INFO(r.out << r.err);
  CHECK(r.code == 0);
  CHECK(r.out.find("skipped (the device cannot run it): ") != std::string::npos);
  CHECK(r.out.find("CL_OUT_OF_RESOURCES") != std::string::npos);
  CHECK(r.out.find("1 layer classes tuned") != std::string::npos);
  // Without a default that runs there is nothing to keep: the error stops tune.
  test::CliResult all = test::run_cli("tune --height 256 --width 256 --max-disparity 32 --only regression --cache '" +
                                          (t / "d.json") + "'",
                                      "PSMNET_INJECT_CL_ERROR=regression");
  CHECK(all.code != 0);
  CHECK(test::count_lines(all.err) == 1);
}

TEST_CASE("a runtime destroyed with launches queued waits for them", "[runtime]") {
  // An error that unwinds past queued launches destroys the runtime with work in the driver's threads; the
  // process may exit right after (an injected launch failure left one compiling at exit: a crash in LLVM).
  std::vector<ocl::ProfiledKernel> queued;
  {
    ocl::Runtime rt("", /*profiling=*/true);
    cl::Kernel k = rt.kernel("peak", "fma_peak", "-DNACC=3");
    cl::Buffer out = rt.alloc(64 * sizeof(float));
    ocl::set_args(k, "fma_peak", out, cl_int(200000), 0.5f, 0.5f);  // ~10 ms each on one core
    for (int i = 0; i < 8; ++i) rt.enqueue(k, cl::NDRange(64), cl::NDRange(16), "probe");
    queued = rt.take_profile();
  }
  REQUIRE(queued.size() == 8);
  for (const auto& p : queued) CHECK(p.event.getInfo<CL_EVENT_COMMAND_EXECUTION_STATUS>() == CL_COMPLETE);
}

TEST_CASE("a compile share is asked before each program build and each first launch, and may skip a launch", "[runtime]") {
  // What psmnet-cl infer and its build helper coordinate through (psmnet::CompileShare): the keys name the
  // program, its options, the kernel and the work-group size; a launch the share refuses does not run.
  for (const bool allow : {false, true}) {
    INFO("launches allowed: " << allow);
    std::vector<std::string> claims, dones;
    ocl::Runtime rt("");
    CompileShare share;
    share.claim = [&](CompileStep step, const std::string& key) {
      claims.push_back((step == CompileStep::Build ? "build " : "launch ") + key);
      return allow || step == CompileStep::Build;
    };
    share.done = [&](CompileStep step, const std::string& key) {
      dones.push_back((step == CompileStep::Build ? "build " : "launch ") + key);
    };
    rt.share_compiles(share);
    cl::Kernel k = rt.kernel("peak", "fma_peak", "-DNACC=3");
    (void)rt.kernel("peak", "fma_peak", "-DNACC=3");  // built once: no second claim
    REQUIRE(claims == std::vector<std::string>{"build peak.cl -DNACC=3"});
    REQUIRE(dones == claims);
    const std::vector<float> sentinel(16, 7.0f);
    cl::Buffer out = rt.upload(sentinel, CL_MEM_READ_WRITE);
    ocl::set_args(k, "fma_peak", out, cl_int(1), 0.5f, 0.5f);
    rt.enqueue(k, cl::NDRange(8), cl::NDRange(8), "probe");
    rt.enqueue(k, cl::NDRange(8), cl::NDRange(8), "probe");  // the same work-group function: asked once
    rt.enqueue(k, cl::NDRange(16), cl::NDRange(4), "probe");  // another work-group size: asked again
    rt.finish();
    std::vector<float> got(16);
    rt.read(out, 0, got.size() * sizeof(float), got.data());
    CHECK(claims == std::vector<std::string>{"build peak.cl -DNACC=3", "launch peak.cl -DNACC=3 fma_peak 8",
                                             "launch peak.cl -DNACC=3 fma_peak 4"});
    if (!allow) {
      CHECK(dones.size() == 1);  // nothing skipped is reported done
      CHECK(got == sentinel);    // and nothing ran
    } else {
      CHECK(dones == claims);
      // work-item i: 3 chains from i * 1e-3 + k, one round of x * 0.5 + 0.5, summed over 16 lanes.
      for (int i = 0; i < 16; ++i) {
        const float base = float(i) * 1e-3f;
        float sum = 0.0f;
        for (int c = 0; c < 3; ++c) sum += (base + float(c)) * 0.5f + 0.5f;
        CHECK(got[std::size_t(i)] == Approx(16.0f * sum).epsilon(1e-5));
      }
    }
  }
}
