// The tile schema's generic parts: "0 means the op picks" (with_defaults) and tune's candidates (every
// combination of the fields' tries the op's constraint keeps, the default first, each once); then the
// candidates each conv op declares, against the lists written out here by hand.
#include <algorithm>
#include <catch2/catch.hpp>
#include <set>
#include <tuple>

#include "ops/conv2d.hpp"
#include "ops/conv2d_winograd.hpp"
#include "ops/conv3d.hpp"
#include "ops/deconv3d.hpp"
#include "ops/disparity_regression.hpp"
#include "ops/tile_schema.hpp"

using namespace psmnet;

namespace {

struct ToyTiles {
  int flag = 0, a = 0, b = 0, given = 7;
};

const ops::TileSchema<ToyTiles>& toy_schema() {
  static const ops::TileSchema<ToyTiles> s{
      {"flag", "FLAG", &ToyTiles::flag, {0, 1}},
      {"a", "A", &ToyTiles::a, {1, 2, 3, 4}, {1, 2, 3}, {4}},
      {"b", nullptr, &ToyTiles::b, {1, 2, 5}, {1, 5}},
      {"given", "G", &ToyTiles::given, {1, 7}},
  };
  return s;
}

ocl::DeviceInfo device(bool is_cpu) {
  ocl::DeviceInfo d;
  d.is_cpu = is_cpu;
  d.max_work_group_size = is_cpu ? 4096 : 1024;
  return d;
}

}  // namespace

TEST_CASE("tile schema: fields left 0 take the default, flags and set fields are kept", "[misc][tiles]") {
  const ToyTiles def{1, 3, 5, 1};
  const ToyTiles t = ops::with_defaults(toy_schema(), ToyTiles{0, 0, 2, 0}, def);
  CHECK(t.flag == 0);  // 0 is a flag's value, not "unset"
  CHECK(t.a == 3);
  CHECK(t.b == 2);
  CHECK(t.given == 0);  // a field the struct starts at 7 is always given: 0 stays, for the check to refuse
  CHECK(!ops::tile_problem(toy_schema(), t).empty());
}

TEST_CASE("tile schema: candidates are the default, then each fitting combination of the tries once",
          "[misc][tiles]") {
  const ToyTiles def{0, 2, 1, 7};
  auto as_tuples = [](const std::vector<ToyTiles>& v) {
    std::vector<std::tuple<int, int, int>> r;
    for (const ToyTiles& t : v) r.emplace_back(t.flag, t.a, t.b);
    return r;
  };
  // CPU tries: a {1, 2, 3} x b {1, 5}, a outer; {0, 2, 1} is the default, so it comes once, first.
  const auto all = ops::schema_candidates(toy_schema(), def, true, [](const ToyTiles&) { return true; });
  CHECK(as_tuples(all) == std::vector<std::tuple<int, int, int>>{
                              {0, 2, 1}, {0, 1, 1}, {0, 1, 5}, {0, 2, 5}, {0, 3, 1}, {0, 3, 5}});
  // The constraint drops combinations, never the default.
  const auto odd = ops::schema_candidates(toy_schema(), def, true, [](const ToyTiles& t) { return t.a % 2 == 1; });
  CHECK(as_tuples(odd) == std::vector<std::tuple<int, int, int>>{{0, 2, 1}, {0, 1, 1}, {0, 1, 5}, {0, 3, 1}, {0, 3, 5}});
  // A GPU takes a field's gpu_tries where it has them.
  const auto gpu = ops::schema_candidates(toy_schema(), def, false, [](const ToyTiles&) { return true; });
  CHECK(as_tuples(gpu) == std::vector<std::tuple<int, int, int>>{{0, 2, 1}, {0, 4, 1}, {0, 4, 5}});
}

