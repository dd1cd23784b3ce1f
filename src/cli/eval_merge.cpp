// psmnet-cl eval-merge: the pooled metrics of eval shards (their --json files). A merge is only as good
// as its inputs, so each file is checked field by field before anything is written: one line naming the
// file and the field for the first problem.
#include <algorithm>
#include <cfloat>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <iostream>
#include <map>
#include <sstream>

#include "cli/cli_io.hpp"
#include "cli/eval_command.hpp"
#include "cli/eval_report.hpp"
#include "cli/path_guard.hpp"
#include "io/files.hpp"
#include "psmnet/error.hpp"

namespace psmnet::cli {
namespace {

using nlohmann::json;

// An eval --json holds one entry per image: a real dataset's is a few MiB.
constexpr std::uintmax_t kMaxShardJsonBytes = std::uintmax_t(64) << 20;
// Counts are pixels and samples: whole numbers a double holds exactly.
constexpr std::uint64_t kMaxCount = std::uint64_t(1) << 53;

std::string kind(const json& v) {
  switch (v.type()) {
    case json::value_t::null: return "null";
    case json::value_t::object: return "an object";
    case json::value_t::array: return "an array";
    case json::value_t::string: return "a string";
    case json::value_t::boolean: return "a boolean";
    default: return "a number";
  }
}

// One shard's file, read and checked; every failure names the file and the field ("sums.all.count").
class ShardFile {
 public:
  explicit ShardFile(std::string path) : path_(std::move(path)) {
    io::check_input_file(path_, "shard JSON", kMaxShardJsonBytes);
    std::ifstream in(path_, std::ios::binary);
    if (!in) throw Error(ErrorCode::Io, "cannot open '" + path_ + "'");
    std::ostringstream s;
    s << in.rdbuf();
    if (!in && !in.eof()) throw Error(ErrorCode::Io, "cannot read '" + path_ + "'");
    const std::string text = s.str();
    try {
      doc_ = json::parse(text);
    } catch (const json::parse_error& e) {
      fail("is not valid JSON (" +
           (e.byte >= text.size() ? "it ends too early, after " + std::to_string(text.size()) + " bytes"
                                  : "it breaks at byte " + std::to_string(e.byte) + " of " + std::to_string(text.size())) +
           ": truncated or corrupt?)");
    }
    if (!doc_.is_object()) fail("is " + kind(doc_) + ", not an eval --json object");
  }

  const std::string& path() const { return path_; }
  const json& doc() const { return doc_; }

  [[noreturn]] void fail(const std::string& what) const {
    throw Error(ErrorCode::InvalidArgument, "cannot merge '" + path_ + "': " + what);
  }
  [[noreturn]] void bad(const std::string& field, const std::string& what) const { fail("'" + field + "' " + what); }

  // The member `key` of the object at `where` ("" = the top).
  const json& get(const json& obj, const std::string& where, const std::string& key) const {
    const std::string field = where.empty() ? key : where + "." + key;
    if (!obj.is_object()) bad(where, "is " + kind(obj) + ", not an object");
    auto it = obj.find(key);
    if (it == obj.end())
      bad(field, "is missing (not an eval --json file, or one written by an older psmnet-cl: rerun that shard's eval)");
    return *it;
  }
  std::uint64_t count(const json& obj, const std::string& where, const std::string& key,
                      std::uint64_t max = kMaxCount) const {
    const json& v = get(obj, where, key);
    const std::string field = where.empty() ? key : where + "." + key;
    const std::string range = "a whole number from 0 to " + std::to_string(max);
    if (v.is_number_unsigned()) {
      if (v.get<std::uint64_t>() > max) bad(field, "is " + v.dump() + ", more than " + std::to_string(max));
      return v.get<std::uint64_t>();
    }
    if (v.is_number()) bad(field, "is " + v.dump() + ", not " + range);
    bad(field, "is " + kind(v) + ", not " + range);
  }
  double sum(const json& obj, const std::string& where, const std::string& key) const {
    const json& v = get(obj, where, key);
    if (!v.is_number() || !(v.get<double>() >= 0) || !std::isfinite(v.get<double>()))
      bad(where + "." + key, "is " + (v.is_number() ? v.dump() : kind(v)) + ", not a finite number >= 0");
    return v.get<double>();
  }
  std::string text(const json& obj, const std::string& where, const std::string& key) const {
    const json& v = get(obj, where, key);
    if (!v.is_string()) bad(where.empty() ? key : where + "." + key, "is " + kind(v) + ", not a string");
    return v.get<std::string>();
  }
  const json& array(const json& obj, const std::string& key) const {
    const json& v = get(obj, "", key);
    if (!v.is_array()) bad(key, "is " + kind(v) + ", not an array");
    return v;
  }

