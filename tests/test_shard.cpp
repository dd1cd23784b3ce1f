// Sharded batch runs (--shard K/N and auto from Slurm / Kubernetes variables), --skip-existing, and the
// stop at the first "No space left on device" (simulated with PSMNET_INJECT_ENOSPC, as a test cannot
// fill a disk without privileges).
#include <sys/stat.h>

#include <catch2/catch.hpp>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <set>

#include "cli_util.hpp"

namespace fs = std::filesystem;
namespace test = psmnet::test;

namespace {

const std::string kData = PSMNET_TEST_DATA;
const std::string kSh = kData + "/psmnet_stackhourglass_seed1.tar";

// A list of n pairs p0..p(n-1) (copies of the crop pair) in dir/pairs.txt, written in reverse order so
// the sort is what orders them.
std::string make_list(const fs::path& dir, int n) {
  std::ofstream list(dir / "pairs.txt");
  for (int i = n - 1; i >= 0; --i) {
    const std::string l = "p" + std::to_string(i) + ".png";
    fs::copy_file(kData + "/crop_left.png", dir / l);
    list << l << " " << kData << "/crop_right.png\n";
  }
  return (dir / "pairs.txt").string();
}

std::string batch(const std::string& list, const std::string& out, const std::string& extra) {
  return "infer --weights '" + kSh + "' --max-disparity 64 --list '" + list + "' --out-dir '" + out + "' " + extra;
}

// The pair names a run's stdout reports as written ("[i/n] NAME: WxH ... -> path").
std::vector<std::string> written(const std::string& out) {
  std::vector<std::string> names;
  std::regex line(R"(\[\d+/\d+\] (\S+): \d+x\d+ )");
  for (std::sregex_iterator it(out.begin(), out.end(), line), end; it != end; ++it) names.push_back((*it)[1]);
  return names;
}

struct Stamp {
  ino_t inode;
  long long mtime_ns;
  bool operator==(const Stamp& o) const { return inode == o.inode && mtime_ns == o.mtime_ns; }
};
Stamp stamp(const fs::path& p) {
  struct stat st {};
  REQUIRE(::stat(p.c_str(), &st) == 0);
  return {st.st_ino, (long long)st.st_mtim.tv_sec * 1000000000LL + st.st_mtim.tv_nsec};
}

}  // namespace

TEST_CASE("three shards of a 7-pair list write each pair exactly once, and skip-existing rewrites nothing", "[cli][shard]") {
  test::TempDir t;
  const std::string list = make_list(t.path, 7), out = t / "out";
  // Shard 0 by K/N, shard 1 from Slurm's variables (ids 4..6), shard 2 from a Kubernetes index.
  test::CliResult s0 = test::run_cli(batch(list, out, "--shard 0/3"));
  test::CliResult s1 = test::run_cli(batch(list, out, "--shard auto"),
                                     "SLURM_ARRAY_TASK_ID=5 SLURM_ARRAY_TASK_MIN=4 SLURM_ARRAY_TASK_COUNT=3 SLURM_ARRAY_TASK_STEP=1");
  test::CliResult s2 = test::run_cli(batch(list, out, "--shard auto --shard-count 3"), "JOB_COMPLETION_INDEX=2");
  const std::vector<std::vector<std::string>> want = {{"p0", "p3", "p6"}, {"p1", "p4"}, {"p2", "p5"}};
  std::multiset<std::string> all;
  int k = 0;
  for (const test::CliResult* r : {&s0, &s1, &s2}) {
    INFO("shard " << k << " stdout:\n" << r->out << "\nstderr:\n" << r->err);
    CHECK(r->code == 0);
    CHECK(written(r->out) == want[std::size_t(k)]);
    CHECK(r->out.find("shard " + std::to_string(k) + "/3: " + std::to_string(want[std::size_t(k)].size()) + " of 7 pairs") !=
          std::string::npos);
    for (auto& n : written(r->out)) all.insert(n);
    ++k;
  }
  CHECK(all == std::multiset<std::string>{"p0", "p1", "p2", "p3", "p4", "p5", "p6"});
  std::map<std::string, Stamp> before;
  for (auto& e : fs::directory_iterator(out)) before.emplace(e.path().filename().string(), stamp(e.path()));
  CHECK(before.size() == 7);
  CHECK(test::slurp(t / "out/p0.pfm") == test::slurp(t / "out/p6.pfm"));  // the same pair, the same result

  // Everything exists: nothing is inferred or rewritten (same inode, same mtime).
  test::CliResult again = test::run_cli(batch(list, out, "--skip-existing"));
  INFO("rerun stdout:\n" << again.out << "\nstderr:\n" << again.err);
  CHECK(again.code == 0);
  CHECK(written(again.out).empty());
  CHECK(std::count(again.out.begin(), again.out.end(), '\n') >= 7);
  CHECK(again.out.find("[4/7] p3: exists, left alone") != std::string::npos);
  for (auto& e : fs::directory_iterator(out)) {
    INFO(e.path());
    REQUIRE(before.count(e.path().filename().string()));
    CHECK(before.at(e.path().filename().string()) == stamp(e.path()));
  }
  CHECK(fs::file_size(t / "out/p3.pfm") > 0);
  // One output gone: only that pair runs, in its shard only.
  fs::remove(t / "out/p4.pfm");
  test::CliResult s1b = test::run_cli(batch(list, out, "--shard 1/3 --skip-existing"));
  CHECK(s1b.code == 0);
  CHECK(written(s1b.out) == std::vector<std::string>{"p4"});
  CHECK(stamp(t / "out/p1.pfm") == before.at("p1.pfm"));
}

