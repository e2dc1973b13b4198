// Sweeps (issue 14): the spec's expansion (grid, seeded random draws, member i alone), bad specs
// refused naming the field, the member files, resume, the table and import idempotency.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <set>

#include "db/run_store.hpp"
#include "model/json_fields.hpp"
#include "sweep/import.hpp"
#include "sweep/local_pool.hpp"
#include "sweep/slurm.hpp"
#include "sweep/spec.hpp"

namespace {

using namespace hydroarm;
using nlohmann::json;
namespace fs = std::filesystem;

const std::string kExperiments = std::string(HYDROARM_SOURCE_DIR) + "/experiments";

// A spec on the shipped swing experiment, shortened so a member runs in ~0.1 s.
json spec_json(json axes, json extra = json::object()) {
  json j = {{"name", "test_sweep"}, {"base", "swing_diarc_ls.json"}, {"axes", std::move(axes)}};
  for (auto it = extra.begin(); it != extra.end(); ++it) j[it.key()] = it.value();
  return j;
}
sweep::SweepSpec parse(const json& j, bool validate = true) { return sweep::sweep_from_json(j, "spec.json", kExperiments, validate); }

// The FieldError message of parsing j (empty if it parses).
std::string refusal(const json& j) {
  try {
    parse(j);
  } catch (const FieldError& e) {
    return e.what();
  }
  return "";
}

struct TempDir {
  fs::path path;
  TempDir() {
    path = fs::temp_directory_path() / ("hydroarm_sweep_" + std::to_string(::getpid()) + "_" + std::to_string(counter()++));
    fs::remove_all(path);
  }
  ~TempDir() { fs::remove_all(path); }
  static int& counter() {
    static int n = 0;
    return n;
  }
};

const json kShort = {{"field", "duration_s"}, {"values", {0.3}}};

TEST(SweepSpec, GridIsTheCartesianProductFirstAxisSlowest) {
  const auto s = parse(spec_json({{{"field", "payload_kg"}, {"values", {5, 10, 20}}}, {{"field", "estimator"}, {"values", {"ls", "gradient"}}}}));
  ASSERT_EQ(s.members, 6);
  EXPECT_EQ(s.grid_points(), 6);
  std::vector<std::pair<double, std::string>> got;
  for (std::int64_t i = 0; i < s.members; ++i) {
    const auto a = sweep::member_axes(s, i);
    got.emplace_back(a["payload_kg"].get<double>(), a["estimator"].get<std::string>());
    const run::Experiment e = sweep::member_experiment(s, i);
    EXPECT_EQ(e.payload_kg, got.back().first);
    EXPECT_EQ(e.estimator, got.back().second);
    EXPECT_EQ(e.name, "test_sweep");
  }
  const std::vector<std::pair<double, std::string>> want = {{5, "ls"}, {5, "gradient"}, {10, "ls"}, {10, "gradient"}, {20, "ls"}, {20, "gradient"}};
  EXPECT_EQ(got, want);
  EXPECT_THROW(sweep::member_axes(s, 6), std::out_of_range);
}

TEST(SweepSpec, NestedFieldsFaultsGainsTrajectoryAndPlant) {
  const auto s = parse(spec_json({{{"field", "faults.cylinders[1].friction_factor"}, {"values", {1.0, 1.5}}},
                                  {{"field", "trajectory.joints[0].amplitude_rad"}, {"values", {0.2}}},
                                  {{"field", "controller"}, {"values", {"darc"}}}}));
  const run::Experiment e = sweep::member_experiment(s, 1);
  EXPECT_EQ(e.faults.cylinders[1].friction_factor, 1.5);
  EXPECT_EQ(e.faults.cylinders[0].friction_factor, 1.0);
  EXPECT_EQ(e.controller, "darc");
  EXPECT_EQ(sweep::member_json(s, 1)["trajectory"]["joints"][0]["amplitude_rad"], 0.2);
}

TEST(SweepSpec, APlantParameterUnderPlantOverrides) {
  const auto s = parse(spec_json({{{"field", "plant_overrides.arm.hydraulics.supply_pressure_pa"}, {"values", {6e6, 6.5e6}}}}));
  EXPECT_EQ(run::plant_params_for(sweep::member_experiment(s, 1), "t").arm.hydraulics.supply_pressure_pa, 6.5e6);
}

TEST(SweepSpec, RandomDrawsAreSeededInRangeAndMemberIAlone) {
  const json axes = {{{"field", "payload_kg"}, {"values", {5, 20}}},
                     {{"field", "seed"}, {"random", {{"distribution", "integer"}, {"min", 1}, {"max", 1000}}}},
                     {{"field", "faults.friction_factor"}, {"random", {{"distribution", "uniform"}, {"min", 0.9}, {"max", 1.1}}}},
                     {{"field", "faults.internal_leakage_factor"}, {"random", {{"distribution", "log_uniform"}, {"min", 0.5}, {"max", 4}}}},
                     {{"field", "faults.supply_pressure_factor"}, {"random", {{"distribution", "normal"}, {"mean", 0.9}, {"std", 0.01}}}},
                     {{"field", "estimator"}, {"random", {{"distribution", "choice"}, {"values", {"ls", "gradient"}}}}}};
  const auto s = parse(spec_json(axes, {{"members", 200}, {"seed", 7}}));
  ASSERT_EQ(s.members, 200);  // 2 grid points x 100 replicas: member i is point i / 100
  std::set<std::uint64_t> seeds;
  std::set<std::string> estimators;
  double sum_supply = 0;
  for (std::int64_t i = 0; i < s.members; ++i) {
    const auto a = sweep::member_axes(s, i);
    EXPECT_EQ(a["payload_kg"], i < 100 ? 5 : 20);
    const auto seed = a["seed"].get<std::uint64_t>();
    EXPECT_GE(seed, 1u);
    EXPECT_LE(seed, 1000u);
    seeds.insert(seed);
    const double f = a["faults.friction_factor"].get<double>();
    EXPECT_GE(f, 0.9);
    EXPECT_LT(f, 1.1);
    const double l = a["faults.internal_leakage_factor"].get<double>();
    EXPECT_GE(l, 0.5);
    EXPECT_LT(l, 4.0);
    sum_supply += a["faults.supply_pressure_factor"].get<double>();
    estimators.insert(a["estimator"].get<std::string>());
  }
  EXPECT_GT(seeds.size(), 150u);  // 200 draws from 1000 values: ~182 distinct expected
  EXPECT_EQ(estimators, (std::set<std::string>{"ls", "gradient"}));
  // The mean of 200 normal draws is within 4 standard errors (0.01 / sqrt(200)) of 0.9.
  EXPECT_NEAR(sum_supply / 200.0, 0.9, 4 * 0.01 / std::sqrt(200.0));

  // The same spec read again (as a sweep directory keeps it) gives the same members; member 137
  // computed alone is the same as in sequence; another seed gives other draws.
  const auto again = sweep::sweep_from_json(json::parse(sweep::to_json(s).dump()), "sweep.json", "", true);
  EXPECT_EQ(sweep::sweep_id(again), sweep::sweep_id(s));
  EXPECT_EQ(sweep::member_json(again, 137), sweep::member_json(s, 137));
  const auto other = parse(spec_json(axes, {{"members", 200}, {"seed", 8}}));
  EXPECT_NE(sweep::sweep_id(other), sweep::sweep_id(s));
  EXPECT_NE(sweep::member_axes(other, 137)["seed"], sweep::member_axes(s, 137)["seed"]);
}

TEST(SweepSpec, BadSpecsAreRefusedNamingTheField) {
  const json grid = {{{"field", "payload_kg"}, {"values", {5}}}};
  struct Case {
    json spec;
    std::string field, words;
  };
  const std::vector<Case> cases = {
      {spec_json(grid, {{"colour", 1}}), "'colour'", "not a field"},
      {spec_json({{{"field", "payload_kgg"}, {"values", {5}}}}), "'axes[0].field'", "not a field of the base"},
      {spec_json({{{"field", "faults..x"}, {"values", {5}}}}), "'axes[0].field'", "not a field path"},
      {spec_json({{{"field", "payload_kg"}, {"values", json::array()}}}), "'axes[0].values'", "1 to 100000"},
      {spec_json({{{"field", "payload_kg"}}}), "'axes[0]'", "exactly one of values"},
      {spec_json({{{"field", "payload_kg"}, {"values", {5}}, {"step", 1}}}), "'axes[0].step'", "not a field"},
      {spec_json({{{"field", "payload_kg"}, {"values", {5}}}, {{"field", "payload_kg"}, {"values", {6}}}}), "'axes[1].field'", "earlier axis"},
      {spec_json({{{"field", "payload_kg"}, {"values", {-1}}}}), "'payload_kg'", "member 0"},
      {spec_json({{{"field", "estimator"}, {"values", {"kalman"}}}}), "'estimator'", "member 0"},
      {spec_json({{{"field", "seed"}, {"random", {{"distribution", "integer"}, {"min", 1}, {"max", 9}}}}}), "'members'", "is missing"},
      {spec_json({{{"field", "seed"}, {"random", {{"distribution", "gamma"}}}}}, {{"members", 4}}), "'axes[0].random.distribution'", "gamma"},
      {spec_json({{{"field", "payload_kg"}, {"random", {{"distribution", "uniform"}, {"min", 9}, {"max", 1}}}}}, {{"members", 4}}), "'axes[0].random.max'", "out of range"},
      {spec_json({{{"field", "payload_kg"}, {"values", {5, 6}}}, {{"field", "seed"}, {"random", {{"distribution", "integer"}, {"min", 1}, {"max", 9}}}}}, {{"members", 3}}), "'members'", "multiple"},
      {spec_json(grid, {{"members", 2}}), "'members'", "identical"},
      {spec_json(grid, {{"keep", {{"mode", "some"}}}}), "'keep.mode'", "some"},
      {spec_json(grid, {{"keep", {{"mode", "summary"}, {"every", 3}}}}), "'keep.every'", "not"},
      {spec_json(grid, {{"keep", {{"mode", "decimated"}, {"every", 0}}}}), "'keep.every'", "out of range"},
      {spec_json({{{"field", "name"}, {"values", {"x"}}}}), "'axes[0].field'", "cannot vary"},
      {spec_json({{{"field", "faults/friction_factor"}, {"values", {1}}}}), "'axes[0].field'", "'/' is not allowed"},
      {spec_json({{{"field", "plant_overrides.arm.x[9999]"}, {"values", {1}}}}), "'axes[0].field'", "must be in the base"},
      {spec_json({{{"field", "plant_overrides.arm.hydraulics.supply_pressure_pa"}, {"values", {-5}}}}), "supply_pressure_pa", "member 0"},
      // From the review: an overflowing range, a control character, a member's value named as its axis, a base field under base.
      {spec_json({{{"field", "faults.supply_pressure_factor"}, {"random", {{"distribution", "uniform"}, {"min", -1e308}, {"max", 1e308}}}}}, {{"members", 2}}),
       "'axes[0].random'", "not a finite number"},
      {spec_json({{{"field", std::string("plant_overrides.x\x01y")}, {"values", {1}}}}), "'axes[0].field'", "control character"},
      {spec_json({kShort, {{"field", "payload_kg"}, {"values", {5, 99}}}}), "'axes[1].values'", "member 1"},
      {spec_json({{{"field", "plant_overrides.integration.control_period_s"}, {"values", {0.02}}}}, {{"keep", {{"mode", "decimated"}, {"every", 10}}}}),
       "'keep'", "1 ms"},
  };
  for (const Case& c : cases) {
    const std::string msg = refusal(c.spec);
    EXPECT_NE(msg.find(c.field), std::string::npos) << c.spec.dump() << "\n -> " << msg;
    EXPECT_NE(msg.find(c.words), std::string::npos) << c.spec.dump() << "\n -> " << msg;
  }
  // A base refused by the experiment parser names its field under base.
  json inline_base = spec_json(grid);
  inline_base["base"] = json::parse(std::ifstream(kExperiments + "/swing_diarc_ls.json"));
  inline_base["base"].erase("controller");
  const std::string b = refusal(inline_base);
  EXPECT_NE(b.find("'base.controller'"), std::string::npos) << b;
  // Samples are not kept: a control period off the 1 ms grid is fine.
  EXPECT_EQ(refusal(spec_json({{{"field", "plant_overrides.integration.control_period_s"}, {"values", {0.002}}}})), "");
  // The server's form: the base must be inline.
  EXPECT_THROW(sweep::sweep_from_json(spec_json(grid), "spec", ""), FieldError);
}

TEST(SweepRun, MembersResumeAndTheTable) {
  TempDir d;
  const auto s = parse(spec_json({kShort, {{"field", "payload_kg"}, {"values", {5, 10, 15}}}}, {{"keep", {{"mode", "decimated"}, {"every", 10}}}}));
  sweep::prepare_dir(d.path, s);
  sweep::LocalOptions o;
  o.jobs = 2;
  const auto p1 = sweep::run_local(d.path, s, o);
  EXPECT_EQ(p1.total, 3);
  EXPECT_EQ(p1.done, 3);
  EXPECT_EQ(p1.skipped, 0);
  for (std::int64_t i = 0; i < 3; ++i) {
    const auto r = sweep::read_member_result(d.path, s, i);
    ASSERT_TRUE(r && r->done()) << i;
    EXPECT_EQ(r->sample_every, 10);
    EXPECT_TRUE(fs::exists(sweep::member_dir(d.path, s, i) / "samples.csv.gz"));
    EXPECT_TRUE(fs::exists(sweep::member_dir(d.path, s, i) / "summary.json"));
  }
  // Resume: a member whose result is gone runs again, the others are skipped.
  const json summary1 = json::parse(std::ifstream(sweep::member_dir(d.path, s, 1) / "summary.json"));
  fs::remove(sweep::member_dir(d.path, s, 1) / "result.json");
  const auto p2 = sweep::run_local(d.path, s, o);
  EXPECT_EQ(p2.skipped, 2);
  EXPECT_EQ(p2.done, 3);
  json summary2 = json::parse(std::ifstream(sweep::member_dir(d.path, s, 1) / "summary.json"));
  for (json* j : {const_cast<json*>(&summary1), &summary2}) j->erase("wall_time_s"), j->erase("realtime_factor");
  EXPECT_EQ(summary2, summary1);  // member 1 is a pure function of the spec and 1

  EXPECT_EQ(sweep::write_table(d.path, s), 3);
  std::ifstream t(d.path / "sweep.csv");
  std::string header, row;
  std::getline(t, header);
  EXPECT_EQ(header.rfind("index,duration_s,payload_kg,status,error,wall_s,", 0), 0u) << header;
  std::getline(t, row);
  std::getline(t, row);
  EXPECT_EQ(row.rfind("1,0.3,10,completed,,", 0), 0u) << row;

  // Another spec in the same directory is refused (resuming it would mix two sweeps).
  const auto other = parse(spec_json({kShort, {{"field", "payload_kg"}, {"values", {6}}}}));
  EXPECT_THROW(sweep::prepare_dir(d.path, other), std::runtime_error);
}

TEST(SweepRun, AStoppedMemberLeavesNothingThatLooksDone) {
  TempDir d;
  const auto s = parse(spec_json({kShort}));
  sweep::prepare_dir(d.path, s);
  const std::atomic<bool> stop{true};
  const auto r = sweep::run_member(d.path, s, 0, &stop);
  EXPECT_EQ(r.status, "stopped");
  EXPECT_FALSE(sweep::read_member_result(d.path, s, 0).has_value());
  EXPECT_FALSE(fs::exists(sweep::member_dir(d.path, s, 0) / "summary.json"));
}

TEST(SweepRun, AFailingMemberIsAnErrorResultAndRunsAgain) {
  TempDir d;
  // Validation off: member 1's payload is refused only when it runs (what an array task sees).
  const auto s = parse(spec_json({kShort, {{"field", "payload_kg"}, {"values", {5, -3}}}}), false);
  sweep::prepare_dir(d.path, s);
  const auto p = sweep::run_local(d.path, s, {});
  EXPECT_EQ(p.done, 1);
  EXPECT_EQ(p.failed, 1);
  const auto r = sweep::read_member_result(d.path, s, 1);
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, "error");
  EXPECT_NE(r->error.find("payload_kg"), std::string::npos) << r->error;
  const auto again = sweep::run_local(d.path, s, {});
  EXPECT_EQ(again.skipped, 1);
  EXPECT_EQ(again.failed, 1);
}

