#include <catch2/catch.hpp>

#include "psmnet/error.hpp"
#include "test_util.hpp"

using namespace psmnet;

TEST_CASE("runtime selects the PoCL CPU device by default", "[runtime]") {
  auto& rt = test::runtime();
  CHECK(rt.info().is_cpu);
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
