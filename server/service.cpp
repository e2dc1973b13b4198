#include "server/service.hpp"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cstring>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include <spdlog/spdlog.h>

#include "control/registry.hpp"
#include "model/json_fields.hpp"
#include "run/replay.hpp"
#include "server/rig_patch.hpp"
#include "server/trends.hpp"

namespace hydroarm::server {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

const char* reason(int status) {
  switch (status) {
    case 400: return "Bad Request";
    case 401: return "Unauthorized";
    case 404: return "Not Found";
    case 405: return "Method Not Allowed";
    case 403: return "Forbidden";
    case 409: return "Conflict";
    case 413: return "Content Too Large";
    case 414: return "URI Too Long";
    case 415: return "Unsupported Media Type";
    case 422: return "Unprocessable Content";
    case 429: return "Too Many Requests";
    case 431: return "Request Header Fields Too Large";
    case 500: return "Internal Server Error";
    case 501: return "Not Implemented";
    case 503: return "Service Unavailable";
    default: return "Error";
  }
}

// Request bytes (paths, queries, headers) reach messages as they came; invalid UTF-8 is
// written as U+FFFD instead of making dump() throw.
std::string dump_safe(const json& j) { return j.dump(-1, ' ', false, json::error_handler_t::replace); }

HttpResponse json_response(int status, const json& j) {
  HttpResponse r;
  r.status = status;
  r.body = dump_safe(j);
  return r;
}

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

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

// "source: field 'a.b[1]' ..." -> "a.b[1]"
std::string field_of(const std::string& msg) {
  const auto a = msg.find("field '");
  if (a == std::string::npos) return "";
  const auto b = msg.find('\'', a + 7);
  return b == std::string::npos ? "" : msg.substr(a + 7, b - a - 7);
}

std::string url_decode(const std::string& s) {
  std::string out;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '%' && i + 2 < s.size()) {
      int v = 0;
      const auto r = std::from_chars(s.data() + i + 1, s.data() + i + 3, v, 16);
      if (r.ec == std::errc() && r.ptr == s.data() + i + 3) {
        out.push_back(static_cast<char>(v));
        i += 2;
        continue;
      }
    }
    out.push_back(s[i] == '+' ? ' ' : s[i]);
  }
  return out;
}

std::map<std::string, std::string> parse_query(const std::string& q) {
  std::map<std::string, std::string> m;
  std::stringstream ss(q);
  std::string kv;
  while (std::getline(ss, kv, '&')) {
    if (kv.empty()) continue;
    const auto eq = kv.find('=');
    m[url_decode(kv.substr(0, eq))] = eq == std::string::npos ? "" : url_decode(kv.substr(eq + 1));
  }
  return m;
}

// Parses a request body as a JSON object; 400 if malformed.
bool parse_body(const std::string& body, json& out, HttpResponse& err, bool allow_empty) {
  if (body.empty() && allow_empty) {
    out = json::object();
    return true;
  }
  try {
    out = parse_json_text(body, "request body");
  } catch (const FieldError& e) {  // syntax, nesting deeper than kMaxJsonDepth
    err = problem(400, "Malformed JSON", e.what());
    return false;
  }
  if (!out.is_object()) {
    err = problem(422, "Wrong type", "the request body must be a JSON object", "(body)");
    return false;
  }
  return true;
}

// A query integer in [lo, hi], else a 422.
bool query_int(const std::map<std::string, std::string>& q, const char* key, int lo, int hi, int& out,
               HttpResponse& err) {
  auto it = q.find(key);
  if (it == q.end()) return true;
  int v = 0;
  const auto r = std::from_chars(it->second.data(), it->second.data() + it->second.size(), v);
  if (r.ec != std::errc() || r.ptr != it->second.data() + it->second.size() || v < lo || v > hi) {
    err = problem(422, "Out of range",
                  std::string("query ") + key + " = \"" + it->second + "\" must be an integer in [" +
                      std::to_string(lo) + ", " + std::to_string(hi) + "]",
                  key);
    return false;
  }
  out = v;
  return true;
}