TEST(SweepRun, AMemberRunsInOneProcessAtATimeAndOnceIfListedTwice) {
  TempDir d;
  const auto s = parse(spec_json({kShort, {{"field", "payload_kg"}, {"values", {5, 10}}}}));
  sweep::prepare_dir(d.path, s);
  {
    const sweep::MemberLock held(d.path, s, 1);  // as another process running member 1
    ASSERT_TRUE(held.locked());
    EXPECT_TRUE(sweep::member_running(d.path, s, 1));
    EXPECT_FALSE(sweep::member_running(d.path, s, 0));
    EXPECT_EQ(sweep::sweep_status(d.path, s).running, 1);  // `sweep status` shows it running, not not_run
    EXPECT_EQ(sweep::run_member(d.path, s, 1).status, "busy");
    sweep::LocalOptions o;
    o.jobs = 2;
    o.indices = {0, 0, 1, 0};
    std::mutex m;
    std::vector<std::string> seen;  // on_member: each member that ran, once
    o.on_member = [&](const sweep::MemberResult& r) {
      std::lock_guard<std::mutex> l(m);
      seen.push_back(std::to_string(r.index) + " " + r.status);
    };
    const auto p = sweep::run_local(d.path, s, o);
    EXPECT_EQ(p.total, 2);
    EXPECT_EQ(p.done, 1);
    EXPECT_EQ(p.busy, 1);
    std::sort(seen.begin(), seen.end());
    EXPECT_EQ(seen, (std::vector<std::string>{"0 completed", "1 busy"}));
    EXPECT_FALSE(sweep::read_member_result(d.path, s, 1).has_value());
  }
  EXPECT_FALSE(sweep::member_running(d.path, s, 1));
  EXPECT_TRUE(sweep::run_member(d.path, s, 1).done());
}

