// A layer in the model, whatever its op: the loaded op of a layer (one op per form that runs on the device,
// the node naming which), its weights and tile classes over its forms, a per-size form's tuned choice, and
// the tiles `tune` tries per form. Everything about one op is its ops::OpKind (ops/op_kind.hpp).
#pragma once
#include <cstddef>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "cl/runtime.hpp"
#include "graph/graph.hpp"
#include "ops/op_kind.hpp"

namespace psmnet::model {

using ops::FoldedLayer;
using ops::LayerOp;
using ops::NodeIo;
using ops::op_kind;
using ops::OpKind;
using ops::TileSource;

// The forms of a layer that run on a device of this class, its first form first.
std::vector<graph::OpType> runnable_forms(const graph::LayerSpec& spec, bool cpu_class);
// The PyTorch shape of a layer's weight tensor (its op's, shared by its forms).
std::vector<long long> weight_shape(const graph::LayerSpec& spec);
// Device bytes of a layer's weights in every form that runs on the device, with its default tiles.
std::size_t layer_weight_bytes(const ocl::DeviceInfo& device, const graph::LayerSpec& spec);
// The tile classes of a layer, one per form (those of every device class), its first form's first.
std::vector<std::string> layer_tile_keys(const graph::LayerSpec& spec);

// A per-size form's choice in its class's tile entry (OpKind::choice_field): nullopt when absent or the form
// has none; a value other than true or false is refused as make_layer refuses a tile.
std::optional<bool> form_choice(const OpKind& form, const TileSource& src);
// The entry without that field: what the form's make_layer reads.
nlohmann::json without_choice(const OpKind& form, const nlohmann::json& tiles);

// The loaded op of a layer of several forms: validates and enqueues the one its node names.
std::unique_ptr<LayerOp> layer_of_forms(std::vector<std::pair<graph::OpType, std::unique_ptr<LayerOp>>> forms);

// What `tune` tries for a form of a layer: its kind's candidates; for a per-size form with a choice field,
// each with the field true, then {field: false}: the layer's first form, with its own class's tiles.
std::vector<nlohmann::json> form_candidates(const ocl::DeviceInfo& device, const graph::LayerSpec& spec,
                                            graph::OpType form);

// What an op without weights gives its kind's tile_key and tile_candidates: a spec holding only its type.
graph::LayerSpec weightless_spec(graph::OpType type);
// A node's spec for those: its layer's, else its op's weightless_spec.
graph::LayerSpec node_spec(const graph::Graph& g, const graph::Node& n);

}  // namespace psmnet::model