  // sums.all or sums.noc: whole counts, bad-3 <= bad-2 <= bad-1 <= count, D1 <= bad-3 (D1 needs > 3 px),
  // and an absolute sum |d - gt| can reach: at most count x (max disparity + the largest float), 0 for 0 px.
  eval::MetricsAccumulator sums(const std::string& part, std::uint64_t max_disparity) const {
    const std::string where = "sums." + part;
    const json& j = get(get(doc_, "", "sums"), "sums", part);
    eval::MetricsAccumulator a;
    a.count = count(j, where, "count");
    a.bad1 = count(j, where, "bad1");
    a.bad2 = count(j, where, "bad2");
    a.bad3 = count(j, where, "bad3");
    a.d1 = count(j, where, "d1");
    a.abs_sum = sum(j, where, "abs_sum");
    const std::pair<const char*, std::size_t> order[] = {{"bad1", a.bad1}, {"bad2", a.bad2}, {"bad3", a.bad3}, {"d1", a.d1}};
    std::size_t above = a.count;
    const char* above_name = "count";
    for (auto [name, v] : order) {
      if (v > above)
        bad(where + "." + name, "is " + std::to_string(v) + ", more than its '" + above_name + "' " + std::to_string(above));
      above = v, above_name = name;
    }
    const double most = double(a.count) * (double(max_disparity) + double(FLT_MAX));
    if (a.abs_sum > most)
      bad(where + ".abs_sum", "is " + json(a.abs_sum).dump() + ", more than " + std::to_string(a.count) +
                                  " pixels can sum to (count x (max disparity + the largest float))");
    return a;
  }

  // One images[] entry: name, width, height, seconds, and all / noc (null) metrics, rebuilt from checked
  // values (a size within the 32768-pixel limit, finite non-negative rates and seconds, whole counts).
  json image(const json& e, const std::string& where) const {
    json out{{"name", text(e, where, "name")},
             {"width", count(e, where, "width", 32768)},
             {"height", count(e, where, "height", 32768)},
             {"seconds", number_or_null(e, where, "seconds")}};
    for (const char* part : {"all", "noc"}) {
      const json& m = get(e, where, part);
      const std::string w = where + "." + part;
      if (m.is_null() && std::string(part) == "noc") {
        out[part] = nullptr;
        continue;
      }
      json metrics{{"count", count(m, w, "count", std::uint64_t(32768) * 32768)}};
      for (const char* k : {"epe", "d1", "bad1", "bad2", "bad3"}) metrics[k] = number_or_null(m, w, k);
      out[part] = metrics;
    }
    return out;
  }

 private:
  json number_or_null(const json& obj, const std::string& where, const char* key) const {
    const json& v = get(obj, where, key);
    if (v.is_null()) return v;
    if (!v.is_number() || !(v.get<double>() >= 0) || !std::isfinite(v.get<double>()))
      bad(where + "." + key, "is " + (v.is_number() ? v.dump() : kind(v)) + ", not a finite number >= 0 or null");
    return v;
  }

