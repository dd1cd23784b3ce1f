// Oclgrind 21.10 (Debian 12's) gets OpenCL's integer min/max/clamp with a scalar argument
// (gentype min(gentype, sgentype)) wrong: it does not splat the scalar, so min((int4)(4,5,6,7), 5) gave
// (4, 5, -1.7e9, 7). The kernels are valid either way, but so that every kernel can run under the checker
// they splat explicitly: min(v, (int4)(n)) (kernels/regression.cl). This is the reduced case: the explicit
// form must be right on every device, the scalar form everywhere but on Oclgrind, where the test insists
// it is still wrong, so the day the simulator is fixed this test says the workaround can go.
#include <catch2/catch.hpp>
#include <string>
#include <vector>

#include "test_util.hpp"

using namespace psmnet;

namespace {
const char* kSplatSource = R"CL(
__kernel void splat(__global int4* out, int n) {
  const int4 v = (int4)(4, 5, 6, 7);
  out[0] = min(v, n);
  out[1] = min(v, (int4)(n));
  out[2] = max(v, n);
  out[3] = max(v, (int4)(n));
  out[4] = clamp(v, n - 1, n);
  out[5] = clamp(v, (int4)(n - 1), (int4)(n));
}
)CL";
}  // namespace

TEST_CASE("integer min, max and clamp with a scalar argument splat it, Oclgrind 21.10 does not",
          "[kernel][oclgrind][runtime]") {
  auto& rt = test::runtime();
  cl_int err = CL_SUCCESS;
  cl::Program prog(rt.context(), std::string(kSplatSource), false, &err);
  ocl::check(err, "clCreateProgramWithSource(splat)");
  ocl::check(prog.build(std::vector<cl::Device>{rt.context().getInfo<CL_CONTEXT_DEVICES>().at(0)}, "-cl-std=CL1.2"),
             "clBuildProgram(splat)");
  cl::Kernel k(prog, "splat", &err);
  ocl::check(err, "clCreateKernel(splat)");
  cl::Buffer out = rt.alloc(6 * 4 * sizeof(cl_int));
  ocl::set_args(k, "splat", out, cl_int(5));
  rt.enqueue(k, cl::NDRange(1), cl::NDRange(1), "splat");
  std::vector<cl_int> got(6 * 4);
  rt.read(out, 0, got.size() * sizeof(cl_int), got.data());
  auto lanes = [&](int i) { return std::vector<cl_int>(got.begin() + 4 * i, got.begin() + 4 * i + 4); };
  const std::vector<cl_int> want_min{4, 5, 5, 5}, want_max{5, 5, 6, 7}, want_clamp{4, 5, 5, 5};
  CHECK(lanes(1) == want_min);
  CHECK(lanes(3) == want_max);
  CHECK(lanes(5) == want_clamp);
  if (rt.info().platform.find("Oclgrind") == std::string::npos) {
    CHECK(lanes(0) == want_min);
    CHECK(lanes(2) == want_max);
    CHECK(lanes(4) == want_clamp);
  } else {
    CHECK(lanes(0) != want_min);
  }
}
