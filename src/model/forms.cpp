#include "model/forms.hpp"

#include "psmnet/error.hpp"

namespace psmnet::model {

using graph::LayerSpec;
using graph::OpType;

namespace {
// A spec made by hand (tests) may leave its forms empty: its op alone.
std::vector<OpType> forms_or_type(const LayerSpec& spec) {
  return spec.forms.empty() ? std::vector<OpType>{spec.type} : spec.forms;
}
}  // namespace

std::vector<OpType> runnable_forms(const LayerSpec& spec, bool cpu_class) {
  std::vector<OpType> out;
  for (OpType f : forms_or_type(spec))
    if (op_kind(f).runs_on(cpu_class)) out.push_back(f);
  return out;
}

std::vector<long long> weight_shape(const LayerSpec& spec) { return op_kind(spec.type).weight_shape(spec); }

std::size_t layer_weight_bytes(const ocl::DeviceInfo& device, const LayerSpec& spec) {
  std::size_t bytes = 0;
  for (OpType f : runnable_forms(spec, device.is_cpu)) bytes += op_kind(f).weight_bytes(device, spec);
  return bytes;
}

std::vector<std::string> layer_tile_keys(const LayerSpec& spec) {
  std::vector<std::string> keys;
  for (OpType f : forms_or_type(spec))
    if (std::string k = op_kind(f).tile_key(spec); !k.empty()) keys.push_back(std::move(k));
  return keys;
}

std::optional<bool> form_choice(const OpKind& form, const TileSource& src) {
  const char* field = form.choice_field();
  if (!field || !src.tiles || !src.tiles->is_object() || !src.tiles->contains(field)) return std::nullopt;
  const nlohmann::json& v = src.tiles->at(field);
  if (!v.is_boolean()) ops::refuse_tile(src, std::string("'") + field + "' is " + v.dump() + " (allowed: true, false)");
  return v.get<bool>();
}

nlohmann::json without_choice(const OpKind& form, const nlohmann::json& tiles) {
  nlohmann::json t = tiles;
  if (form.choice_field() && t.is_object()) t.erase(form.choice_field());
  return t;
}

namespace {

class LayerOfForms : public LayerOp {
 public:
  explicit LayerOfForms(std::vector<std::pair<OpType, std::unique_ptr<LayerOp>>> forms) : forms_(std::move(forms)) {}
  void validate(const NodeIo& io) const override { form(io).validate(io); }
  void enqueue(ocl::Runtime& rt, const NodeIo& io) override { form(io).enqueue(rt, io); }
  std::size_t weight_bytes() const override {
    std::size_t b = 0;
    for (const auto& f : forms_) b += f.second->weight_bytes();
    return b;
  }

 private:
  LayerOp& form(const NodeIo& io) const {
    for (const auto& f : forms_)
      if (f.first == io.node.type) return *f.second;
    throw Error(ErrorCode::InvalidArgument, io.node.label + ": its layer has no " + graph::op_name(io.node.type) +
                                                " form on this device");
  }
  std::vector<std::pair<OpType, std::unique_ptr<LayerOp>>> forms_;
};

}  // namespace

std::unique_ptr<LayerOp> layer_of_forms(std::vector<std::pair<OpType, std::unique_ptr<LayerOp>>> forms) {
  if (forms.size() == 1) return std::move(forms.front().second);
  return std::make_unique<LayerOfForms>(std::move(forms));
}

std::vector<nlohmann::json> form_candidates(const ocl::DeviceInfo& device, const LayerSpec& spec, OpType form) {
  const OpKind& k = op_kind(form);
  std::vector<nlohmann::json> c = k.tile_candidates(device, spec);
  if (const char* field = k.choice_field()) {
    for (nlohmann::json& t : c) t[field] = true;
    c.push_back({{field, false}});
  }
  return c;
}

LayerSpec weightless_spec(OpType type) {
  LayerSpec s;
  s.type = type;
  s.forms = {type};
  return s;
}

LayerSpec node_spec(const graph::Graph& g, const graph::Node& n) {
  return n.layer.empty() ? weightless_spec(n.type) : g.layers.at(n.layer);
}

}  // namespace psmnet::model
