// Prints the mean of a float32 .npy (the install test's expected value).
#include <cstdio>

#include "io/array_io.hpp"

int main(int argc, char** argv) {
  if (argc != 2) return 2;
  psmnet::io::FloatArray a = psmnet::io::read_npy(argv[1]);
  double sum = 0;
  for (float v : a.data) sum += v;
  std::printf("%.6f\n", a.data.empty() ? 0.0 : sum / double(a.data.size()));
  return 0;
}
