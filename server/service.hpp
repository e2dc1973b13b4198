#pragma once
// The service behind the HTTP/WebSocket transport: a plain function from request to response
// (style example 9), so every endpoint is testable without sockets.
//   GET  /api/health                       liveness, version, schema version
//   GET  /api/openapi.json                 the OpenAPI 3.1 description (server/openapi.json)
//   GET  /api/rig, PATCH /api/rig          settings (what applies live, what at the next run) and live status
//   POST /api/runs                         start a real-time run (optional experiment JSON body)
//   POST /api/runs/{id}/stop
//   POST /api/experiments                  queue batch runs: {"experiment": {...}} or {"experiments": [...]}
//   GET  /api/runs?status=&controller=&estimator=&order=id|started_at&dir=asc|desc&limit=&offset=
//   GET  /api/runs/{id}                    config, status, summary, events
//   GET  /api/runs/{id}/samples?format=csv|json&every=N
//   DELETE /api/runs/{id}
//   GET  /api/trends?baseline=5&controller=&estimator=   health indicators across completed runs
//   anything else under /api: 404; other paths: static files under the web root.
// Errors are application/problem+json (RFC 9457) with the offending field: 400 malformed JSON,
// 422 wrong type or out of range, 404, 405, 409, 413 (body over 64 KiB), 401 (token). A bad
// request changes no state.

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "server/rig.hpp"

namespace hydroarm::server {

inline constexpr const char* kVersion = "0.1.0";

struct HttpRequest {
  std::string method;  // GET, POST, PATCH, DELETE, ...
  std::string target;  // path and query, as received
  std::string body;
  std::map<std::string, std::string> headers;  // lower-case names
};

struct HttpResponse {
  int status = 200;
  std::string content_type = "application/json";
  std::string body;
  std::vector<std::pair<std::string, std::string>> headers;
};

struct ServiceConfig {
  std::string db_path = "data/hydroarm.db";
  std::string web_root = "web";
  std::string experiment_path = "experiments/swing_diarc_ls.json";  // the rig's initial settings
  std::string api_token;            // empty: no token required
  std::size_t max_body_bytes = 64 * 1024;
  int batch_workers = 1;
  int store_every = 1;              // stored-sample decimation (1 = every control tick)
  double target_realtime_factor = 1.0;
};

class Service {
 public:
  explicit Service(const ServiceConfig& cfg);
  ~Service();  // stops the rig (run ends "stopped") and the batch workers, drains the store

  HttpResponse handle(const HttpRequest& req);
  Rig& rig() { return rig_; }
  int interrupted_at_start() const { return interrupted_; }
  // Blocks until queued batch experiments have finished (tests).
  void wait_batches();
  // Blocks until the store has written everything queued so far (the writer is asynchronous).
  void flush_store() { writer_.flush(); }

 private:
  HttpResponse route(const HttpRequest& req);
  HttpResponse get_rig();
  HttpResponse patch_rig(const std::string& body);
  HttpResponse start_run(const std::string& body);
  HttpResponse post_experiments(const std::string& body);
  HttpResponse list_runs(const std::map<std::string, std::string>& query);
  HttpResponse get_run(std::int64_t id);
  db::RunRecord with_store_error(db::RunRecord r);
  HttpResponse trends(const std::map<std::string, std::string>& query);
  HttpResponse get_samples(std::int64_t id, const std::map<std::string, std::string>& query);
  HttpResponse static_file(const std::string& path);
  void batch_worker();

  ServiceConfig cfg_;
  std::mutex store_m_;
  db::RunStore store_;      // opened (WAL, schema) before the writer thread opens its own connection
  db::StoreWriter writer_;
  int interrupted_ = 0;
  Rig rig_;
  std::mutex settings_m_;
  control::Experiment settings_;
  // Batch pool.
  std::mutex batch_m_;
  std::condition_variable batch_cv_, batch_idle_cv_;
  std::deque<std::pair<std::int64_t, control::Experiment>> batch_q_;
  int batch_running_ = 0;
  bool batch_stop_ = false;
  std::vector<std::thread> workers_;
};

// The OpenAPI 3.1 document (server/openapi.json, compiled in).
const char* openapi_json_text();

// Problem details (RFC 9457) as a response.
HttpResponse problem(int status, const std::string& title, const std::string& detail, const std::string& field = "");

}  // namespace hydroarm::server