TEST_CASE("tile schema: each conv op's candidates are the lists its sweeps chose", "[misc][tiles]") {
  const ocl::DeviceInfo cpu = device(true), gpu = device(false);
  SECTION("conv2d: co 8, 16, 32 up to the layer's channels x px 4..16 (GPU 1..8)") {
    ops::Conv2dSpec s;
    s.cin = 32, s.cout = 32, s.kernel = 3;
    std::set<std::pair<int, int>> got, want;
    for (const auto& t : ops::Conv2d::candidates(cpu, s)) got.insert({t.co, t.px});
    for (int co : {8, 16, 32})
      for (int px : {4, 8, 12, 16}) want.insert({co, px});
    CHECK(got == want);
    CHECK(ops::Conv2d::candidates(cpu, s).size() == want.size());  // the default (32, 8) only once
    s.cout = 8;
    got.clear();
    for (const auto& t : ops::Conv2d::candidates(gpu, s)) got.insert({t.co, t.px});
    CHECK(got == std::set<std::pair<int, int>>{{8, 4}, {8, 1}, {8, 2}, {8, 8}});
  }
  SECTION("conv3d: channel vectors {vectors, w} of 8..16 blocks; the 32->1 heads along W") {
    const ops::Conv3dSpec s{32, 32, 1, true};
    std::set<std::pair<int, int>> got;
    for (const auto& t : ops::Conv3d::candidates(cpu, s, ops::Conv3d::default_tiles(cpu, s))) {
      CHECK((t.along_w == 0 && t.co == 16 && t.rows == 4 && t.planes == 1 && t.wg_x == 4 && t.wg_y == 4));
      got.insert({t.vectors, t.w});
    }
    CHECK(got == std::set<std::pair<int, int>>{{1, 8}, {1, 16}, {2, 4}, {2, 6}, {2, 8}, {4, 2}, {4, 3}, {4, 4}});
    // AVX2 (8 floats a register): a co-16 block is two registers; co 8 (one) is tried as well.
    ocl::DeviceInfo avx2 = cpu;
    avx2.native_float_width = 8;
    std::set<std::tuple<int, int, int>> narrow;
    for (const auto& t : ops::Conv3d::candidates(avx2, s, ops::Conv3d::default_tiles(avx2, s)))
      narrow.insert({t.co, t.vectors, t.w});
    CHECK(narrow == std::set<std::tuple<int, int, int>>{
                        {16, 1, 4}, {16, 1, 6}, {16, 1, 8}, {16, 2, 2}, {16, 2, 3}, {16, 2, 4}, {16, 4, 2},
                        {8, 1, 8},  {8, 1, 16}, {8, 2, 4},  {8, 2, 6},  {8, 2, 8},  {8, 4, 2},  {8, 4, 3}, {8, 4, 4}});
    // Its defaults hold 12 registers at stride 1 (4 float8 x 3 voxels), 8 at stride 2 (2 float8 x 4), and
    // take the input channels 4 at a time; tune tries 4 and all of a PSMNet layer's 64 at once.
    const ops::Conv3dTiles s1 = ops::Conv3d::default_tiles(avx2, s);
    CHECK((s1.co == 8 && s1.vectors == 4 && s1.w == 3 && s1.chunk == 4));
    const ops::Conv3dTiles s2 = ops::Conv3d::default_tiles(avx2, ops::Conv3dSpec{32, 64, 2, true});
    CHECK((s2.co == 8 && s2.vectors == 2 && s2.w == 4 && s2.chunk == 4));
    std::set<int> chunks;
    for (const auto& t : ops::Conv3d::candidates(avx2, s, s1)) chunks.insert(t.chunk);
    CHECK(chunks == std::set<int>{4, 64});
    // Elsewhere (not measured with chunks) the default is one step, as before chunks; a GPU keeps it.
    CHECK(ops::Conv3d::default_tiles(cpu, s).chunk == 64);
    ocl::DeviceInfo gpu = cpu;
    gpu.is_cpu = false;
    for (const auto& t : ops::Conv3d::candidates(gpu, s, ops::Conv3d::default_tiles(gpu, s))) CHECK(t.chunk == 64);
    const ops::Conv3dSpec head{32, 1, 1, false};
    std::set<std::tuple<int, int, int>> heads, want;
    for (const auto& t : ops::Conv3d::candidates(cpu, head, ops::Conv3d::default_tiles(cpu, head))) {
      CHECK((t.along_w == 1 && t.co == 1 && t.w == 8 && t.chunk == 64));
      heads.insert({t.vectors, t.rows, t.planes});
    }
    for (int v : {1, 2})
      for (int r : {2, 4, 8})
        for (int p : {1, 4, 8, 16}) want.insert({v, r, p});
    CHECK(heads == want);
    // The cost-volume entry point has no along-W kernel: the channel-vector tiles only.
    for (const auto& t : ops::Conv3d::candidates(cpu, head, ops::Conv3d::channel_vector_tiles(cpu, head)))
      CHECK(t.along_w == 0);
  }
  SECTION("deconv3d: {vectors, x} of 8..20 accumulator registers") {
    const ops::Deconv3dSpec s{64, 32, true};
    std::set<std::pair<int, int>> got;
    for (const auto& t : ops::Deconv3d::candidates(cpu, s)) {
      CHECK(t.co == 16);
      got.insert({t.vectors, t.x});
    }
    CHECK(got == std::set<std::pair<int, int>>{{1, 4}, {1, 5}, {1, 6}, {1, 8}, {2, 2}, {2, 3}, {2, 4}, {2, 5}});
    // AVX2: the default is one register of 8 channels x 4 positions (8 registers); co 16 (two registers a
    // vector) and 8 are tried.
    ocl::DeviceInfo avx2 = cpu;
    avx2.native_float_width = 8;
    const ops::Deconv3dTiles def = ops::Deconv3d::default_tiles(avx2, s);
    CHECK((def.co == 8 && def.vectors == 1 && def.x == 4));
    std::set<std::tuple<int, int, int>> narrow;
    for (const auto& t : ops::Deconv3d::candidates(avx2, s)) narrow.insert({t.co, t.vectors, t.x});
    CHECK(narrow == std::set<std::tuple<int, int, int>>{{16, 1, 2}, {16, 1, 3}, {16, 1, 4}, {16, 1, 5}, {16, 2, 2},
                                                        {8, 1, 4},  {8, 1, 5},  {8, 1, 6},  {8, 1, 8},  {8, 2, 2},
                                                        {8, 2, 3},  {8, 2, 4},  {8, 2, 5}});
  }
  SECTION("Winograd GEMM: co 4, 8, 16 dividing cout x nt 1..4") {
    std::set<std::pair<int, int>> got;
    for (const auto& t : ops::Conv2dWinograd::gemm_candidates(cpu, 40, ops::Conv2dWinograd::default_tiles()))
      got.insert({t.co, t.nt});
    CHECK(got == std::set<std::pair<int, int>>{{8, 3}, {4, 1}, {4, 2}, {4, 3}, {4, 4}, {8, 1}, {8, 2}, {8, 4}});
  }
  SECTION("regression: every vector width in one-row groups of 4..64") {
    std::set<std::pair<int, int>> got;
    for (const auto& t : ops::DisparityRegression::candidates(cpu)) {
      CHECK(t.wg_y == 1);
      got.insert({t.vec, t.wg_x});
    }
    CHECK(got.size() == 20);
    CHECK(got.count({16, 8}) == 1);
    CHECK(got.count({1, 64}) == 1);
  }
}