json rig_status_json(const RigStatus& s) {
  return {{"running", s.running},
          {"run_id", s.run_id ? json(s.run_id) : json(nullptr)},
          {"status", s.status},
          {"controller", s.controller.empty() ? json(nullptr) : json(s.controller)},
          {"estimator", s.estimator.empty() ? json(nullptr) : json(s.estimator)},
          {"sim_time_s", s.sim_time_s},
          {"realtime_factor", s.realtime_factor},
          {"target_realtime_factor", s.target_realtime_factor},
          {"jitter_p50_us", s.jitter_p50_us},
          {"jitter_p99_us", s.jitter_p99_us},
          {"jitter_max_us", s.jitter_max_us},
          {"run_jitter_p50_us", s.run_jitter_p50_us},
          {"run_jitter_p99_us", s.run_jitter_p99_us},
          {"overruns", s.overruns},
          {"store_wait_s", s.store_wait_s},
          {"telemetry_dropped", s.telemetry_dropped},
          {"realtime_priority", s.realtime_priority},
          {"error", s.error.empty() ? json(nullptr) : json(s.error)}};
}

// What ran, as the runs list shows it: "ls → gradient at 23.3 s" from the summary's history (a run
// still running has none yet: its start).
std::string what_ran(const json& summary, const std::string& key, const std::string& at_start) {
  const json* h = summary.is_object() && summary.contains(key + "_history") ? &summary[key + "_history"] : nullptr;
  if (!h || !h->is_array() || h->empty()) return at_start;
  std::string out;
  for (std::size_t i = 0; i < h->size(); ++i) {
    const json& s = (*h)[i];
    if (!s.is_object() || !s.contains(key) || !s[key].is_string() || !s.contains("t_s") || !s["t_s"].is_number()) continue;
    if (!out.empty()) out += " \u2192 ";
    out += s[key].get<std::string>();
    if (i > 0) out += " at " + format_number(std::round(s["t_s"].get<double>() * 1000.0) / 1000.0) + " s";
  }
  return out.empty() ? at_start : out;
}

json run_json(const db::RunRecord& r, bool full) {
  json j = {{"id", r.id},          {"kind", r.kind},       {"status", r.status},         {"name", r.name},
            {"controller", r.controller}, {"estimator", r.estimator},
            {"controllers_used", what_ran(r.summary, "controller", r.controller)},
            {"estimators_used", what_ran(r.summary, "estimator", r.estimator)},
            {"started_at", r.started_at},
            {"finished_at", r.finished_at.empty() ? json(nullptr) : json(r.finished_at)},
            {"summary", r.summary}, {"sample_count", r.sample_count}, {"sample_every", r.sample_every},
            {"error", r.error.empty() ? json(nullptr) : json(r.error)}};
  if (full) {
    j["config"] = r.config;
    j["columns"] = r.columns;
  }
  return j;
}

}  // namespace

HttpResponse problem(int status, const std::string& title, const std::string& detail, const std::string& field) {
  json j = {{"type", "about:blank"}, {"title", title.empty() ? reason(status) : title}, {"status", status}, {"detail", detail}};
  if (!field.empty()) j["field"] = field;
  HttpResponse r;
  r.status = status;
  r.content_type = "application/problem+json";
  r.body = dump_safe(j);
  return r;
}

Service::Service(const ServiceConfig& cfg)
    : cfg_(cfg),
      store_((fs::create_directories(fs::path(cfg.db_path).parent_path().empty() ? fs::path(".")
                                                                                  : fs::path(cfg.db_path).parent_path()),
              cfg.db_path)),
      writer_(cfg.db_path, 2'000'000),
      rig_(writer_, store_, store_m_, 20000) {
  interrupted_ = store_.mark_interrupted();
  settings_ = run::load_experiment_file(cfg.experiment_path);
  rig_.set_target_realtime_factor(cfg.target_realtime_factor);
  for (int i = 0; i < std::max(1, cfg.batch_workers); ++i) workers_.emplace_back([this] { batch_worker(); });
}

