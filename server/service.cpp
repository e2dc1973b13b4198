// The service: construction, the request guards (handle: the catch-all; checked: Host, body
// size, content type, Origin, token) and the route table. The handlers: service_rig.cpp,
// service_runs.cpp, service_batch.cpp, static_files.cpp.
#include "server/service.hpp"

#include <algorithm>
#include <cctype>
#include <chrono>
#include <filesystem>

#include <spdlog/spdlog.h>

#include "control/registry.hpp"
#include "model/json_fields.hpp"
#include "server/rig_patch.hpp"
#include "server/routes.hpp"

namespace hydroarm::server {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

const std::string* header(const HttpRequest& req, const char* name) {
  auto it = req.headers.find(name);
  return it == req.headers.end() ? nullptr : &it->second;
}

// Compares in time that depends on the token's length only, not on where the first
// difference is (a timing side channel would let a client guess the token byte by byte).
bool constant_time_equal(std::string_view given, std::string_view token) {
  unsigned char diff = given.size() != token.size();
  for (std::size_t i = 0; i < token.size(); ++i)
    diff |= static_cast<unsigned char>((i < given.size() ? given[i] : 0) ^ token[i]);
  return diff == 0;
}

// "Authorization: Bearer <token>"; the scheme is case-insensitive (RFC 9110 11.1). Several
// Authorization headers arrive joined by ", " (the transport) and never match.
bool bearer_matches(const std::string& value, const std::string& token) {
  const auto sp = value.find(' ');
  if (sp == std::string::npos || lower(value.substr(0, sp)) != "bearer") return false;
  std::string_view t(value);
  t.remove_prefix(sp);
  while (!t.empty() && t.front() == ' ') t.remove_prefix(1);
  while (!t.empty() && t.back() == ' ') t.remove_suffix(1);
  return constant_time_equal(t, token);
}

// application/json, with or without parameters (charset).
bool is_json_media_type(const std::string& v) {
  std::string t = lower(v.substr(0, v.find(';')));
  while (!t.empty() && t.back() == ' ') t.pop_back();
  return t == "application/json";
}

// localhost, *.localhost, 127.x.y.z, [::1], with or without a port.
bool is_loopback_host(const std::string& host_header) {
  std::string h = lower(host_header);
  if (!h.empty() && h[0] == '[') return h.rfind("[::1]", 0) == 0 && (h.size() == 5 || h[5] == ':');
  h = h.substr(0, h.find(':'));
  const auto ends_with = [&](const std::string& suffix) {
    return h.size() >= suffix.size() && h.compare(h.size() - suffix.size(), suffix.size(), suffix) == 0;
  };
  if (h == "localhost" || ends_with(".localhost")) return true;
  if (h.rfind("127.", 0) != 0) return false;
  int dots = 0;
  for (char c : h) {
    if (c == '.') ++dots;
    else if (!std::isdigit(static_cast<unsigned char>(c))) return false;
  }
  return dots == 3;
}

}  // namespace

