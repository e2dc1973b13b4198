// The server's sweeps (issue 14) through Service::handle: POST /api/sweeps runs the members on the
// local executor and imports each into the store; GET /api/sweeps(/{id}) and the runs' sweep
// fields and filter; strict bodies and bounds (422 naming the field); one active sweep (429);
// DELETE cancels; the same spec again resumes; the server's stop leaves a resumable sweep;
// sweep_progress messages for the stream.

#include <gtest/gtest.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <set>
#include <vector>
#include <thread>

#include "service_test.hpp"

namespace hydroarm {
namespace {

class SweepServiceTest : public ServiceTest {
 protected:
  // A sweep of `seeds` members (one grid axis over the seed) of the shipped experiment, each
  // `duration_s` of simulated time.
  static json spec(int seeds, double duration_s, const std::string& name = "seeds") {
    json base = json::parse(std::ifstream(std::string(HYDROARM_SOURCE_DIR) + "/experiments/swing_diarc_ls.json"));
    base["duration_s"] = duration_s;
    base["events"] = json::array();  // timed events past a short duration would be refused
    json values = json::array();
    for (int k = 1; k <= seeds; ++k) values.push_back(k);
    return {{"name", name}, {"base", base}, {"axes", json::array({{{"field", "seed"}, {"values", values}}})}};
  }
  static json grid4() {
    json s = spec(1, 1.0, "grid4");
    s["axes"] = json::array({{{"field", "payload_kg"}, {"values", {10.0, 20.0}}}, {{"field", "estimator"}, {"values", {"ls", "gradient"}}}});
    return s;
  }
  // Polls GET /api/sweeps/{id} until at least n members are done (a bounded wait).
  void wait_done(server::Service& s, const std::string& id, std::int64_t n) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (body(call(s, "GET", "/api/sweeps/" + id))["done"].get<std::int64_t>() < n) {
      ASSERT_LT(std::chrono::steady_clock::now(), deadline) << "sweep " << id << ": fewer than " << n << " members done in 60 s";
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
  }
  HttpResponse post(server::Service& s, const json& body) { return call(s, "POST", "/api/sweeps", body.dump()); }
  void expect_422(server::Service& s, const json& b, const std::string& field) {
    const auto r = post(s, b);
    EXPECT_EQ(r.status, 422) << b.dump().substr(0, 300) << " -> " << r.body;
    EXPECT_EQ(body(r).value("field", ""), field) << r.body;
  }
};

TEST_F(SweepServiceTest, RunsImportsListsAndFiltersAndResumes) {
  server::Service s(cfg);
  const auto r = post(s, {{"spec", grid4()}});
  ASSERT_EQ(r.status, 202) << r.body;
  const json a = body(r);
  const std::string id = a["id"];
  EXPECT_EQ(id.size(), 16u);
  EXPECT_EQ(a["members"], 4);
  EXPECT_EQ(a["executor"], "local");
  EXPECT_EQ(a["status_url"], "/api/sweeps/" + id);
  s.wait_sweeps();

  const json d = body(call(s, "GET", "/api/sweeps/" + id));
  EXPECT_EQ(d["state"], "done") << d.dump();
  EXPECT_EQ(d["done"], 4);
  EXPECT_EQ(d["failed"], 0);
  EXPECT_EQ(d["total"], 4);
  EXPECT_EQ(d["axes"], json({"payload_kg", "estimator"}));
  ASSERT_EQ(d["rows"].size(), 4u);
  std::set<std::int64_t> indices;
  for (const auto& m : d["rows"]) {
    indices.insert(m["index"].get<std::int64_t>());
    EXPECT_TRUE(m["figures"].contains("rms_error_mm[0]")) << m.dump();
    EXPECT_TRUE(m["axes"].contains("payload_kg"));
  }
  EXPECT_EQ(indices, (std::set<std::int64_t>{0, 1, 2, 3}));
  // Member 1: the first axis varies slowest (payload 10, estimator gradient).
  EXPECT_EQ(d["rows"][1]["axes"], json({{"payload_kg", 10.0}, {"estimator", "gradient"}}));
  EXPECT_NE(std::find(d["figures"].begin(), d["figures"].end(), "payload_error_pct"), d["figures"].end());
  EXPECT_EQ(body(call(s, "GET", "/api/sweeps/" + id + "?limit=2&offset=3"))["rows"].size(), 1u);

  const json list = body(call(s, "GET", "/api/sweeps"));
  ASSERT_EQ(list["sweeps"].size(), 1u);
  EXPECT_EQ(list["sweeps"][0]["id"], id);
  EXPECT_EQ(list["sweeps"][0]["state"], "done");
  EXPECT_TRUE(list["active"].is_null());

  const json runs = body(call(s, "GET", "/api/runs?sweep=" + id + "&limit=100"));
  EXPECT_EQ(runs["total"], 4);
  for (const auto& run : runs["runs"]) {
    EXPECT_EQ(run["kind"], "sweep");
    EXPECT_EQ(run["sweep"]["id"], id);
    EXPECT_TRUE(run["sweep"]["axes"].contains("estimator"));
  }
  const json one = body(call(s, "GET", "/api/runs/" + std::to_string(runs["runs"][0]["id"].get<std::int64_t>())));
  EXPECT_EQ(one["sweep"]["id"], id);
  // A run that is no sweep member has "sweep": null (the rig's run).
  ASSERT_EQ(call(s, "POST", "/api/experiments", json{{"experiment", spec(1, 0.5)["base"]}}.dump()).status, 202);
  s.wait_batches();
  s.flush_store();
  const json all = body(call(s, "GET", "/api/runs?limit=100"));
  EXPECT_EQ(all["total"], 5);
  int members = 0;
  for (const auto& run : all["runs"]) members += run["sweep"].is_null() ? 0 : 1;
  EXPECT_EQ(members, 4);

  // The same spec again: the same id; done members are skipped and not imported twice.
  const auto again = post(s, {{"spec", grid4()}});
  ASSERT_EQ(again.status, 202) << again.body;
  EXPECT_EQ(body(again)["id"], id);
  s.wait_sweeps();
  EXPECT_EQ(body(call(s, "GET", "/api/runs?sweep=" + id))["total"], 4);
  EXPECT_EQ(body(call(s, "GET", "/api/sweeps/" + id))["state"], "done");

  // The stream's progress: the final message (each sweep's once, then nothing until a change).
  const auto msgs = s.drain_sweep_progress();
  ASSERT_EQ(msgs.size(), 1u);
  EXPECT_EQ(msgs[0]["type"], "sweep_progress");
  EXPECT_EQ(msgs[0]["id"], id);
  EXPECT_EQ(msgs[0]["state"], "done");
  EXPECT_EQ(msgs[0]["done"], 4);
  EXPECT_EQ(msgs[0]["total"], 4);
  EXPECT_TRUE(s.drain_sweep_progress().empty());
}

TEST_F(SweepServiceTest, BadRequestsNameTheFieldAndStartNothing) {
  cfg.max_sweep_seconds = 10.0;
  server::Service s(cfg);
  expect_422(s, {{"spec", grid4()}, {"bogus", 1}}, "bogus");
  expect_422(s, {{"specs", grid4()}}, "specs");
  expect_422(s, json::object(), "spec");
  expect_422(s, {{"spec", grid4()}, {"executor", "pbs"}}, "executor");
  expect_422(s, {{"spec", grid4()}, {"slurm", {{"partition", "x"}}}}, "slurm");
  expect_422(s, {{"spec", grid4()}, {"executor", "slurm"}, {"slurm", {{"nodes", 2}}}}, "slurm.nodes");
  expect_422(s, {{"spec", grid4()}, {"executor", "slurm"}, {"slurm", {{"max_parallel", -1}}}}, "slurm.max_parallel");
  json bad = grid4();
  bad["axes"][0]["field"] = "no_such_field";
  expect_422(s, {{"spec", bad}}, "spec.axes[0].field");
  bad = grid4();
  bad["base"] = "experiments/swing_diarc_ls.json";  // a path: only hydroarm-sim reads files
  expect_422(s, {{"spec", bad}}, "spec.base");
  bad = grid4();
  bad["axes"][0]["values"] = {10.0, 1e6};  // read by the experiment parser: payload out of range
  {
    const auto r = post(s, {{"spec", bad}});
    EXPECT_EQ(r.status, 422) << r.body;
    EXPECT_NE(body(r)["detail"].get<std::string>().find("payload_kg"), std::string::npos) << r.body;
    EXPECT_EQ(body(r)["field"], "spec.axes[0].values");  // the axis whose value the member refused (review)
  }
  bad = grid4();
  bad["base"].erase("controller");  // the base's own field, named under spec.base
  expect_422(s, {{"spec", bad}}, "spec.base.controller");
  // Kept samples off the 1 ms grid: refused at the POST, as hydroarm-sim refuses the spec (the
  // server once accepted it and every member failed at run time).
  bad = grid4();
  bad["axes"] = json::array({{{"field", "plant_overrides.integration.control_period_s"}, {"values", {0.02}}}});
  bad["keep"] = {{"mode", "decimated"}, {"every", 10}};
  expect_422(s, {{"spec", bad}}, "spec.keep");
  // Options no #SBATCH line may carry: 422s naming them, before any directory (review: a 503 after one).
  expect_422(s, {{"spec", grid4()}, {"executor", "slurm"}, {"slurm", {{"partition", "a\n#SBATCH --x"}}}}, "slurm.partition");
  expect_422(s, {{"spec", grid4()}, {"executor", "slurm"}, {"slurm", {{"time", "$(id)"}}}}, "slurm.time");
  // Bounds: at most 10000 members; at most max_sweep_seconds of simulated time.
  {
    json big = spec(1, 1.0, "big");
    json v = json::array();
    for (int k = 0; k < 101; ++k) v.push_back(k + 1);
    big["axes"] = json::array({{{"field", "seed"}, {"values", v}}, {{"field", "payload_kg"}, {"values", v}}});
    const auto r = post(s, {{"spec", big}});
    EXPECT_EQ(r.status, 422) << r.body;
    EXPECT_EQ(body(r)["field"], "spec.members");
    EXPECT_NE(body(r)["detail"].get<std::string>().find("10201"), std::string::npos) << r.body;
  }
  {
    const auto r = post(s, {{"spec", spec(11, 1.0)}});  // 11 s > 10 s
    EXPECT_EQ(r.status, 422) << r.body;
    EXPECT_EQ(body(r)["field"], "spec.members");
    EXPECT_NE(body(r)["detail"].get<std::string>().find("--max-sweep-seconds"), std::string::npos);
  }
  {
    json d = spec(1, 1.0, "durations");  // 2 members of 1 s by the base, but an axis sets 1 s and 20 s
    d["axes"] = json::array({{{"field", "duration_s"}, {"values", {1.0, 20.0}}}});
    const auto r = post(s, {{"spec", d}});
    EXPECT_EQ(r.status, 422) << r.body;
    EXPECT_NE(body(r)["detail"].get<std::string>().find("add up to 21 s"), std::string::npos) << r.body;
  }
  // Ids: 16 lowercase hex digits, checked before anything is looked up.
  EXPECT_EQ(call(s, "GET", "/api/sweeps/xyz").status, 404);
  EXPECT_EQ(call(s, "GET", "/api/sweeps/0123456789ABCDEF").status, 404);
  EXPECT_EQ(call(s, "GET", "/api/sweeps/0123456789abcdef").status, 404);
  EXPECT_EQ(call(s, "DELETE", "/api/sweeps/0123456789abcdef").status, 404);
  EXPECT_EQ(call(s, "GET", "/api/runs?sweep=../etc").status, 422);
  EXPECT_EQ(body(call(s, "GET", "/api/runs?sweep=zz"))["field"], "sweep");
  EXPECT_EQ(call(s, "GET", "/api/sweeps/0123456789abcdef?limit=1001").status, 422);  // a page is at most 1000 rows
  EXPECT_EQ(body(call(s, "GET", "/api/sweeps"))["sweeps"].size(), 0u);  // nothing was started
  // The sweeps' directory is made at start-up; no sweep's directory in it.
  EXPECT_TRUE(std::filesystem::is_directory(dir / "data" / "sweeps"));
  EXPECT_TRUE(std::filesystem::is_empty(dir / "data" / "sweeps"));
}

TEST_F(SweepServiceTest, OneActiveSweepAndDeleteCancelsAndTheSameSpecResumes) {
  server::Service s(cfg);
  const json long_spec = spec(40, 3.0, "long");
  const auto r = post(s, {{"spec", long_spec}});
  ASSERT_EQ(r.status, 202) << r.body;
  const std::string id = body(r)["id"];
  // A second sweep while one is active: 429 naming the active one, with Retry-After.
  const auto second = post(s, {{"spec", grid4()}});
  EXPECT_EQ(second.status, 429) << second.body;
  EXPECT_NE(body(second)["detail"].get<std::string>().find(id), std::string::npos) << second.body;
  bool retry_after = false;
  for (const auto& [k, v] : second.headers) retry_after = retry_after || k == "Retry-After";
  EXPECT_TRUE(retry_after);
  EXPECT_EQ(body(call(s, "GET", "/api/sweeps"))["active"], id);
  wait_done(s, id, 2);

  const auto del = call(s, "DELETE", "/api/sweeps/" + id);
  EXPECT_EQ(del.status, 202) << del.body;
  s.wait_sweeps();
  const json d = body(call(s, "GET", "/api/sweeps/" + id));
  EXPECT_EQ(d["state"], "cancelled");
  const std::int64_t done = d["done"];
  EXPECT_GE(done, 2);
  EXPECT_LT(done, 40);
  EXPECT_EQ(body(call(s, "GET", "/api/runs?sweep=" + id))["total"], done);  // each done member imported as it ended
  EXPECT_EQ(call(s, "DELETE", "/api/sweeps/" + id).status, 409);  // not active

  // The same spec again: resumes (what was done is not run or imported again) and completes.
  ASSERT_EQ(post(s, {{"spec", long_spec}}).status, 202);
  s.wait_sweeps();
  const json after = body(call(s, "GET", "/api/sweeps/" + id));
  EXPECT_EQ(after["state"], "done") << after.dump().substr(0, 400);
  EXPECT_EQ(after["done"], 40);
  EXPECT_EQ(body(call(s, "GET", "/api/runs?sweep=" + id))["total"], 40);
}

TEST_F(SweepServiceTest, ProgressMessagesAreThrottledAndTheFinalOneAlwaysComes) {
  server::Service s(cfg);
  const auto r = post(s, {{"spec", spec(40, 3.0, "progress")}});
  ASSERT_EQ(r.status, 202) << r.body;
  const std::string id = body(r)["id"];
  using clock = std::chrono::steady_clock;
  std::vector<std::pair<clock::time_point, json>> got;
  const auto deadline = clock::now() + std::chrono::seconds(120);
  while (got.empty() || got.back().second["state"] == "running") {  // the broadcaster drains at 200 Hz
    ASSERT_LT(clock::now(), deadline);
    for (auto& m : s.drain_sweep_progress()) got.emplace_back(clock::now(), std::move(m));
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  ASSERT_GE(got.size(), 2u);  // progress while it ran, then the end
  EXPECT_EQ(got.back().second, json({{"type", "sweep_progress"}, {"id", id}, {"state", "done"}, {"done", 40},
                                     {"failed", 0}, {"total", 40}, {"eta_s", nullptr}}));
  std::int64_t last_done = -1;
  for (std::size_t k = 0; k < got.size(); ++k) {
    EXPECT_GE(got[k].second["done"].get<std::int64_t>(), last_done);  // counts never go back
    last_done = got[k].second["done"];
    if (k > 0 && got[k].second["state"] == "running") {  // at most 2 per second (stamped just after each drain)
      EXPECT_GE(got[k].first - got[k - 1].first, std::chrono::milliseconds(490));
    }
  }
}

TEST_F(SweepServiceTest, TheServerStopsAnActiveSweepResumably) {
  std::string id;
  const json long_spec = spec(30, 3.0, "stopped");
  {
    server::Service s(cfg);
    const auto r = post(s, {{"spec", long_spec}});
    ASSERT_EQ(r.status, 202) << r.body;
    id = body(r)["id"];
    wait_done(s, id, 2);
  }  // ~Service stops it: no new member starts, the running one leaves no files
  server::Service s(cfg);
  const json d = body(call(s, "GET", "/api/sweeps/" + id));
  EXPECT_EQ(d["state"], "stored");  // not run by this process
  EXPECT_GE(d["done"].get<std::int64_t>(), 2);
  EXPECT_LT(d["done"].get<std::int64_t>(), 30);
  ASSERT_EQ(post(s, {{"spec", long_spec}}).status, 202);
  s.wait_sweeps();
  EXPECT_EQ(body(call(s, "GET", "/api/sweeps/" + id))["done"], 30);
  EXPECT_EQ(body(call(s, "GET", "/api/runs?sweep=" + id))["total"], 30);
}

TEST_F(SweepServiceTest, SlurmWithoutSbatchIsRefusedNamingTheExecutor) {
  const std::string path = std::getenv("PATH") ? std::getenv("PATH") : "";
  ::setenv("PATH", (dir / "empty-path").c_str(), 1);  // no sbatch on it
  server::Service s(cfg);
  const auto r = post(s, {{"spec", grid4()}, {"executor", "slurm"}});
  ::setenv("PATH", path.c_str(), 1);
  EXPECT_EQ(r.status, 503) << r.body;
  EXPECT_EQ(body(r)["field"], "executor");
  EXPECT_NE(body(r)["detail"].get<std::string>().find("sbatch"), std::string::npos);
  EXPECT_TRUE(body(call(s, "GET", "/api/sweeps"))["active"].is_null());
  // With sbatch on PATH but no cluster (or no Slurm executor in the build) the submission fails:
  // a 503 naming executor, nothing active, no sweep in the store.
  if (std::system("command -v sbatch > /dev/null 2>&1") == 0) {
    const auto failed = post(s, {{"spec", grid4()}, {"executor", "slurm"}, {"slurm", {{"partition", "debug"}, {"max_parallel", 2}}}});
    EXPECT_EQ(failed.status, 503) << failed.body;
    EXPECT_EQ(body(failed)["field"], "executor");
    EXPECT_TRUE(body(call(s, "GET", "/api/sweeps"))["sweeps"].empty());
  }
}

}  // namespace
}  // namespace hydroarm