TEST_CASE("shard options are checked before the model loads, one line naming the problem", "[cli][shard]") {
  test::TempDir t;
  const std::string list = make_list(t.path, 2), out = t / "out";
  const std::string missing_weights = "infer --weights '" + (t / "none.tar") + "' --max-disparity 64 --list '" + list +
                                      "' --out-dir '" + out + "' ";
  const struct {
    std::string args, env, phrase;
  } cases[] = {
      {"--shard 3/3", "", "shard index 3 is not in 0..2"},
      {"--shard 1", "", "expected K/N"},
      {"--shard 0/0", "", "expected K/N"},
      {"--shard auto", "", "neither SLURM_ARRAY_TASK_ID"},
      {"--shard auto", "SLURM_ARRAY_TASK_ID=3 SLURM_ARRAY_TASK_MIN=1 SLURM_ARRAY_TASK_COUNT=3 SLURM_ARRAY_TASK_STEP=2",
       "SLURM_ARRAY_TASK_STEP=2"},
      {"--shard auto", "SLURM_ARRAY_TASK_ID=7 SLURM_ARRAY_TASK_MIN=1 SLURM_ARRAY_TASK_COUNT=3", "shard index 6 is not in 0..2"},
      {"--shard auto", "JOB_COMPLETION_INDEX=1", "needs --shard-count"},
      {"--shard auto --shard-count 2", "JOB_COMPLETION_INDEX=2", "shard index 2 is not in 0..1"},
      {"--shard 0/2 --shard-count 2", "", "--shard-count goes with --shard auto"},
  };
  for (auto& c : cases) {
    INFO(c.args << " with " << c.env);
    test::CliResult r = test::run_cli(missing_weights + c.args, c.env);
    INFO("stderr: " << r.err);
    CHECK(r.code == 3);
    CHECK(test::count_lines(r.err) == 1);
    CHECK(r.err.find(c.phrase) != std::string::npos);
    CHECK_FALSE(fs::exists(out));
  }
  // Sharding is for many pairs: with one pair it is refused, not ignored, and the message says so (no list
  // was given, so not "give one pair or many, not both").
  test::CliResult one = test::run_cli("infer --weights '" + kSh + "' --left a.png --right b.png --out '" + (t / "d.pfm") +
                                      "' --shard 0/2");
  CHECK(one.code == 3);
  CHECK(test::count_lines(one.err) == 1);
  CHECK(one.err.find("--shard is for many pairs") != std::string::npos);
  CHECK(one.err.find("not both") == std::string::npos);
  test::CliResult both = test::run_cli("infer --weights '" + kSh + "' --left a.png --right b.png --out '" + (t / "d.pfm") +
                                       "' --skip-existing --shard 0/2 --shard-count 2");
  CHECK(both.err.find("--shard, --shard-count and --skip-existing are for many pairs") != std::string::npos);
  test::CliResult list_too = test::run_cli("infer --weights '" + kSh + "' --left a.png --list '" + list + "' --out-dir '" +
                                           out + "'");
  CHECK(list_too.err.find("not both") != std::string::npos);
  CHECK_FALSE(fs::exists(t / "d.pfm"));
}