Service::Service(const ServiceConfig& cfg)
    : cfg_(cfg),
      store_((fs::create_directories(fs::path(cfg.db_path).parent_path().empty() ? fs::path(".")
                                                                                  : fs::path(cfg.db_path).parent_path()),
              cfg.db_path)),
      writer_(cfg.db_path, 2'000'000, [this](const db::CommitReport& r) { metrics_.observe_commit(r); }),
      rig_(writer_, store_, store_m_, 20000) {
  interrupted_ = store_.mark_interrupted();
  if (cfg_.sweep_dir.empty()) {  // beside the store
    const fs::path db_dir = fs::path(cfg.db_path).parent_path();
    cfg_.sweep_dir = ((db_dir.empty() ? fs::path(".") : db_dir) / "sweeps").string();
  }
  // Absolute from here on: a Slurm array task runs in another working directory (on another
  // node), and its script names the sweep directory and hydroarm-sim by these paths.
  cfg_.sweep_dir = fs::absolute(cfg_.sweep_dir).lexically_normal().string();
  {  // a --sweep-dir that cannot hold sweeps fails at start-up, not as every POST /api/sweeps
    std::error_code ec;
    fs::create_directories(cfg_.sweep_dir, ec);
    if (ec || !fs::is_directory(cfg_.sweep_dir))
      throw std::runtime_error("--sweep-dir " + cfg_.sweep_dir + ": cannot be used as the sweeps' directory" + (ec ? ": " + ec.message() : std::string(" (not a directory)")));
  }
  if (!cfg_.sim_executable.empty()) cfg_.sim_executable = fs::absolute(cfg_.sim_executable).lexically_normal().string();
  settings_ = run::load_experiment_file(cfg.experiment_path);
  rig_.set_target_realtime_factor(cfg.target_realtime_factor);
  for (int i = 0; i < std::max(1, cfg.batch_workers); ++i) workers_.emplace_back([this] { batch_worker(); });
}

Service::~Service() {
  stop_sweeps();  // members running end without files: the next start of the same sweep resumes
  // The server stops: every run still running or queued ends "interrupted" (not "stopped",
  // which says an operator stopped it), with the reason as its error.
  {
    std::lock_guard<std::mutex> l(batch_m_);
    batch_stop_ = true;
    for (const auto& job : batch_q_)
      writer_.finish(job.first, "interrupted", {{"status", "interrupted"}, {"started", false}}, kServerStoppedQueuedReason);
    batch_q_.clear();
  }
  batch_cv_.notify_all();
  for (auto& t : workers_) t.join();
  rig_.interrupt();
  writer_.flush();
}

// The route label of a request: its route's pattern, "static", or "unmatched" (bounded: never
// the path a client sent).
static std::string_view route_label(const HttpRequest& req) {
  std::string path;
  Query query;
  if (!split_target(req.target, path, query)) return "unmatched";
  const Route* r = Service::routes().find(path);
  if (!r) return "unmatched";
  if (r == &Service::routes().outside()) return "static";
  return r->pattern;
}

