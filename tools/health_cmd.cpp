#include "tools/health_cmd.hpp"

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <mutex>
#include <stdexcept>
#include <thread>

#include "db/run_store.hpp"
#include "health/report.hpp"
#include "run/closed_loop.hpp"
#include "run/health_scenario.hpp"
#include "run/runner.hpp"
#include "control/registry.hpp"

namespace hydroarm::tools {

namespace {

// Keeps every `every`-th sample of a run in memory (the store gets them at the run's end).
class DecimatedRows : public run::SampleSink {
 public:
  explicit DecimatedRows(int every) : every_(every < 1 ? 1 : every) {}
  bool sample(std::int64_t seq, const std::vector<double>& row) override {
    if (seq % every_ == 0) rows_.insert(rows_.end(), row.begin(), row.end());
    return true;
  }
  std::vector<double> rows_;

 private:
  int every_;
};

}  // namespace

std::vector<std::int64_t> health_run(const HealthRunOptions& o, const std::atomic<bool>& stop) {
  const run::HealthScenario sc = run::load_scenario_file(o.scenario);
  const int jobs = o.jobs > 0 ? o.jobs : std::max(1u, std::thread::hardware_concurrency());
  db::RunStore store(o.db);
  std::mutex store_m, out_m;
  // Runs are created in scenario order first, so their ids follow the run index (a series is in id order).
  std::vector<std::int64_t> ids(sc.runs);
  for (int k = 1; k <= sc.runs; ++k) {
    const run::Experiment e = run::scenario_run(sc, k);
    ids[k - 1] = store.create_run("batch", run::to_json(e), run::sample_columns(e), o.store_every,
                                  control::effective_estimator(e.controller, e.estimator));
  }
  std::atomic<int> next{1}, done{0};
  std::vector<char> finished(sc.runs, 0);  // per run: stored its end (under store_m)
  std::string failure;
  auto worker = [&] {
    for (int k = next++; k <= sc.runs && !stop.load(); k = next++) {
      const run::Experiment e = run::scenario_run(sc, k);
      std::string status = "error", error;
      nlohmann::json summary = nullptr;
      DecimatedRows rows(o.store_every);
      try {
        run::ClosedLoop loop(e, o.scenario + " run " + std::to_string(k));
        run::StopFlag flag(stop);
        const run::Pacing fast;
        run::Runner runner(loop, {&rows}, fast, &flag);
        const run::RunResult r = runner.run();
        status = r.status == "stopped" ? "interrupted" : r.status;
        error = r.error;
        summary = nlohmann::json::parse(r.summary.dump());
      } catch (const std::exception& x) {
        error = x.what();
      }
      {
        std::lock_guard<std::mutex> l(store_m);
        if (!rows.rows_.empty()) store.append_samples(ids[k - 1], 0, rows.rows_);
        store.finish_run(ids[k - 1], status, summary, error);
        finished[k - 1] = 1;
      }
      const int d = ++done;
      std::lock_guard<std::mutex> l(out_m);
      if (status != "completed" && failure.empty()) failure = "run " + std::to_string(k) + ": " + status + " " + error;
      if (o.progress) std::cerr << "\rhealth: " << sc.name << " " << d << "/" << sc.runs << std::flush;
    }
  };
  std::vector<std::thread> pool;
  for (int j = 0; j < jobs; ++j) pool.emplace_back(worker);
  for (auto& t : pool) t.join();
  if (o.progress) std::cerr << "\n";
  // Runs an interrupt kept from starting end too (not left "running" for a server to misreport).
  for (int k = 1; k <= sc.runs; ++k)
    if (!finished[k - 1]) store.finish_run(ids[k - 1], "interrupted", nullptr, "hydroarm-sim health run was interrupted before this run ended");
  if (stop.load()) throw std::runtime_error("interrupted after " + std::to_string(done.load()) + " of " + std::to_string(sc.runs) + " runs");
  if (!failure.empty()) throw std::runtime_error(failure);
  return ids;
}

void health_expand(const std::string& scenario, const std::string& out_dir) {
  const run::HealthScenario sc = run::load_scenario_file(scenario);
  std::filesystem::create_directories(out_dir);
  for (int k = 1; k <= sc.runs; ++k) {
    char name[32];
    std::snprintf(name, sizeof name, "run_%04d.json", k);
    std::ofstream f(std::filesystem::path(out_dir) / name);
    f << run::to_json(run::scenario_run(sc, k)).dump(2) << "\n";
    if (!f) throw std::runtime_error("cannot write " + (std::filesystem::path(out_dir) / name).string());
  }
}

nlohmann::json health_report_of_store(const std::string& db, const std::string& series, std::int64_t upto_run) {
  db::RunStore store(db);
  db::RunFilter f;
  f.descending = false;
  f.limit = 1000000;
  f.exclude_sweeps = true;  // as GET /api/health-report: sweep members are studies, not health checks
  std::vector<health::RunInput> runs;
  for (auto& r : store.list_runs(f))
    if (upto_run <= 0 || r.id <= upto_run) runs.push_back({r.id, r.status, r.started_at, std::move(r.config), std::move(r.summary)});
  std::vector<std::string> problems;
  const health::HealthUserSettings user = health::stored_user_settings(store.setting("health"), problems);
  for (const auto& p : problems) std::cerr << "hydroarm-sim: " << db << ": " << p << "\n";
  return health::health_report(runs, user, health::default_health_settings(), series);
}

}  // namespace hydroarm::tools
