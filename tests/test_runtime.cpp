#include <catch2/catch.hpp>

#include <vector>

#include "cl/runtime.hpp"
#include "psmnet/error.hpp"
#include "test_util.hpp"

using namespace psmnet;

TEST_CASE("runtime selects the first CPU device of the device list by default", "[runtime]") {
  // The documented rule ("" = the first CPU device, else the first device), worked out from the list here.
  const std::vector<ocl::DeviceInfo> devices = ocl::list_devices();
  REQUIRE(!devices.empty());
  const ocl::DeviceInfo* want = &devices[0];
  for (const auto& d : devices)
    if (d.is_cpu) {
      want = &d;
      break;
    }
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