HttpResponse Service::handle(const HttpRequest& req) {
  const auto t0 = std::chrono::steady_clock::now();
  HttpResponse r = answer(req);
  try {
    metrics_.observe_request(route_label(req), req.method, r.status,
                             std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  } catch (const std::exception& e) {  // out of memory: the answer still goes out
    spdlog::error("metrics: {}", e.what());
  }
  return r;
}

HttpResponse Service::answer(const HttpRequest& req) {
  // The last line of defence: whatever a handler throws is one request's 500, never the end of
  // the process (an exception leaving here would leave the transport's event loop).
  try {
    try {
      return checked(req);
    } catch (const FieldErrors& e) {  // every bad field of a PATCH: "field" and "detail" name the first
      json list = json::array();
      for (const auto& p : e.errors()) list.push_back({{"field", p.field}, {"detail", p.detail}});
      return problem(422, "Invalid field", e.what(), e.errors().front().field, {{"errors", list}});
    } catch (const FieldError& e) {
      return problem(422, "Invalid field", e.what(), field_of(e.what()));
    } catch (const std::invalid_argument& e) {
      return problem(422, "Invalid value", e.what(), field_of(e.what()));
    } catch (const db::DbError& e) {
      return problem(503, "Store unavailable", e.what());
    } catch (const std::exception& e) {
      spdlog::error("{} {}: unexpected exception: {}", req.method, dump_safe(req.target), e.what());
      return problem(500, "", "the server could not handle this request (logged); nothing was changed by it");
    }
  } catch (...) {  // also a failure inside the handlers above (e.g. out of memory)
    spdlog::error("{}: unexpected non-standard exception", req.method);
    HttpResponse r;
    r.status = 500;
    r.content_type = "application/problem+json";
    r.body = R"({"type":"about:blank","title":"Internal Server Error","status":500})";
    return r;
  }
}

HttpResponse Service::checked(const HttpRequest& req) {
  if (cfg_.loopback_hosts_only)
    if (const std::string* host = header(req, "host"); host && !is_loopback_host(*host))
      return problem(403, "", "Host \"" + *host + "\" is not this server: it listens on a loopback address, so only "
                              "localhost and 127.0.0.1 name it (a name of another site resolving here is DNS rebinding)",
                     "host");
  if (req.body.size() > cfg_.max_body_bytes)
    return problem(413, "", "the body has " + std::to_string(req.body.size()) + " bytes; at most " +
                                std::to_string(cfg_.max_body_bytes) + " are accepted");
  const bool changes_state = req.method != "GET" && req.method != "HEAD";
  if (changes_state) {
    // CSRF: a page of another site can send a "simple" cross-origin request (a form's
    // text/plain body, no preflight) to a server on 127.0.0.1; it cannot set application/json
    // without a preflight we never answer, and the browser names its origin.
    if (const std::string* ct = header(req, "content-type"); !req.body.empty() && (!ct || !is_json_media_type(*ct)))
      return problem(415, "", "a request body must be sent with Content-Type: application/json (got " +
                                  (ct ? "\"" + *ct + "\"" : std::string("none")) + ")",
                     "content-type");
    if (const std::string* origin = header(req, "origin")) {
      const std::string* host = header(req, "host");
      const std::string o = lower(*origin);
      bool ok = host && (o == "http://" + lower(*host) || o == "https://" + lower(*host));
      for (const auto& a : cfg_.allowed_origins) ok = ok || o == lower(a);
      if (!ok)
        return problem(403, "", "Origin \"" + *origin + "\" may not change state here; allowed: the server's own origin" +
                                    (cfg_.allowed_origins.empty() ? std::string() : " and --allowed-origin") ,
                       "origin");
    }
  }
  if (changes_state && !cfg_.api_token.empty()) {
    const std::string* auth = header(req, "authorization");
    if (!auth || !bearer_matches(*auth, cfg_.api_token)) {
      HttpResponse r = problem(401, "", "this request changes state and needs \"Authorization: Bearer <token>\"");
      r.headers.emplace_back("WWW-Authenticate", "Bearer");
      return r;
    }
  }
  return route(req);
}

// Every endpoint: the paths and methods of server/openapi.json (tests/test_routes.cpp), in the
// order a 405's Allow names them (GET, POST, PATCH, DELETE). Paths outside /api are static files.
const RouteTable& Service::routes() {
  using A = const RouteArgs&;
  static const RouteTable table(
      "/api", {{"id", "run"}, {"sweep_id", "sweep", kSweepIdDigits}},
      {
          {kGet, "/api/health",
           [](Service&, A) {
             return json_response(200, {{"status", "ok"}, {"version", kVersion}, {"schema_version", db::kSchemaVersion}});
           }},
          {kGet, "/api/rig", [](Service& s, A) { return s.get_rig(); }},
          {kPatch, "/api/rig", [](Service& s, A a) { return s.patch_rig(a.req.body); }},
          {kGet, "/api/experiments", [](Service& s, A) { return s.get_experiments(); }},
          {kPost, "/api/experiments", [](Service& s, A a) { return s.post_experiments(a.req.body); }},
          {kDelete, "/api/experiments", [](Service& s, A) { return s.cancel_experiments(); }},
          {kGet, "/api/kinds", [](Service&, A) { return json_response(200, control::kinds_json()); }},
          {kGet, "/api/openapi.json",
           [](Service&, A) {
             HttpResponse r;
             r.body = openapi_json_text();
             return r;
           }},
          {kGet, "/api/plant", [](Service& s, A) { return s.get_plant(); }},
          {kGet, "/api/trends", [](Service& s, A a) { return s.trends(a.query); }},
          {kGet, "/api/health-report", [](Service& s, A a) { return s.health_report(a.query); }},
          {kGet, "/api/health-settings", [](Service& s, A) { return s.get_health_settings(); }},
          {kPatch, "/api/health-settings", [](Service& s, A a) { return s.patch_health_settings(a.req.body); }},
          {kGet, "/api/runs", [](Service& s, A a) { return s.list_runs(a.query); }},
          {kPost, "/api/runs", [](Service& s, A a) { return s.start_run(a.req.body); }},
          {kGet, "/api/runs/{id}", [](Service& s, A a) { return s.get_run(a.params["id"]); }},
          {kDelete, "/api/runs/{id}", [](Service& s, A a) { return s.delete_run(a.params["id"]); }},
          {kPost, "/api/runs/{id}/stop", [](Service& s, A a) { return s.stop_run(a.params["id"]); }},
          {kGet, "/api/runs/{id}/samples", [](Service& s, A a) { return s.get_samples(a.params["id"], a.query); }},
          {kGet, "/api/runs/{id}/export.mcap", [](Service& s, A a) { return s.export_mcap(a.params["id"]); }},
          {kGet, "/api/runs/{id}/experiment", [](Service& s, A a) { return s.get_run_experiment(a.params["id"]); }},
          {kGet, "/api/sweeps", [](Service& s, A) { return s.list_sweeps(); }},
          {kPost, "/api/sweeps", [](Service& s, A a) { return s.post_sweep(a.req.body); }},
          {kGet, "/api/sweeps/{sweep_id}", [](Service& s, A a) { return s.get_sweep(a.params.text("sweep_id"), a.query); }},
          {kDelete, "/api/sweeps/{sweep_id}", [](Service& s, A a) { return s.cancel_sweep(a.params.text("sweep_id")); }},
          {kGet, "/metrics", [](Service& s, A) { return s.get_metrics(); }},
      },
      {kGet, "/{file}", [](Service& s, A a) { return s.static_file(a.path); }});
  return table;
}

HttpResponse Service::route(const HttpRequest& req) {
  std::string path;
  Query query;
  if (!split_target(req.target, path, query)) return problem(400, "", "the request target must be a path starting with '/'");
  const RouteMatch m = routes().match(req.method, path);
  if (!m.route) return m.answer;
  return m.route->handler(*this, RouteArgs{req, path, query, m.params});
}

// Read like every GET: open to anyone who reaches the port (server/README.md, "Prometheus
// metrics": what it reveals).
HttpResponse Service::get_metrics() {
  ServiceFigures f;
  const run::LoopCounters& c = rig_.loop_counters();
  f.loop_ticks = c.ticks.load(std::memory_order_relaxed);
  f.loop_overruns = c.overruns.load(std::memory_order_relaxed);
  for (const auto& b : c.jitter_buckets) f.loop_jitter_buckets.push_back(b.load(std::memory_order_relaxed));
  f.loop_jitter_sum_s = 1e-9 * static_cast<double>(c.jitter_sum_ns.load(std::memory_order_relaxed));
  const RigStatus st = rig_.status();
  f.realtime_factor = st.pacing.realtime_factor;
  f.target_realtime_factor = st.target_realtime_factor;
  f.rig_running = st.running;
  f.telemetry_dropped = st.telemetry_dropped;
  f.store_backlog_values = writer_.queued_values();
  {
    std::lock_guard<std::mutex> l(store_m_);
    f.runs_by_status = store_.count_by_status();
  }
  {
    std::lock_guard<std::mutex> l(batch_m_);
    f.batch_queued = batch_q_.size();
    f.batch_running = static_cast<std::size_t>(batch_running_);
  }
  HttpResponse r;
  r.content_type = kMetricsContentType;
  r.body = metrics_.scrape(f);
  return r;
}

}  // namespace hydroarm::server
