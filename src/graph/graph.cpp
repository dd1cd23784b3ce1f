#include "graph/graph.hpp"

namespace psmnet::graph {

const char* op_name(OpType t) {
  switch (t) {
#define PSMNET_OP_NAME(name, text, kind) \
  case OpType::name: return text;
    PSMNET_OPS(PSMNET_OP_NAME)
#undef PSMNET_OP_NAME
  }
  return "?";
}

double Graph::total_flops() const {
  double f = 0;
  for (auto& n : nodes) f += n.flops;
  return f;
}

}  // namespace psmnet::graph