// What `--shard "$SLURM_SHARD"` becomes when the variable is unset, blank values, and the CLI11 range
// check's wording (a 300-digit bound) replaced by ours; infer and eval alike, all before the model loads.
TEST_CASE("an empty or blank --shard, a bad --shard-count or --limit, an empty SLURM_ARRAY_TASK_STEP are refused", "[cli][shard]") {
  test::TempDir t;
  const std::string list = make_list(t.path, 2), out = t / "out";
  const std::string infer = "infer --weights '" + kSh + "' --max-disparity 64 --list '" + list + "' --out-dir '" + out + "' ";
  const std::string eval = "eval --dataset kitti2015 --root '" + (t / "kitti") + "' --weights '" + kSh + "' --json '" +
                           (t / "e.json") + "' ";
  const struct {
    std::string args, env;
    int code;
    std::string phrase;
  } cases[] = {
      {infer + "--shard ''", "", 3, "--shard '' is empty: expected K/N"},
      {infer + "--shard '  '", "", 3, "--shard '  ' is empty"},
      {"infer --weights '" + kSh + "' --list '" + (t / "no_list.txt") + "' --out-dir '" + out + "' --shard ''", "", 3,
       "--shard '' is empty"},  // before the list is read
      {eval + "--shard ''", "", 3, "--shard '' is empty: expected K/N"},
      {infer + "--shard auto", "SLURM_ARRAY_TASK_ID=1 SLURM_ARRAY_TASK_MIN=0 SLURM_ARRAY_TASK_COUNT=2 SLURM_ARRAY_TASK_STEP=", 3,
       "SLURM_ARRAY_TASK_STEP='' is not a whole number >= 1"},
      {infer + "--shard auto --shard-count 0", "JOB_COMPLETION_INDEX=0", 2, "--shard-count: '0' is not a whole number from 1 to 2147483647"},
      {infer + "--shard auto --shard-count abc", "JOB_COMPLETION_INDEX=0", 2, "--shard-count: 'abc' is not a whole number from 1"},
      {eval + "--shard auto --shard-count -1", "JOB_COMPLETION_INDEX=0", 2, "--shard-count: '-1' is not a whole number from 1"},
      {eval + "--limit 0", "", 2, "--limit: '0' is not a whole number from 1 to 2147483647"},
  };
  for (auto& c : cases) {
    test::CliResult r = test::expect_cli_error(c.args, c.code, c.phrase, "", c.env);
    CHECK(r.err.size() < 200);  // no 300-digit bound
    CHECK(r.out.empty());       // refused before the model loaded
    CHECK_FALSE(fs::exists(out));
    CHECK_FALSE(fs::exists(t / "e.json"));
  }
}

// A 0-byte file, a stray or cut-short file, a folder and a FIFO where an output goes are not results: the
// first two are inferred again, the last two are named and skipped (a FIFO is never written through).
TEST_CASE("skip-existing counts only a regular, non-empty file that reads as its format as done", "[cli][shard]") {
  test::TempDir t;
  const std::string list = make_list(t.path, 5), out = t / "out";
  fs::create_directories(out);
  { std::ofstream(out + "/p0.pfm"); }                             // 0 bytes
  fs::create_directories(out + "/p1.pfm");                         // a folder
  REQUIRE(::mkfifo((out + "/p2.pfm").c_str(), 0600) == 0);         // a FIFO
  { std::ofstream(out + "/p3.pfm") << "Pf\n300 250\n-1\n"; }      // a header without its pixels
  test::CliResult first = test::run_cli(batch(list, out, "--shard 4/5"));  // p4: a real result
  REQUIRE(first.code == 0);
  const Stamp p4 = stamp(out + "/p4.pfm");
  test::CliResult r = test::run_cli(batch(list, out, "--skip-existing"));
  INFO("stdout:\n" << r.out << "\nstderr:\n" << r.err);
  CHECK(r.code == 3);
  CHECK(test::count_lines(r.err) == 1);
  CHECK(r.err.find("2 of 5 pairs skipped") != std::string::npos);
  CHECK(r.out.find("[1/5] p0: '" + out + "/p0.pfm' exists but is not a finished .pfm (it is empty (0 bytes)): inferred again; 300x250 ") !=
        std::string::npos);
  CHECK(r.out.find("[2/5] p1: skipped: '" + out + "/p1.pfm' exists and is a folder, not a .pfm file") != std::string::npos);
  CHECK(r.out.find("[3/5] p2: skipped: '" + out + "/p2.pfm' exists and is a FIFO, not a .pfm file") != std::string::npos);
  CHECK(r.out.find("[4/5] p3: '" + out + "/p3.pfm' exists but is not a finished .pfm (") != std::string::npos);
  CHECK(r.out.find("[5/5] p4: exists, left alone") != std::string::npos);
  CHECK(stamp(out + "/p4.pfm") == p4);
  for (const char* p : {"/p0.pfm", "/p3.pfm"}) test::check_sample_disparity(out + p);
  CHECK(fs::is_directory(out + "/p1.pfm"));
  CHECK(fs::is_fifo(out + "/p2.pfm"));
}

TEST_CASE("batch infer stops at the first No space left on device", "[cli][shard]") {
  test::TempDir t;
  const std::string list = make_list(t.path, 3), out = t / "out";
  // p0 is written; writing p1 fails as on a full disk; p2 must not be inferred.
  test::CliResult r = test::run_cli(batch(list, out, ""), "PSMNET_INJECT_ENOSPC='" + (t / "out/p1") + "'");
  INFO("stdout:\n" << r.out << "\nstderr:\n" << r.err);
  CHECK(r.code == 3);
  CHECK(test::count_lines(r.err) == 1);
  CHECK(r.err.find("No space left on device") != std::string::npos);
  CHECK(r.err.find("stopped at pair 2 of 3") != std::string::npos);
  CHECK(written(r.out) == std::vector<std::string>{"p0"});
  CHECK(r.out.find("[3/3]") == std::string::npos);
  CHECK(fs::exists(t / "out/p0.pfm"));
  std::vector<std::string> files;
  for (auto& e : fs::directory_iterator(out)) files.push_back(e.path().filename().string());
  CHECK(files == std::vector<std::string>{"p0.pfm"});  // no p1 temporary left, nothing for p2
}
