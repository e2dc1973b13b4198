// The Slurm executor's parts that need no cluster (ctest sweep_slurm runs a real one): the array
// list syntax, the refusals before anything is submitted, and the status from the members' files
// when Slurm's commands cannot answer.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "sweep/layout.hpp"
#include "sweep/slurm.hpp"

namespace {

using namespace hydroarm;
namespace fs = std::filesystem;

sweep::SweepSpec three_members() {
  const nlohmann::json j = {{"name", "slurm_unit"},
                            {"base", "swing_diarc_ls.json"},
                            {"axes", {{{"field", "payload_kg"}, {"values", {5, 10, 20}}}}}};
  return sweep::sweep_from_json(j, "spec.json", std::string(HYDROARM_SOURCE_DIR) + "/experiments");
}

class SlurmDir : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("hydroarm_test_slurm_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    sweep::prepare_dir(dir_, spec_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  void write(const fs::path& rel, const std::string& text) {
    fs::create_directories((dir_ / rel).parent_path());
    std::ofstream(dir_ / rel) << text;
  }
  sweep::SlurmOptions options() {
    sweep::SlurmOptions o;
    o.sim_executable = "/usr/local/bin/hydroarm-sim";
    return o;
  }
  const sweep::SweepSpec spec_ = three_members();
  fs::path dir_;
};

// The message of what submit_slurm throws (empty if nothing).
std::string refusal(const fs::path& dir, const sweep::SweepSpec& s, const sweep::SlurmOptions& o) {
  try {
    sweep::submit_slurm(dir, s, o);
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

TEST(SlurmRanges, CompressAndExpandAreInverse) {
  EXPECT_EQ(sweep::compress_ranges({0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 12, 15, 16, 17, 18, 19, 20}), "0-9,12,15-20");
  EXPECT_EQ(sweep::compress_ranges({7}), "7");
  EXPECT_EQ(sweep::compress_ranges({3, 4}), "3-4");
  EXPECT_EQ(sweep::compress_ranges({}), "");
  const std::vector<std::int64_t> v{0, 2, 3, 4, 9, 1000, 1001};
  EXPECT_EQ(sweep::expand_ranges(sweep::compress_ranges(v)), v);
  EXPECT_EQ(sweep::expand_ranges("0-2%5"), (std::vector<std::int64_t>{0, 1, 2}));  // a throttle is not an index
  EXPECT_THROW(sweep::expand_ranges("1,x"), std::runtime_error);
  EXPECT_THROW(sweep::expand_ranges("1-"), std::runtime_error);
}

// Every refusal comes before sbatch runs: no script, no jobs.json.
TEST_F(SlurmDir, RefusesBeforeSubmitting) {
  auto o = options();
  o.sim_executable = "build/tools/hydroarm-sim";
  EXPECT_NE(refusal(dir_, spec_, o).find("absolute path"), std::string::npos);
  o = options();
  o.partition = "short\n#SBATCH --wrap=id";  // would end the #SBATCH line and add shell code
  EXPECT_NE(refusal(dir_, spec_, o).find("--partition"), std::string::npos);
  o = options();
  o.time_limit = "10:00 --mem=1T";
  EXPECT_NE(refusal(dir_, spec_, o).find("--time"), std::string::npos);
  o = options();
  o.indices = {1, 3};
  EXPECT_NE(refusal(dir_, spec_, o).find("member index 3 is out of range"), std::string::npos);
  EXPECT_FALSE(fs::exists(dir_ / "slurm"));
}

TEST_F(SlurmDir, StatusFromTheFilesWithoutJobs) {
  write("members/000001/result.json", R"({"index": 1, "status": "error", "error": "the plant diverged"})");
  const auto st = sweep::sweep_status(dir_, spec_);
  EXPECT_EQ(st.total, 3);
  EXPECT_EQ(st.failed, 1);
  EXPECT_EQ(st.not_run, 2);
  EXPECT_TRUE(st.slurm_note.empty());  // no jobs.json: Slurm is not asked
  const auto j = sweep::to_json(st);
  ASSERT_EQ(j["members"].size(), 3u);
  EXPECT_EQ(j["members"][1]["state"], "failed");
  EXPECT_EQ(j["members"][1]["error"], "the plant diverged");
  EXPECT_FALSE(j.contains("slurm_note"));
}

// Submitted members, but no squeue or sacct on PATH (a machine outside the cluster): a note, and
// the members' files alone (a member without a result is not_run, not failed).
TEST_F(SlurmDir, StatusWithoutSlurmCommandsSaysSo) {
  write("slurm/jobs.json", R"([{"job_id": "41", "offset": 0, "indices": "0-2", "submitted_at": "2026-01-01T00:00:00Z"}])");
  write("members/000000/result.json", R"({"index": 0, "status": "completed", "error": ""})");
  const std::string path = std::getenv("PATH") ? std::getenv("PATH") : "";
  ::setenv("PATH", (dir_ / "no-such-bin").c_str(), 1);
  const auto st = sweep::sweep_status(dir_, spec_);
  ::setenv("PATH", path.c_str(), 1);
  EXPECT_EQ(st.done, 1);
  EXPECT_EQ(st.not_run, 2);
  EXPECT_EQ(st.job_ids, std::vector<std::string>{"41"});
  EXPECT_NE(st.slurm_note.find("squeue could not run"), std::string::npos) << st.slurm_note;
  EXPECT_NE(st.slurm_note.find("sacct could not run"), std::string::npos) << st.slurm_note;
  ASSERT_EQ(st.members.size(), 2u);
  EXPECT_EQ(st.members[0].slurm_job_id, "41_1");
}

TEST_F(SlurmDir, UnreadableJobsFileIsANoteNotACrash) {
  write("slurm/jobs.json", "{not json");
  const auto st = sweep::sweep_status(dir_, spec_);
  EXPECT_EQ(st.not_run, 3);
  EXPECT_NE(st.slurm_note.find("jobs.json"), std::string::npos) << st.slurm_note;
}

}  // namespace
