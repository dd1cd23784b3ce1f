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
  // Sharding is for many pairs: with one pair it is refused, not ignored.
  test::CliResult one = test::run_cli("infer --weights '" + kSh + "' --left a.png --right b.png --out '" + (t / "d.pfm") +
                                      "' --shard 0/2");
  CHECK(one.code == 3);
  CHECK(one.err.find("give one pair") != std::string::npos);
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
