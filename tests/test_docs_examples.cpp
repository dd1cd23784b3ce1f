// The cluster examples of the docs run as written: docs/slurm-array.sh under a 2-task array's variables
// and the Kubernetes Indexed Job's command (docs/k8s-indexed-job.yaml, all 8 completions), each in a folder
// laid out as they expect (pairs.txt, data_scene_flow/ in the KITTI 2015 layout, the checkpoint under its
// published name), then the eval-merge line of each file's header. A missing task's JSON is refused.
#include <catch2/catch.hpp>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <sstream>

#include "cli_util.hpp"

namespace fs = std::filesystem;
namespace test = psmnet::test;

namespace {

const std::string kData = PSMNET_TEST_DATA;
const std::string kRepo = fs::path(PSMNET_TEST_DATA).parent_path().parent_path().string();

// Two KITTI 2015 frames (the crop pair, ground truth 20 px), their pair list and the checkpoint.
void make_layout(const fs::path& dir) {
  const fs::path k = dir / "data_scene_flow" / "training";
  for (const char* sub : {"image_2", "image_3", "disp_occ_0", "disp_noc_0"}) fs::create_directories(k / sub);
  const cv::Mat gt(250, 300, CV_16U, cv::Scalar(20 * 256));
  std::ofstream list(dir / "pairs.txt");
  for (const char* n : {"000000_10.png", "000001_10.png"}) {
    fs::copy_file(kData + "/crop_left.png", k / "image_2" / n);
    fs::copy_file(kData + "/crop_right.png", k / "image_3" / n);
    REQUIRE(cv::imwrite((k / "disp_occ_0" / n).string(), gt));
    REQUIRE(cv::imwrite((k / "disp_noc_0" / n).string(), gt));
    list << "data_scene_flow/training/image_2/" << n << " data_scene_flow/training/image_3/" << n << "\n";
  }
  fs::copy_file(kData + "/psmnet_stackhourglass_seed1.tar", dir / "pretrained_model_KITTI2015.tar");
}

// `command` run by sh in dir with psmnet-cl first on PATH.
test::CliResult sh_in(const fs::path& dir, const std::string& env, const std::string& command) {
  test::TempDir t;
  const std::string bin = fs::path(PSMNET_CLI_PATH).parent_path().string();
  const std::string cmd = "cd '" + dir.string() + "' && env PATH='" + bin + "':\"$PATH\" " + env + " sh -c '" + command +
                          "' >'" + (t / "out") + "' 2>'" + (t / "err") + "'";
  const int status = std::system(cmd.c_str());
  test::CliResult r;
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = test::slurp(t / "out");
  r.err = test::slurp(t / "err");
  return r;
}

void check_merged(const fs::path& dir, const std::string& merge_command, std::size_t shards) {
  test::CliResult m = sh_in(dir, "", merge_command);
  INFO("merge:\n" << m.out << m.err);
  REQUIRE(m.code == 0);
  const auto j = nlohmann::json::parse(test::slurp(dir / "eval" / "kitti2015.json"));
  CHECK(j.at("complete") == true);
  CHECK(j.at("evaluated") == 2);
  CHECK(j.at("merged_from").size() == shards);
  CHECK(j.at("align_corners") == true);
  for (const char* n : {"000000_10.png", "000001_10.png"}) CHECK(fs::file_size(dir / "disp" / n) > 0);
  // Without the last task's JSON the merge is refused, not a 1-of-2 result.
  fs::remove(dir / "eval" / "kitti2015.json");
  fs::remove(dir / "eval" / ("shard-" + std::to_string(shards - 1) + ".json"));
  test::CliResult part = sh_in(dir, "", merge_command);
  CHECK(part.code == 3);
  CHECK(test::count_lines(part.err) == 1);
  CHECK(part.err.find("not given") != std::string::npos);
  CHECK_FALSE(fs::exists(dir / "eval" / "kitti2015.json"));
}

// The command line in a file's header comment that starts with `start`, up to its closing quote or line end.
std::string header_command(const std::string& text, const std::string& start) {
  const std::size_t b = text.find(start);
  REQUIRE(b != std::string::npos);
  std::string line = text.substr(b, text.find('\n', b) - b);
  if (line.back() == '\'') line.pop_back();
  return line;
}

}  // namespace

TEST_CASE("docs: the Slurm array script and its eval-merge run as written", "[cli][shard][docs]") {
  test::TempDir t;
  make_layout(t.path);
  for (int id : {0, 1}) {
    const std::string env = "SLURM_ARRAY_TASK_ID=" + std::to_string(id) +
                            " SLURM_ARRAY_TASK_MIN=0 SLURM_ARRAY_TASK_COUNT=2 SLURM_ARRAY_TASK_STEP=1";
    test::CliResult r = sh_in(t.path, env, "bash " + kRepo + "/docs/slurm-array.sh");
    INFO("task " << id << ":\n" << r.out << r.err);
    REQUIRE(r.code == 0);
  }
  const std::string script = test::slurp(kRepo + "/docs/slurm-array.sh");
  check_merged(t.path, header_command(script, "psmnet-cl eval-merge"), 2);
}

TEST_CASE("docs: the Kubernetes Indexed Job's command and its eval-merge run as written", "[cli][shard][docs]") {
  test::TempDir t;
  make_layout(t.path);
  const std::string yaml = test::slurp(kRepo + "/docs/k8s-indexed-job.yaml");
  // The folded (>-) argument: its lines joined by spaces; /data is the working directory.
  std::size_t b = yaml.find("- >-\n");
  REQUIRE(b != std::string::npos);
  std::istringstream lines(yaml.substr(b + 5, yaml.find("volumeMounts:", b) - b - 5));
  std::string command, line;
  while (std::getline(lines, line)) {
    const std::size_t first = line.find_first_not_of(' ');
    if (first != std::string::npos) command += (command.empty() ? "" : " ") + line.substr(first);
  }
  REQUIRE(command.find("--shard-count 8") != std::string::npos);
  REQUIRE(yaml.find("completions: 8") != std::string::npos);
  for (int index = 0; index < 8; ++index) {
    test::CliResult r = sh_in(t.path, "JOB_COMPLETION_INDEX=" + std::to_string(index), command);
    INFO("pod " << index << ":\n" << r.out << r.err);
    REQUIRE(r.code == 0);
  }
  std::string merge = header_command(yaml, "psmnet-cl eval-merge");
  for (std::size_t at; (at = merge.find("/data/")) != std::string::npos;) merge.erase(at, 6);  // /data = the folder
  check_merged(t.path, merge, 8);
}