  std::string path_;
  json doc_;
};

// What the merged file takes from the first shard (all checked: strings, counts, a boolean, null).
constexpr const char* kHeaderKeys[] = {"dataset",       "root",          "root_canonical", "weights",
                                       "weights_sha256", "architecture", "max_disparity",  "align_corners",
                                       "precision",     "limit",         "psmnet_cl_version", "dataset_samples"};

// Samples K, K+N, ... of M: how many shard K of N holds.
std::uint64_t share(std::uint64_t m, std::uint64_t k, std::uint64_t n) { return k < m ? (m - k + n - 1) / n : 0; }

}  // namespace

void add_eval_merge_command(CLI::App& app, EvalMergeOptions& o) {
  auto* m = app.add_subcommand("eval-merge", "Pool the metrics of eval shards (their --json files) into one result");
  m->add_option("inputs", o.inputs, "eval --json files, one per shard")->required()->check(CLI::ExistingFile);
  m->add_option("--json", o.json, "Write the pooled summary (and every shard's per-image metrics) as JSON here ('-': standard output)");
  m->add_flag("--allow-partial", o.allow_partial,
              "Merge although some shards of the run are missing; the output says \"complete\": false and lists "
              "\"missing_shards\" (without it a missing shard is an error)");
  m->footer(
      "Example: psmnet-cl eval-merge shard-0.json shard-1.json shard-2.json --json eval.json\n"
      "Counts are exactly those of one unsharded run; EPE and rates equal it up to the order of a floating-point "
      "sum. The shards must come from one run: the same dataset and root (by identity), checkpoint (SHA-256) "
      "and architecture, max disparity, align-corners, precision, --limit, shard count and psmnet-cl version; "
      "every shard of it must be given (or --allow-partial), each sample in one shard only. Each file may be at "
      "most 64 MiB.");
}

void run_eval_merge_command(const EvalMergeOptions& o) {
  {  // the merged --json must not overwrite a shard's JSON
    PathGuard guard;
    for (const std::string& path : o.inputs) guard.input("an input", path);
    guard.output("--json", o.json);
  }
  eval::MetricsAccumulator total_all, total_noc;
  std::uint64_t with_noc = 0, samples = 0, evaluated = 0, shard_count = 0, dataset_samples = 0;
  json images = json::array(), skipped_json = json::array(), first;
  SkippedList skipped;
  std::vector<bool> seen;
  std::string first_path;
  std::map<std::string, std::string> sample_file;  // sample name -> the file that holds it
  for (const std::string& path : o.inputs) {
    const ShardFile f(path);
    const json& j = f.doc();
    // The run's identity, with its types, before anything is compared.
    for (const char* key : {"dataset", "root", "root_canonical", "weights", "weights_sha256", "architecture",
                            "precision", "psmnet_cl_version"})
      f.text(j, "", key);
    const std::uint64_t max_disparity = f.count(j, "", "max_disparity", 1024);
    if (!f.get(j, "", "align_corners").is_boolean()) f.bad("align_corners", "is " + kind(j.at("align_corners")) + ", not a boolean");
    if (!f.get(j, "", "limit").is_null()) f.count(j, "", "limit", INT32_MAX);
    const std::uint64_t m = f.count(j, "", "dataset_samples");
    const json& shard = f.get(j, "", "shard");
    const std::uint64_t count = f.count(shard, "shard", "count", INT32_MAX);
    if (count < 1) f.bad("shard.count", "is 0, not at least 1");
    const std::uint64_t index = f.count(shard, "shard", "index", count - 1);
    if (first.is_null()) {
      first = json::object();  // the checked identity only: the merged file's header
      for (const char* key : kHeaderKeys) first[key] = j.at(key);
      first_path = path, shard_count = count, dataset_samples = m;
      seen.assign(std::size_t(count), false);
    }
    for (const char* key : run_identity_keys())
      if (j.at(key) != first.at(key))
        f.fail(std::string("its '") + key + "' " + j.at(key).dump() + " differs from " + first.at(key).dump() + " in '" +
               first_path + "': shards of different runs cannot be merged");
    if (count != shard_count)
      f.fail("it is shard " + std::to_string(index) + "/" + std::to_string(count) + ", '" + first_path + "' one of " +
             std::to_string(shard_count));
    if (seen[std::size_t(index)])
      f.fail("shard " + std::to_string(index) + "/" + std::to_string(count) + " is given twice");
    seen[std::size_t(index)] = true;

    // Counts: the shard's share of the samples, split into evaluated and skipped, with consistent sums.
    const std::uint64_t n_samples = f.count(j, "", "samples"), n_evaluated = f.count(j, "", "evaluated");
    if (n_samples != share(m, index, count))
      f.bad("samples", "is " + std::to_string(n_samples) + ", but shard " + std::to_string(index) + "/" +
                           std::to_string(count) + " of " + std::to_string(m) + " samples holds " +
                           std::to_string(share(m, index, count)));
    if (n_evaluated > n_samples)
      f.bad("evaluated", "is " + std::to_string(n_evaluated) + ", more than its 'samples' " + std::to_string(n_samples));
    const json& imgs = f.array(j, "images");
    const json& skips = f.array(j, "skipped");
    if (imgs.size() != n_evaluated)
      f.bad("images", "has " + std::to_string(imgs.size()) + " entries, but 'evaluated' is " + std::to_string(n_evaluated));
    if (skips.size() != n_samples - n_evaluated)
      f.bad("skipped", "has " + std::to_string(skips.size()) + " entries, but 'samples' - 'evaluated' is " +
                           std::to_string(n_samples - n_evaluated));
    const eval::MetricsAccumulator a = f.sums("all", max_disparity), n = f.sums("noc", max_disparity);
    const std::uint64_t n_with_noc = f.count(f.get(j, "", "sums"), "sums", "with_noc");
    if (n_with_noc > n_evaluated)
      f.bad("sums.with_noc", "is " + std::to_string(n_with_noc) + ", more than 'evaluated' " + std::to_string(n_evaluated));
    if (n.count > a.count)
      f.bad("sums.noc.count", "is " + std::to_string(n.count) + ", more than 'sums.all.count' " + std::to_string(a.count) +
                                  " (non-occluded pixels are some of all pixels)");
    // Each sample once, across all files; the per-image counts add up to the sums.
    auto claim = [&](const json& entry, const std::string& where) {
      const std::string name = f.text(entry, where, "name");
      auto [it, fresh] = sample_file.emplace(name, path);
      if (!fresh)
        f.fail("sample '" + name + "' is also in '" + it->second + "' (a sample belongs to one shard only)");
    };
    std::uint64_t px_all = 0, px_noc = 0, images_with_noc = 0;
    json clean_images = json::array();  // rebuilt from the checked fields only, nothing else copied
    for (std::size_t k = 0; k < imgs.size(); ++k) {
      const std::string where = "images[" + std::to_string(k) + "]";
      claim(imgs[k], where);
      json img = f.image(imgs[k], where);
      px_all += img.at("all").at("count").get<std::uint64_t>();
      if (!img.at("noc").is_null()) px_noc += img.at("noc").at("count").get<std::uint64_t>(), ++images_with_noc;
      clean_images.push_back(std::move(img));
    }
    for (std::size_t k = 0; k < skips.size(); ++k) {
      const std::string where = "skipped[" + std::to_string(k) + "]";
      claim(skips[k], where);
      skipped.emplace_back(f.text(skips[k], where, "name"), f.text(skips[k], where, "reason"));
      skipped_json.push_back({{"name", skipped.back().first}, {"reason", skipped.back().second}});
    }
    if (px_all != a.count)
      f.bad("sums.all.count", "is " + std::to_string(a.count) + ", but its images' counts add up to " + std::to_string(px_all));
    if (px_noc != n.count)
      f.bad("sums.noc.count", "is " + std::to_string(n.count) + ", but its images' noc counts add up to " + std::to_string(px_noc));
    if (images_with_noc != n_with_noc)
      f.bad("sums.with_noc", "is " + std::to_string(n_with_noc) + ", but " + std::to_string(images_with_noc) +
                                 " of its images have noc metrics");
    total_all.add(a);
    total_noc.add(n);
    with_noc += n_with_noc;
    samples += n_samples;
    evaluated += n_evaluated;
    for (auto& img : clean_images) images.push_back(std::move(img));
  }
  std::string missing;
  json missing_json = json::array();
  for (std::size_t k = 0; k < seen.size(); ++k)
    if (!seen[k]) missing += (missing.empty() ? "" : ", ") + std::to_string(k), missing_json.push_back(k);
  if (!missing.empty() && !o.allow_partial)
    throw Error(ErrorCode::InvalidArgument,
                "shard(s) " + missing + " of " + std::to_string(seen.size()) + " not given: the " +
                    std::to_string(o.inputs.size()) + " given cover " + std::to_string(samples) + " of " +
                    std::to_string(dataset_samples) + " samples; give every shard's JSON, or --allow-partial for a "
                    "result marked \"complete\": false");
  const JsonOutput out(o.json);  // "-": the summary goes to stderr, stdout holds the JSON alone
  std::sort(images.begin(), images.end(),
            [](const json& a, const json& b) { return a.at("name").get<std::string>() < b.at("name").get<std::string>(); });
  const std::string dataset = first.at("dataset").get<std::string>();
  std::cout << "eval-merge " << dataset << ": " << o.inputs.size() << " of " << seen.size() << " shards, " << samples
            << " of " << dataset_samples << " samples\n";
  if (!missing.empty())
    std::cout << "note: shard(s) " << missing << " of " << seen.size()
              << " not given (--allow-partial): the metrics cover only the given shards\n";
  const eval::Metrics sum_all = total_all.finish(), sum_noc = total_noc.finish();
  print_summary(dataset, evaluated, skipped, sum_all, sum_noc, with_noc > 0);
  if (!o.json.empty()) {
    json j = first;  // the run's checked identity; nothing else of the first file is copied
    j["shard"] = {{"index", 0}, {"count", 1}};
    j["complete"] = missing.empty();
    j["missing_shards"] = missing_json;
    j["merged_from"] = o.inputs;
    j["samples"] = samples;
    j["evaluated"] = evaluated;
    j["all"] = json_metrics(sum_all);
    j["noc"] = with_noc ? json_metrics(sum_noc) : json(nullptr);
    j["sums"] = {{"all", json_sums(total_all)}, {"noc", json_sums(total_noc)}, {"with_noc", with_noc}};
    j["skipped"] = skipped_json;
    j["images"] = images;
    out.write(j.dump(2) + "\n");
  }
  if (!skipped.empty()) throw Error(ErrorCode::Io, skipped_message(skipped, samples));
}

}  // namespace psmnet::cli
