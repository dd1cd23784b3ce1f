// Catch2's main, plus releasing the shared OpenCL runtime before main returns (see test::runtime_slot).
#define CATCH_CONFIG_RUNNER
#include <catch2/catch.hpp>

#include "test_util.hpp"

int main(int argc, char* argv[]) {
  const int failed = Catch::Session().run(argc, argv);
  psmnet::test::runtime_slot().reset();
  return failed;
}
