#pragma once
// The service behind the HTTP/WebSocket transport: a plain function from request to response
// (style example 9), so every endpoint is testable without sockets.
//   GET  /api/health                       liveness, version, schema version
//   GET  /api/openapi.json                 the OpenAPI 3.1 description (server/openapi.json)
//   GET  /api/rig, PATCH /api/rig          settings (what applies live, what at the next run) and live status
//   POST /api/runs                         start a real-time run (optional experiment JSON body)
//   POST /api/runs/{id}/stop               the real-time run, or a batch run (queued or running)
//   GET  /api/experiments                  the batch queue: queued and running runs, queued seconds, limit
//   POST /api/experiments                  queue batch runs: {"experiment": {...}} or {"experiments": [...]}
//   DELETE /api/experiments                cancel the batch queue (queued runs end "stopped", running ones stop)
//   GET  /api/runs?status=&controller=&estimator=&order=id|started_at&dir=asc|desc&limit=&offset=
//   GET  /api/runs/{id}                    config, status, summary, events
//   GET  /api/runs/{id}/samples?format=csv|json&every=N
//   DELETE /api/runs/{id}
//   GET  /api/trends?baseline=5&controller=&estimator=   health indicators across completed runs
//   GET  /api/health-report?series=KEY     per component status, evidence, prognosis (health/)
//   GET/PATCH /api/health-settings         baselines marked healthy, maintenance thresholds
//   POST /api/sweeps                       start a parameter sweep (issue 14): {"spec": {...}, "executor": "local"|"slurm"}
//   GET  /api/sweeps, GET /api/sweeps/{sweep_id}?limit=&offset=   sweeps, one with its members' table
//   DELETE /api/sweeps/{sweep_id}          cancel the active sweep
//   GET  /metrics                          Prometheus metrics (text exposition 0.0.4; server/metrics.hpp)
//   anything else under /api: 404 (405 with Allow for another method); other paths: static files
//   under the web root. HEAD is GET without the body (the transport drops it). The table of
//   these routes: Service::routes() (routes.hpp; service.cpp), the same paths as openapi.json.
// Errors are application/problem+json (RFC 9457) with the offending field: 400 malformed JSON,
// 422 wrong type or out of range, 404, 405, 409, 413 (body over 64 KiB), 401 (token), 403 (a
// foreign Origin), 415 (a body that is not application/json), 429 (batch queue full, a sweep active), 500 (an
// unexpected exception: logged, the server goes on). A bad request changes no state.

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "server/http_types.hpp"
#include "server/metrics.hpp"
#include "server/problem.hpp"
#include "server/rig.hpp"

namespace hydroarm::sweep {
struct SlurmOptions;
}

namespace hydroarm::server {

class RouteTable;

inline constexpr const char* kVersion = "0.1.0";
inline constexpr std::size_t kSweepIdDigits = 16;  // sweep::sweep_id: 16 hex digits

struct ServiceConfig {
  std::string db_path = "data/hydroarm.db";
  std::string web_root = "web";
  std::string experiment_path = "experiments/swing_diarc_ls.json";  // the rig's initial settings
  std::string api_token;            // empty: no token required
  // Origins (scheme://host[:port]) besides the server's own that may send state-changing
  // requests from a browser (CSRF: a page elsewhere must not drive the rig).
  std::vector<std::string> allowed_origins;
  // Bound to a loopback address: only loopback names may appear in Host (DNS rebinding: a page
  // of evil.example whose name is made to resolve to 127.0.0.1 would otherwise be "same origin").
  bool loopback_hosts_only = false;
  // Batch work accepted but not done (queued + running experiments' duration_s) is bounded:
  // each simulated second stores ~1000 samples (~0.4 MB) and costs ~20 ms of a core.
  double max_queued_experiment_s = 3600.0;
  std::size_t max_body_bytes = 64 * 1024;
  int batch_workers = 1;
  int store_every = 1;              // stored-sample decimation (1 = every control tick)
  double target_realtime_factor = 1.0;
  // Sweeps (service_sweeps.cpp): a sweep's directory is <sweep_dir>/<id> (empty: <db dir>/sweeps);
  // a sweep's simulated time (members x duration_s) is bounded like the batch queue's.
  std::string sweep_dir;
  double max_sweep_seconds = 1e6;
  // hydroarm-sim as the Slurm nodes run it (empty: found next to this executable).
  std::string sim_executable;
};

struct SweepJob;  // a sweep this process runs or ran (service_sweeps.cpp)

class Service {
 public:
  explicit Service(const ServiceConfig& cfg);
  ~Service();  // ends the rig's run and the batch runs "interrupted" (the server stopped), drains the store