TEST_CASE("tile schema: the Winograd input transform is as wide as the device's registers unless a tile says",
          "[misc][tiles]") {
  ocl::DeviceInfo avx2 = device(true), avx512 = device(true), unknown = device(true), gpu = device(false);
  avx2.native_float_width = 8;
  avx512.native_float_width = 16;
  gpu.native_float_width = 8;  // a GPU's preferred width says nothing about registers: 16
  ops::WinogradTiles t;
  CHECK(ops::Conv2dWinograd::input_lanes(avx2, t) == 8);
  CHECK(ops::Conv2dWinograd::input_lanes(avx512, t) == 16);
  CHECK(ops::Conv2dWinograd::input_lanes(unknown, t) == 16);
  CHECK(ops::Conv2dWinograd::input_lanes(gpu, t) == 16);
  t.in_lanes = 16;
  CHECK(ops::Conv2dWinograd::input_lanes(avx2, t) == 16);
  t.in_lanes = 8;
  CHECK(ops::Conv2dWinograd::input_lanes(avx512, t) == 8);
  // A width the kernel has no form for is refused by the schema (a tile cache's line names the field).
  t = ops::Conv2dWinograd::default_tiles();
  t.in_lanes = 4;
  CHECK(ops::tile_problem(ops::Conv2dWinograd::schema(), t).find("'in_lanes' is 4") != std::string::npos);
  // tune does not try it: one build per width, and the device's measured faster (conv2d_winograd.cpp).
  for (const auto& c : ops::Conv2dWinograd::gemm_candidates(avx2, 32, ops::Conv2dWinograd::default_tiles()))
    CHECK(c.in_lanes == 0);
}
