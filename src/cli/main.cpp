// psmnet-cl command line (placeholder: grows with the engine).
#include <iostream>

#include "cl/runtime.hpp"
#include "psmnet/error.hpp"

int main() {
  try {
    for (auto& d : psmnet::ocl::list_devices()) std::cout << d.index << ": " << d.platform << " / " << d.name << "\n";
  } catch (const psmnet::Error& e) {
    std::cerr << "psmnet-cl: " << e.what() << "\n";
    return 1;
  }
}