  HttpResponse handle(const HttpRequest& req);
  Rig& rig() { return rig_; }
  // The columns the rig's next run will have (run::sample_columns of the next-run settings).
  std::vector<std::string> next_run_columns();
  const ServiceConfig& config() const { return cfg_; }
  int interrupted_at_start() const { return interrupted_; }
  // Blocks until queued batch experiments have finished (tests).
  void wait_batches();
  // Blocks until no sweep is active (tests).
  void wait_sweeps();
  // The sweep_progress messages due now for the JSON WebSocket clients: at most 2 per second per
  // sweep (the latest counts, coalesced), the final one always (the transport's broadcaster).
  std::vector<nlohmann::json> drain_sweep_progress();
  // Blocks until the store has written everything queued so far (the writer is asynchronous).
  void flush_store() { writer_.flush(); }
  // The route table (one for every Service; its handlers take the Service they run on).
  static const RouteTable& routes();
  // The metrics GET /metrics serves; the transport counts its WebSocket clients and frames here.
  Metrics& metrics() { return metrics_; }

 private:
  HttpResponse answer(const HttpRequest& req);   // handle() without the metrics
  HttpResponse checked(const HttpRequest& req);  // handle() without the last line of defence
  HttpResponse route(const HttpRequest& req);  // the route table's match, or its 404/405
  HttpResponse get_metrics();
  // Rig (service_rig.cpp).
  HttpResponse get_rig();
  HttpResponse get_plant();
  HttpResponse patch_rig(const std::string& body);
  HttpResponse start_run(const std::string& body);
  HttpResponse stop_run(std::int64_t id);  // the real-time run or a batch run
  // Batch pool (service_batch.cpp).
  HttpResponse post_experiments(const std::string& body);
  HttpResponse get_experiments();
  HttpResponse cancel_experiments();
  // Ends a queued batch run that never started (batch_m_ held).
  void finish_unstarted(std::int64_t id);
  // Whether a batch run is queued or running (batch_m_ not held).
  bool batch_has(std::int64_t id);
  // Stops a running batch run or ends a queued one; false if it is neither.
  bool stop_batch_run(std::int64_t id);
  void batch_worker();
  // Runs, samples, replay files, trends (service_runs.cpp).
  HttpResponse delete_run(std::int64_t id);
  HttpResponse list_runs(const Query& query);
  HttpResponse get_run(std::int64_t id);
  HttpResponse get_run_experiment(std::int64_t id);  // a file that replays the run
  db::RunRecord with_store_error(db::RunRecord r);
  HttpResponse trends(const Query& query);
  // Health monitoring (health/report.hpp): the report, and the user's baselines and thresholds
  // (a settings document in the store, changed by an RFC 7386 merge patch).
  HttpResponse health_report(const Query& query);
  HttpResponse get_health_settings();
  HttpResponse patch_health_settings(const std::string& body);
  HttpResponse get_samples(std::int64_t id, const Query& query);
  // The run as an MCAP file (interop::RunMcap), streamed; 409 while it runs.
  HttpResponse export_mcap(std::int64_t id);
  // Sweeps (service_sweeps.cpp).
  HttpResponse post_sweep(const std::string& body);
  HttpResponse list_sweeps();
  HttpResponse get_sweep(const std::string& id, const Query& query);
  HttpResponse cancel_sweep(const std::string& id);
  // The sweep's directory, its store record and (Slurm) its submission; a problem if refused.
  std::optional<HttpResponse> start_sweep_files(SweepJob& job, const sweep::SlurmOptions& slurm);
  void run_sweep_local(const std::shared_ptr<SweepJob>& job);
  void poll_sweep_slurm(const std::shared_ptr<SweepJob>& job);
  void sweep_member_ended(SweepJob& job, bool done, bool failed);  // progress (sweep_m_ not held)
  void sweep_finished(SweepJob& job);
  void stop_sweeps();  // the destructor: active sweeps stop, their running members leave no files
  // Static files under the web root (static_files.cpp).
  HttpResponse static_file(const std::string& path);

  ServiceConfig cfg_;
  Metrics metrics_;         // before the writer: its commits report here until it stops
  std::mutex store_m_;
  db::RunStore store_;      // opened (WAL, schema) before the writer thread opens its own connection
  db::StoreWriter writer_;
  int interrupted_ = 0;
  Rig rig_;
  std::mutex settings_m_;
  run::Experiment settings_;
  // Batch pool.
  std::mutex batch_m_;
  std::condition_variable batch_cv_, batch_idle_cv_;
  std::deque<std::pair<std::int64_t, run::Experiment>> batch_q_;
  std::map<std::int64_t, double> batch_active_;  // running batch runs and their duration_s
  std::set<std::int64_t> batch_cancel_;          // running batch runs asked to stop
  int batch_running_ = 0;
  bool batch_stop_ = false;
  std::vector<std::thread> workers_;
  // Sweeps: at most one active; the jobs this process ran kept for their state (bounded).
  std::mutex sweep_m_;
  std::condition_variable sweep_cv_;
  std::shared_ptr<SweepJob> sweep_active_;
  std::map<std::string, std::shared_ptr<SweepJob>> sweep_jobs_;
  std::thread sweep_thread_;
};

// The OpenAPI 3.1 document (server/openapi.json, compiled in).
const char* openapi_json_text();

}  // namespace hydroarm::server