Service::~Service() {
  {
    std::lock_guard<std::mutex> l(batch_m_);
    batch_stop_ = true;
  }
  batch_cv_.notify_all();
  for (auto& t : workers_) t.join();
  RigChange stop;
  stop.stop = true;
  rig_.change(stop);
  rig_.join();
  writer_.flush();
}

HttpResponse Service::handle(const HttpRequest& req) {
  // The last line of defence: whatever a handler throws is one request's 500, never the end of
  // the process (an exception leaving here would leave the transport's event loop).
  try {
    try {
      return checked(req);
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

namespace {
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

HttpResponse Service::route(const HttpRequest& req) {
  std::string target = req.target;
  // Absolute form (RFC 9112 3.2.2): "http://host/path?q" names the path after the authority.
  for (const char* scheme : {"http://", "https://"})
    if (lower(target.substr(0, std::strlen(scheme))) == scheme) {
      const auto slash = target.find_first_of("/?", std::strlen(scheme));
      target = slash == std::string::npos ? "/" : target.substr(slash);
    }
  if (target.empty() || target[0] != '/')
    return problem(400, "", "the request target must be a path starting with '/'");
  const auto qpos = target.find('?');
  const std::string path = url_decode(target.substr(0, qpos));
  const auto query = parse_query(qpos == std::string::npos ? "" : target.substr(qpos + 1));
  const std::string m = req.method == "HEAD" ? "GET" : req.method;  // HEAD: GET without the body
  auto not_allowed = [&](std::string allow) {
    if (allow.rfind("GET", 0) == 0) allow.insert(3, ", HEAD");
    HttpResponse r = problem(405, "", req.method + " is not allowed on " + path + "; allowed: " + allow);
    r.headers.emplace_back("Allow", allow);
    return r;
  };
  if (path.rfind("/api/", 0) != 0 && path != "/api") {
    if (m != "GET") return not_allowed("GET");
    return static_file(path);
  }
  if (path == "/api/health") {
    if (m != "GET") return not_allowed("GET");
    return json_response(200, {{"status", "ok"}, {"version", kVersion}, {"schema_version", db::kSchemaVersion}});
  }
  if (path == "/api/rig") {
    if (m == "GET") return get_rig();
    if (m == "PATCH") return patch_rig(req.body);
    return not_allowed("GET, PATCH");
  }
  if (path == "/api/experiments") {
    if (m == "GET") return get_experiments();
    if (m == "POST") return post_experiments(req.body);
    if (m == "DELETE") return cancel_experiments();
    return not_allowed("GET, POST, DELETE");
  }
  if (path == "/api/kinds") {
    if (m != "GET") return not_allowed("GET");
    return json_response(200, control::kinds_json());
  }
  if (path == "/api/openapi.json") {
    if (m != "GET") return not_allowed("GET");
    HttpResponse r;
    r.body = openapi_json_text();
    return r;
  }
  if (path == "/api/plant") {
    if (m != "GET") return not_allowed("GET");
    std::lock_guard<std::mutex> l(settings_m_);  // the next run's plant: defaults + plant_overrides
    return json_response(200, json::parse(model::to_json(run::plant_params_for(settings_, "rig settings")).dump()));
  }
  if (path == "/api/trends") {
    if (m != "GET") return not_allowed("GET");
    return trends(query);
  }
  if (path == "/api/runs") {
    if (m == "GET") return list_runs(query);
    if (m == "POST") return start_run(req.body);
    return not_allowed("GET, POST");
  }
  if (path.rfind("/api/runs/", 0) == 0) {
    std::string rest = path.substr(10);
    std::string tail;
    if (const auto slash = rest.find('/'); slash != std::string::npos) {
      tail = rest.substr(slash + 1);
      rest = rest.substr(0, slash);
    }
    std::int64_t id = 0;
    const auto r = std::from_chars(rest.data(), rest.data() + rest.size(), id);
    if (r.ec != std::errc() || r.ptr != rest.data() + rest.size() || id <= 0)
      return problem(404, "", "no run \"" + rest + "\" (run ids are positive integers)");
    if (tail.empty()) {
      if (m == "GET") return get_run(id);
      if (m == "DELETE") return delete_run(id);
      return not_allowed("GET, DELETE");
    }
    if (tail == "stop") {
      if (m != "POST") return not_allowed("POST");
      return stop_run(id);
    }
    if (tail == "samples") {
      if (m != "GET") return not_allowed("GET");
      return get_samples(id, query);
    }
    if (tail == "experiment") {
      if (m != "GET") return not_allowed("GET");
      return get_run_experiment(id);
    }
  }
  return problem(404, "", "no endpoint " + path);
}

HttpResponse Service::get_rig() {
  std::lock_guard<std::mutex> l(settings_m_);
  const RigStatus s = rig_.status();
  json settings = run::to_json(settings_);
  settings["target_realtime_factor"] = s.target_realtime_factor;
  return json_response(200, {{"settings", settings},
                             {"kinds", control::kinds_json()},
                             {"live_settings", live_settings()},
                             {"next_run_settings", {"parameters", "estimation",
                                                    "plant_overrides", "duration_s", "seed", "sensor_noise"}},
                             {"status", rig_status_json(s)}});
}

HttpResponse Service::patch_rig(const std::string& body) {
  json patch;
  HttpResponse err;
  if (!parse_body(body, patch, err, false)) return err;
  std::lock_guard<std::mutex> l(settings_m_);
  const RigPatch p = parse_rig_patch(patch, settings_);  // FieldError: 422 naming the field, nothing changed
  const RigStatus s = rig_.status();
  if (s.running && p.live.estimator) {
    const std::string ctrl = p.live.controller ? *p.live.controller : s.controller;
    if (!control::takes_estimator(ctrl))
      return problem(409, "", "estimator: the running controller (" + ctrl + ") has no indirect estimator to switch",
                     "estimator");
  }
  settings_ = p.next;
  if (p.target_realtime_factor) rig_.set_target_realtime_factor(*p.target_realtime_factor);
  if (s.running && !p.live.empty()) rig_.change(RigChange{p.live, false});
  json later = p.next_run_echo;
  if (!s.running) {  // nothing runs: every part waits for the next run (the factor applies now)
    later = patch;
    later.erase("target_realtime_factor");
  }
  return json_response(200, {{"applied_live", s.running ? p.live_echo : json::object()},
                             {"applies_at_next_run", later},
                             {"status", rig_status_json(rig_.status())}});
}

HttpResponse Service::start_run(const std::string& body) {
  json j;
  HttpResponse err;
  if (!parse_body(body, j, err, true)) return err;
  run::Experiment e;
  {
    std::lock_guard<std::mutex> l(settings_m_);
    e = j.empty() ? settings_ : run::experiment_from_json(j, "POST /api/runs");
  }
  if (rig_.status().running) return problem(409, "", "a run is already active on the rig (run " +
                                                         std::to_string(rig_.status().run_id) + ")");
  std::int64_t id = 0;
  try {
    id = rig_.start(e, rig_.status().target_realtime_factor, cfg_.store_every);
  } catch (const std::invalid_argument& ex) {
    if (std::string(ex.what()).find("already active") != std::string::npos) return problem(409, "", ex.what());
    throw;
  }
  HttpResponse r = json_response(201, {{"run_id", id}, {"status", "running"}});
  r.headers.emplace_back("Location", "/api/runs/" + std::to_string(id));
  return r;
}

HttpResponse Service::post_experiments(const std::string& body) {
  json j;
  HttpResponse err;
  if (!parse_body(body, j, err, false)) return err;
  std::vector<run::Experiment> list;
  if (j.contains("experiment")) {
    list.push_back(run::experiment_from_json(j["experiment"], "experiment"));
  } else if (j.contains("experiments") && j["experiments"].is_array()) {
    for (std::size_t i = 0; i < j["experiments"].size(); ++i)
      list.push_back(run::experiment_from_json(j["experiments"][i], "experiments[" + std::to_string(i) + "]"));
  } else {
    return problem(422, "Missing field", "expected {\"experiment\": {...}} or {\"experiments\": [...]}", "experiment");
  }
  if (list.empty() || list.size() > 1000)
    return problem(422, "Out of range", "between 1 and 1000 experiments per request", "experiments");
  double seconds = 0.0;
  for (const auto& e : list) seconds += e.duration_s;
  const double limit = cfg_.max_queued_experiment_s;
  if (seconds > limit)
    return problem(422, "Out of range",
                   "the experiments add up to " + format_number(seconds) + " s of simulated time; at most " +
                       format_number(limit) + " s may be queued (--max-queued-seconds)",
                   "experiments");
  json ids = json::array();
  {
    std::lock_guard<std::mutex> sl(store_m_);
    std::lock_guard<std::mutex> bl(batch_m_);
    double pending = 0.0;
    for (const auto& [id, e] : batch_q_) pending += e.duration_s;
    for (const auto& [id, d] : batch_active_) pending += d;
    if (pending + seconds > limit) {
      HttpResponse r = problem(429, "", "the batch queue holds " + format_number(pending) + " s of simulated time; " +
                                            format_number(seconds) + " s more would pass the limit of " +
                                            format_number(limit) + " s (GET /api/experiments; DELETE cancels)",
                               "experiments");
      r.headers.emplace_back("Retry-After", "10");
      return r;
    }
    for (auto& e : list) {
      const auto id = store_.create_run("batch", run::to_json(e), run::sample_columns(e), cfg_.store_every,
                                         control::effective_estimator(e.controller, e.estimator));
      batch_q_.emplace_back(id, std::move(e));
      ids.push_back(id);
    }
  }
  batch_cv_.notify_all();
  return json_response(202, {{"run_ids", ids}});
}

void Service::batch_worker() {
  for (;;) {
    std::pair<std::int64_t, run::Experiment> job;
    {
      std::unique_lock<std::mutex> l(batch_m_);
      batch_cv_.wait(l, [this] { return batch_stop_ || !batch_q_.empty(); });
      if (batch_stop_) return;
      job = std::move(batch_q_.front());
      batch_q_.pop_front();
      batch_active_[job.first] = job.second.duration_s;
      ++batch_running_;
    }
    const auto& [id, e] = job;
    // The batch run's change source: the pool's stop and this run's cancel, at tick boundaries
    // (a batch run may wait for the lock).
    struct Cancel : run::ChangeSource {
      Service& s;
      std::int64_t id;
      Cancel(Service& svc, std::int64_t run_id) : s(svc), id(run_id) {}
      bool poll(run::Runner&) override {
        std::lock_guard<std::mutex> l(s.batch_m_);
        return s.batch_stop_ || s.batch_cancel_.count(id) > 0;
      }
    } cancel(*this, id);
    const run::Pacing as_fast_as_possible;  // target 0
    StoreSink store(writer_, id, cfg_.store_every, as_fast_as_possible, StoreSink::Mode::Batch);
    try {
      run::ClosedLoop loop(e, "experiment");
      run::Runner(loop, {&store}, as_fast_as_possible, &cancel).run();  // ends the run in the store
    } catch (const std::exception& ex) {  // the experiment builds no loop
      store.end("error", ex.what(), nullptr);
    }
    writer_.flush();
    std::lock_guard<std::mutex> l(batch_m_);
    batch_active_.erase(id);
    batch_cancel_.erase(id);
    --batch_running_;
    batch_idle_cv_.notify_all();
  }
}

void Service::finish_unstarted(std::int64_t id) {
  writer_.finish(id, "stopped", {{"status", "stopped"}, {"started", false}}, "stopped before it started");
}

HttpResponse Service::get_experiments() {
  std::lock_guard<std::mutex> l(batch_m_);
  json queued = json::array(), running = json::array();
  double pending = 0.0;
  for (const auto& [id, e] : batch_q_) {
    queued.push_back(id);
    pending += e.duration_s;
  }
  for (const auto& [id, d] : batch_active_) {
    running.push_back(id);
    pending += d;
  }
  return json_response(200, {{"queued", queued}, {"running", running}, {"pending_experiment_s", pending},
                             {"max_queued_experiment_s", cfg_.max_queued_experiment_s}});
}

HttpResponse Service::cancel_experiments() {
  json cancelled = json::array(), stopping = json::array();
  {
    std::lock_guard<std::mutex> l(batch_m_);
    for (const auto& [id, e] : batch_q_) {
      finish_unstarted(id);
      cancelled.push_back(id);
    }
    batch_q_.clear();
    for (const auto& [id, d] : batch_active_) {
      batch_cancel_.insert(id);
      stopping.push_back(id);
    }
  }
  batch_idle_cv_.notify_all();
  return json_response(200, {{"cancelled", cancelled}, {"stopping", stopping}});
}

HttpResponse Service::stop_run(std::int64_t id) {
  const RigStatus s = rig_.status();
  if (s.running && s.run_id == id) {
    RigChange c;
    c.stop = true;
    rig_.change(c);
    return json_response(202, {{"run_id", id}, {"status", "stopping"}});
  }
  {
    std::lock_guard<std::mutex> l(batch_m_);
    if (batch_active_.count(id)) {
      batch_cancel_.insert(id);
      return json_response(202, {{"run_id", id}, {"status", "stopping"}});
    }
    const auto it = std::find_if(batch_q_.begin(), batch_q_.end(), [&](const auto& j) { return j.first == id; });
    if (it != batch_q_.end()) {
      batch_q_.erase(it);
      finish_unstarted(id);
      batch_idle_cv_.notify_all();
      return json_response(202, {{"run_id", id}, {"status", "stopping"}});
    }
  }
  std::lock_guard<std::mutex> l(store_m_);
  if (!store_.get_run(id)) return problem(404, "", "no run " + std::to_string(id));
  return problem(409, "", "run " + std::to_string(id) + " is not running");
}

HttpResponse Service::delete_run(std::int64_t id) {
  // A run still writing keeps its row: deleting it under the writer would fail that writer's
  // next append. Stop it first; it can be deleted once it has ended.
  std::lock_guard<std::mutex> l(store_m_);
  const auto r = store_.get_run(id);
  if (!r) return problem(404, "", "no run " + std::to_string(id));
  const RigStatus s = rig_.status();
  bool queued_or_running = s.running && s.run_id == id;
  {
    std::lock_guard<std::mutex> bl(batch_m_);
    queued_or_running = queued_or_running || batch_active_.count(id) ||
                        std::any_of(batch_q_.begin(), batch_q_.end(), [&](const auto& j) { return j.first == id; });
  }
  if (queued_or_running || with_store_error(*r).status == "running")
    return problem(409, "", "run " + std::to_string(id) + " is " + r->kind +
                                " and still running; stop it first (POST /api/runs/" + std::to_string(id) + "/stop)");
  if (!store_.delete_run(id)) return problem(404, "", "no run " + std::to_string(id));
  HttpResponse ok;
  ok.status = 204;
  return ok;
}

void Service::wait_batches() {
  std::unique_lock<std::mutex> l(batch_m_);
  batch_idle_cv_.wait(l, [this] { return batch_q_.empty() && batch_running_ == 0; });
}

HttpResponse Service::list_runs(const std::map<std::string, std::string>& q) {
  db::RunFilter f;
  HttpResponse err;
  if (!query_int(q, "limit", 1, 1000, f.limit, err) || !query_int(q, "offset", 0, 1 << 30, f.offset, err)) return err;
  std::vector<std::string> estimator_names;  // every kind a run may have used (none, tracking_error too)
  for (const auto& k : control::estimator_kinds()) estimator_names.push_back(k.name);
  for (const auto& [key, val, allowed] :
       {std::tuple<const char*, std::string*, std::vector<std::string>>{"status", &f.status, {"running", "completed", "diverged", "stopped", "interrupted", "error"}},
        {"controller", &f.controller, control::controller_names()},
        {"estimator", &f.estimator, estimator_names},
        {"order", &f.order, {"id", "started_at"}}}) {
    auto it = q.find(key);
    if (it == q.end()) continue;
    if (std::find(allowed.begin(), allowed.end(), it->second) == allowed.end())
      return problem(422, "Not allowed", std::string("query ") + key + " = \"" + it->second + "\" is not allowed", key);
    *val = it->second;
  }
  if (auto it = q.find("dir"); it != q.end()) {
    if (it->second != "asc" && it->second != "desc")
      return problem(422, "Not allowed", "query dir = \"" + it->second + "\" must be asc or desc", "dir");
    f.descending = it->second == "desc";
  }
  std::int64_t total = 0;
  std::vector<db::RunRecord> runs;
  {
    std::lock_guard<std::mutex> l(store_m_);
    runs = store_.list_runs(f, &total);
  }
  json items = json::array();
  for (auto& r : runs) items.push_back(run_json(with_store_error(std::move(r)), false));
  return json_response(200, {{"total", total}, {"limit", f.limit}, {"offset", f.offset}, {"runs", items}});
}

HttpResponse Service::trends(const std::map<std::string, std::string>& q) {
  TrendOptions o;
  HttpResponse err;
  if (!query_int(q, "baseline", 2, 1000, o.n_baseline, err)) return err;
  db::RunFilter f;
  f.status = "completed";
  f.descending = false;
  f.limit = 100000;
  for (const char* key : {"controller", "estimator"})
    if (auto it = q.find(key); it != q.end()) (std::string(key) == "controller" ? f.controller : f.estimator) = it->second;
  std::vector<db::RunRecord> runs;
  {
    std::lock_guard<std::mutex> l(store_m_);
    runs = store_.list_runs(f);
  }
  return json_response(200, health_trends(runs, o));
}

db::RunRecord Service::with_store_error(db::RunRecord r) {
  // A run whose writes the store refused ends at once, but while the disk stays full or locked its
  // final status cannot be written either (the writer retries it): report the error meanwhile.
  if (r.status == "running" && writer_.any_error())
    if (auto err = writer_.error_of(r.id)) {
      r.status = "error";
      r.error = "store: " + *err + " (the final status is not yet written: the store refuses writes)";
    }
  return r;
}

HttpResponse Service::get_run(std::int64_t id) {
  std::lock_guard<std::mutex> l(store_m_);
  const auto r = store_.get_run(id);
  if (!r) return problem(404, "", "no run " + std::to_string(id));
  json j = run_json(with_store_error(*r), true);
  json ev = json::array();
  for (const auto& e : store_.events(id)) ev.push_back({{"t_s", e.t_s}, {"kind", e.kind}, {"data", e.data}});
  j["events"] = ev;
  return json_response(200, j);
}

HttpResponse Service::get_run_experiment(std::int64_t id) {
  std::lock_guard<std::mutex> l(store_m_);
  const auto r = store_.get_run(id);
  if (!r) return problem(404, "", "no run " + std::to_string(id));
  if (r->status == "running") return problem(409, "", "run " + std::to_string(id) + " is still running: its record is not complete");
  std::vector<run::RecordedChange> changes;
  for (const auto& e : store_.events(id)) changes.push_back({e.t_s, e.kind, e.data});
  std::optional<double> ended;
  if (r->status != "completed" && r->status != "diverged") {  // stopped, error, interrupted: as far as it got
    if (!r->summary.is_object() || !r->summary.contains("sim_time_s") || !r->summary["sim_time_s"].is_number())
      return problem(409, "", "run " + std::to_string(id) + " (" + r->status + ") has no record of how far it ran");
    ended = r->summary["sim_time_s"].get<double>();
  }
  try {
    HttpResponse res = json_response(200, json::parse(run::replay_file(r->config, changes, ended, "run " + std::to_string(id)).dump()));
    res.headers.emplace_back("Content-Disposition", "attachment; filename=\"run-" + std::to_string(id) + "-experiment.json\"");
    return res;
  } catch (const FieldError& e) {  // e.g. stopped before its first control period
    return problem(409, "", std::string("run ") + std::to_string(id) + " cannot be replayed: " + e.what());
  }
}

namespace {
constexpr std::size_t kPartBytes = 64 * 1024;  // a download's part: what it holds in memory

void append_number(std::string& b, double v, bool csv) {
  if (!std::isfinite(v)) {
    b += csv ? "" : "null";
    return;
  }
  char tmp[32];
  const auto res = std::to_chars(tmp, tmp + sizeof tmp, v);  // shortest round-trip form
  b.append(tmp, res.ptr);
}
}  // namespace

HttpResponse Service::get_samples(std::int64_t id, const std::map<std::string, std::string>& q) {
  int every = 1;
  HttpResponse err;
  if (!query_int(q, "every", 1, 1000000, every, err)) return err;
  const std::string format = q.count("format") ? q.at("format") : "json";
  if (format != "json" && format != "csv")
    return problem(422, "Not allowed", "query format = \"" + format + "\" must be csv or json", "format");
  std::optional<db::RunRecord> r;
  {
    std::lock_guard<std::mutex> l(store_m_);
    r = store_.get_run(id);
  }
  if (!r) return problem(404, "", "no run " + std::to_string(id));
  // Read on a connection of its own (a WAL reader: the writer goes on) and sent a part at a time:
  // a 600 s run is ~440 MB of CSV, which used to be built in memory on the I/O thread.
  auto reader = std::make_shared<db::SampleReader>(cfg_.db_path, id, every);
  const bool csv = format == "csv";
  HttpResponse out;
  std::string head;
  if (csv) {
    out.content_type = "text/csv";
    out.headers.emplace_back("Content-Disposition", "attachment; filename=\"run_" + std::to_string(id) + "_samples.csv\"");
    for (std::size_t i = 0; i < r->columns.size(); ++i) head += (i ? "," : "") + r->columns[i];
    head += "\n";
  } else {
    head = "{\"run_id\":" + std::to_string(id) + ",\"every\":" + std::to_string(every) + ",\"columns\":" +
           dump_safe(r->columns) + ",\"rows\":[";
  }
  out.stream = [reader, csv, head = std::move(head), started = false, first = true](std::string& part) mutable {
    if (!started) {
      part += head;
      started = true;
    }
    std::int64_t seq = 0;
    std::span<const double> v;
    // What this call appends is bounded, whatever `part` already holds (a caller may join parts).
    const std::size_t start = part.size();
    while (part.size() - start < kPartBytes) {
      if (!reader->next(seq, v)) {
        if (!csv) part += "]}";
        return false;
      }
      if (!csv) part += first ? "[" : ",[";
      first = false;
      for (std::size_t i = 0; i < v.size(); ++i) {
        if (i) part += ',';
        append_number(part, v[i], csv);
      }
      part += csv ? "\n" : "]";
    }
    return true;
  };
  return out;
}

HttpResponse Service::static_file(const std::string& path) {
  // Decoded path; reject anything that could climb out of the web root.
  if (path.find("..") != std::string::npos || path.find('\0') != std::string::npos || path.find('\\') != std::string::npos)
    return problem(404, "", "no file " + path);
  fs::path root = fs::weakly_canonical(cfg_.web_root);
  if (root.filename().empty()) root = root.parent_path();  // "web/" names the folder "web"
  // Relative to the root: "//abs/path" must not become the absolute path /abs/path.
  const std::string rel = path.substr(std::min(path.find_first_not_of('/'), path.size()));
  fs::path p = root / fs::path(rel.empty() ? "index.html" : rel);
  std::error_code ec;
  if (fs::is_directory(p, ec)) p /= "index.html";
  const fs::path canon = fs::weakly_canonical(p, ec);
  // Inside the root by whole path components ("/srv/web-old" is not inside "/srv/web").
  const bool inside = !ec && std::mismatch(root.begin(), root.end(), canon.begin(), canon.end()).first == root.end();
  if (!inside || !fs::is_regular_file(canon, ec)) return problem(404, "", "no file " + path);
  std::ifstream f(canon, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  HttpResponse r;
  r.body = ss.str();
  const std::string ext = canon.extension().string();
  r.content_type = ext == ".html" ? "text/html; charset=utf-8"
                   : ext == ".js" ? "text/javascript; charset=utf-8"
                   : ext == ".css" ? "text/css; charset=utf-8"
                   : ext == ".json" ? "application/json"
                   : ext == ".svg" ? "image/svg+xml"
                   : ext == ".png" ? "image/png"
                                   : "application/octet-stream";
  return r;
}

}  // namespace hydroarm::server
