// The program binary cache (cl/program_cache.hpp): a stored binary is found again and runs, a change of
// build options misses, a corrupt entry is ignored and rebuilt. Run on the test device with a cache in a
// temporary folder (the Runtime itself never caches on PoCL, so these call build_program directly).
#include <catch2/catch.hpp>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "cl/program_cache.hpp"
#include "cli_util.hpp"
#include "test_util.hpp"

using namespace psmnet;

namespace {

const std::string kSource = "__kernel void add(__global float* x) { x[get_global_id(0)] += ADD; }\n";

// Builds kSource with -DADD=<add> through `cache`, runs it on {1, 2, 3} and returns the result.
std::vector<float> build_and_run(const ocl::ProgramCache& cache, float add, bool* from_cache) {
  auto& rt = test::runtime();
  const cl::Device device = rt.context().getInfo<CL_CONTEXT_DEVICES>().at(0);
  cl::Program prog = ocl::build_program(rt.context(), device, rt.info(), "add", kSource,
                                        "-cl-std=CL1.2 -DADD=" + std::to_string(add) + "f", cache, from_cache);
  cl_int err = CL_SUCCESS;
  cl::Kernel k(prog, "add", &err);
  ocl::check(err, "clCreateKernel(add)");
  std::vector<float> x{1.f, 2.f, 3.f};
  cl::Buffer buf = rt.upload(x, CL_MEM_READ_WRITE);
  ocl::set_args(k, "add", buf);
  rt.enqueue(k, cl::NDRange(3), cl::NullRange, "add");
  rt.read(buf, 0, x.size() * sizeof(float), x.data());
  return x;
}

std::size_t entries(const std::string& dir) {
  std::size_t n = 0;
  for (auto& e : std::filesystem::directory_iterator(dir)) n += e.path().extension() == ".bin" ? 1 : 0;
  return n;
}

}  // namespace

TEST_CASE("program cache: a stored binary is found again and computes the same", "[kernel][program_cache]") {
  test::TempDir t;
  ocl::ProgramCache cache(t / "programs");
  bool hit = true;
  CHECK(build_and_run(cache, 0.5f, &hit) == std::vector<float>{1.5f, 2.5f, 3.5f});
  CHECK_FALSE(hit);
  REQUIRE(entries(cache.dir()) == 1);
  CHECK(build_and_run(cache, 0.5f, &hit) == std::vector<float>{1.5f, 2.5f, 3.5f});
  CHECK(hit);
}

// Each test case builds its own -DADD values: ctest runs them in parallel processes, and two PoCL processes
// compiling the same source and options at once into one PoCL cache can hand one of them a half-written
// entry (PoCL 3.1 then aborts in pocl_binary_get_kernels_metadata when the binary is loaded back).
TEST_CASE("program cache: other build options miss and get their own entry", "[kernel][program_cache]") {
  test::TempDir t;
  ocl::ProgramCache cache(t / "programs");
  bool hit = true;
  build_and_run(cache, 0.25f, &hit);
  CHECK(build_and_run(cache, 2.0f, &hit) == std::vector<float>{3.f, 4.f, 5.f});
  CHECK_FALSE(hit);
  CHECK(entries(cache.dir()) == 2);
}

TEST_CASE("program cache: a corrupt or truncated entry is ignored and rebuilt", "[kernel][program_cache]") {
  test::TempDir t;
  ocl::ProgramCache cache(t / "programs");
  bool hit = true;
  build_and_run(cache, 1.0f, &hit);
  std::string path;
  for (auto& e : std::filesystem::directory_iterator(cache.dir())) path = e.path().string();
  REQUIRE(!path.empty());
  const auto size = std::filesystem::file_size(path);
  for (int damage : {0, 1, 2}) {
    CAPTURE(damage);
    if (damage == 0) {
      std::filesystem::resize_file(path, size / 2);  // truncated
    } else {
      std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
      f.seekp(damage == 1 ? std::streamoff(size - 20) : std::streamoff(0));  // in the binary / the magic
      f.write("garbage!", 8);
    }
    CHECK(build_and_run(cache, 1.0f, &hit) == std::vector<float>{2.f, 3.f, 4.f});
    CHECK_FALSE(hit);
    build_and_run(cache, 1.0f, &hit);
    CHECK(hit);  // the rebuild rewrote the entry whole
  }
}

TEST_CASE("program cache: disabled keeps nothing, never on PoCL or Oclgrind", "[program_cache]") {
  ocl::ProgramCache off("");
  CHECK_FALSE(off.load("k"));
  off.store("k", {1, 2, 3});
  ocl::DeviceInfo info;
  info.platform = "Portable Computing Language";
  CHECK_FALSE(ocl::ProgramCache::wanted_for(info));
  info.platform = "Oclgrind";
  CHECK_FALSE(ocl::ProgramCache::wanted_for(info));
  info.platform = "Intel(R) OpenCL";
  CHECK(ocl::ProgramCache::wanted_for(info));
  test::TempDir t;
  ocl::ProgramCache cache(t / "p");
  cache.store("key one", {1, 2, 3});
  CHECK(cache.load("key one") == std::vector<unsigned char>{1, 2, 3});
  CHECK_FALSE(cache.load("key two"));
}