TEST(SweepImport, IsIdempotentAndKeepsAxesAndSamples) {
  TempDir d;
  const auto s = parse(spec_json({kShort, {{"field", "payload_kg"}, {"values", {5, 10}}}}, {{"keep", {{"mode", "decimated"}, {"every", 10}}}}));
  sweep::prepare_dir(d.path, s);
  sweep::run_local(d.path, s, {});
  fs::create_directories(d.path / "db");
  db::RunStore store((d.path / "db" / "runs.db").string());
  const auto a = sweep::import_dir(d.path, s, store);
  EXPECT_EQ(a.imported, 2);
  EXPECT_EQ(a.already, 0);
  const auto b = sweep::import_dir(d.path, s, store);
  EXPECT_EQ(b.imported, 0);
  EXPECT_EQ(b.already, 2);
  db::RunFilter f;
  f.sweep = sweep::sweep_id(s);
  f.descending = false;
  const auto runs = store.list_runs(f);
  ASSERT_EQ(runs.size(), 2u);
  for (std::size_t i = 0; i < runs.size(); ++i) {
    const auto& r = runs[i];
    EXPECT_EQ(r.kind, "sweep");
    EXPECT_EQ(r.sweep_index, static_cast<std::int64_t>(i));
    EXPECT_EQ(r.sweep_axes["payload_kg"], i == 0 ? 5 : 10);
    EXPECT_EQ(r.sample_every, 10);
    // 0.3 s at 1 kHz: ticks 0, 10, ..., 300 -> 31 rows, at their true ticks.
    EXPECT_EQ(r.sample_count, 31);
    std::vector<std::int64_t> seqs;
    store.for_each_sample(r.id, 1, [&](std::int64_t seq, std::span<const double>) { seqs.push_back(seq); });
    ASSERT_EQ(seqs.size(), 31u);
    EXPECT_EQ(seqs[1], 10);
    EXPECT_EQ(seqs.back(), 300);
    const json summary = json::parse(std::ifstream(sweep::member_dir(d.path, s, i) / "summary.json"));
    EXPECT_EQ(r.summary, summary);
  }
  // A damaged member is counted and named; the others are imported (review: the first ended the import).
  {
    TempDir d2;
    sweep::prepare_dir(d2.path, s);
    sweep::run_local(d2.path, s, {});
    std::ofstream(sweep::member_dir(d2.path, s, 0) / "summary.json") << "garbage";
    fs::create_directories(d2.path / "db");
    db::RunStore other((d2.path / "db" / "runs.db").string());
    const auto c = sweep::import_dir(d2.path, s, other);
    EXPECT_EQ(c.imported, 1);
    EXPECT_EQ(c.failed, 1);
    ASSERT_EQ(c.errors.size(), 1u);
    EXPECT_NE(c.errors[0].find("000000/summary.json"), std::string::npos) << c.errors[0];
  }
  const auto rec = store.get_sweep(sweep::sweep_id(s));
  ASSERT_TRUE(rec);
  EXPECT_EQ(rec->members, 2);
  EXPECT_EQ(rec->axes, (std::vector<std::string>{"duration_s", "payload_kg"}));
}

}  // namespace
