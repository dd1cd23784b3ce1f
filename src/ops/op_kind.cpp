#include "ops/op_kind.hpp"

#include <stdexcept>

#include "psmnet/error.hpp"

namespace psmnet::ops {

// Each op file's kind function (graph/op_list.hpp's third column).
#define PSMNET_OP_KIND_DECL(name, text, kind) const OpKind& kind();
PSMNET_OPS(PSMNET_OP_KIND_DECL)
#undef PSMNET_OP_KIND_DECL

namespace {

using KindFn = const OpKind& (*)();
constexpr KindFn kKinds[] = {
#define PSMNET_OP_KIND_FN(name, text, kind) &kind,
    PSMNET_OPS(PSMNET_OP_KIND_FN)
#undef PSMNET_OP_KIND_FN
};
static_assert(sizeof kKinds / sizeof kKinds[0] == graph::kOpTypeCount, "one kind per line of graph/op_list.hpp");

[[noreturn]] void no_such(const OpKind& k, const char* what) {
  throw std::logic_error(std::string("op table: ") + graph::op_name(k.type()) + " has no " + what);
}

}  // namespace

const OpKind& op_kind(graph::OpType type) {
  const int i = int(type);
  if (i < 0 || i >= graph::kOpTypeCount) throw std::logic_error("op table: op type " + std::to_string(i));
  const OpKind& k = kKinds[i]();
  if (k.type() != type) throw std::logic_error(std::string("op table: the kind of ") + graph::op_name(type) + " is out of order");
  return k;
}

std::vector<graph::OpType> forms_of(graph::OpType type) {
  std::vector<graph::OpType> out;
  for (int i = 0; i < graph::kOpTypeCount; ++i) {
    const OpKind& k = op_kind(graph::OpType(i));
    if (k.type() != type && k.form_of() == type) out.push_back(k.type());
  }
  return out;
}

std::unique_ptr<LayerOp> OpKind::make_layer(ocl::Runtime&, const graph::LayerSpec&, const FoldedLayer&,
                                            const TileSource&) const {
  no_such(*this, "layer form (it has no weights)");
}

std::unique_ptr<LayerOp> OpKind::make_node(ocl::Runtime&, const graph::Graph&, const graph::Node&,
                                           const nlohmann::json&) const {
  no_such(*this, "weightless form (it has weights)");
}

double OpKind::flops(const graph::Graph& g, const graph::Node& n) const {
  return form_of() != type_ ? op_kind(form_of()).flops(g, n) : 0;
}

std::optional<RowReach> OpKind::row_reach(const graph::Graph& g, const graph::Node& n, int sc_in, int sc_out) const {
  if (form_of() != type_) return op_kind(form_of()).row_reach(g, n, sc_in, sc_out);
  return std::nullopt;
}

bool OpKind::makes_cost_volume() const { return form_of() != type_ && op_kind(form_of()).makes_cost_volume(); }

void refuse_tile(const TileSource& src, const std::string& why) {
  if (src.cache_path.empty()) throw Error(ErrorCode::InvalidArgument, "tile of '" + src.key + "': " + why);
  // A shipped database entry (the loader names it so) is only wrong for a device it was forced on.
  if (src.cache_path.rfind("tiles/database.json", 0) == 0)
    throw Error(ErrorCode::InvalidArgument, src.cache_path + ", layer '" + src.key + "': " + why +
                                                " (PSMNET_TILE_DATABASE=off gives the built-in tiles)");
  throw Error(ErrorCode::InvalidArgument, "tile cache '" + src.cache_path + "', layer '" + src.key + "': " + why +
                                              " (delete it or run 'psmnet-cl tune' again)");
}

RowReach conv_row_reach(const graph::LayerSpec& s, int sc_in, int sc_out) {
  return {s.pad * sc_in, (s.dilation * (s.kernel - 1) - s.pad) * sc_in + sc_in - sc_out, false};
}

}  // namespace psmnet::ops
