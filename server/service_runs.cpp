// The runs API: GET /api/runs (the list and its filters), GET and DELETE /api/runs/{id},
// GET /api/runs/{id}/experiment (the replay file), GET /api/runs/{id}/samples and
// GET /api/runs/{id}/export.mcap (both streamed a part at a time from a store connection of
// their own) and GET /api/trends.
#include <algorithm>
#include <charconv>
#include <cmath>
#include <memory>
#include <optional>
#include <span>
#include <sstream>
#include <tuple>

#include "control/registry.hpp"
#include "interop/run_mcap.hpp"
#include "model/json_fields.hpp"
#include "run/replay.hpp"
#include "server/routes.hpp"
#include "server/service.hpp"
#include "server/trends.hpp"
#include "health/report.hpp"

namespace hydroarm::server {

using nlohmann::json;

namespace {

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
            {"error", r.error.empty() ? json(nullptr) : json(r.error)},
            {"sweep", r.sweep_id.empty() ? json(nullptr)
                                         : json{{"id", r.sweep_id}, {"index", r.sweep_index}, {"axes", r.sweep_axes}}}};
  if (full) {
    j["config"] = r.config;
    j["columns"] = r.columns;
  }
  return j;
}

HttpResponse no_run(std::int64_t id) { return problem(404, "", "no run " + std::to_string(id)); }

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

// The indices of `columns=a,b,...` in the run's columns, t_s first whether named or not (a
// client plots against it), each once; all of them when the query names none. false and a 422
// naming the first unknown column.
bool selected_columns(const Query& q, const std::vector<std::string>& all, std::vector<std::size_t>& out,
                      HttpResponse& err) {
  out.clear();
  const auto it = q.find("columns");
  if (it == q.end()) {
    for (std::size_t i = 0; i < all.size(); ++i) out.push_back(i);
    return true;
  }
  auto add = [&](const std::string& name) {
    const auto at = std::find(all.begin(), all.end(), name);
    if (at == all.end()) return false;
    const auto i = static_cast<std::size_t>(at - all.begin());
    if (std::find(out.begin(), out.end(), i) == out.end()) out.push_back(i);
    return true;
  };
  add("t_s");
  std::stringstream names(it->second);
  for (std::string name; std::getline(names, name, ',');)
    if (!add(name)) {
      err = problem(422, "Not allowed",
                    "query columns: \"" + name + "\" is not a column of this run (its columns: GET /api/runs/{id})",
                    "columns");
      return false;
    }
  return true;
}

}  // namespace

HttpResponse Service::delete_run(std::int64_t id) {
  // A run still writing keeps its row: deleting it under the writer would fail that writer's
  // next append. Stop it first; it can be deleted once it has ended.
  std::lock_guard<std::mutex> l(store_m_);
  const auto r = store_.get_run(id);
  if (!r) return no_run(id);
  const RigStatus s = rig_.status();
  const bool queued_or_running = (s.running && s.run_id == id) || batch_has(id);
  if (queued_or_running || with_store_error(*r).status == "running")
    return problem(409, "", "run " + std::to_string(id) + " is " + r->kind +
                                " and still running; stop it first (POST /api/runs/" + std::to_string(id) + "/stop)");
  if (!store_.delete_run(id)) return no_run(id);
  HttpResponse ok;
  ok.status = 204;
  return ok;
}

HttpResponse Service::list_runs(const Query& q) {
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
  if (auto it = q.find("sweep"); it != q.end()) {  // a sweep's members (GET /api/sweeps)
    if (!is_hex_id(it->second, kSweepIdDigits))
      return problem(422, "Not allowed", "query sweep = \"" + it->second + "\" is no sweep id (" +
                                             std::to_string(kSweepIdDigits) + " lowercase hex digits)", "sweep");
    f.sweep = it->second;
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

HttpResponse Service::trends(const Query& q) {
  TrendOptions o;
  HttpResponse err;
  if (!query_int(q, "baseline", 2, 1000, o.n_baseline, err)) return err;
  db::RunFilter f;
  f.status = "completed";
  f.descending = false;
  f.limit = 100000;
  // A sweep's members are a study (payloads, faults, gains drawn on purpose), not the rig's
  // history: in a trend they would be read as drift.
  f.exclude_sweeps = true;
  for (const char* key : {"controller", "estimator"})
    if (auto it = q.find(key); it != q.end()) (std::string(key) == "controller" ? f.controller : f.estimator) = it->second;
  std::vector<db::RunRecord> runs;
  {
    std::lock_guard<std::mutex> l(store_m_);
    runs = store_.list_runs(f);
  }
  return json_response(200, health_trends(runs, o));
}

namespace {
constexpr const char* kHealthSettings = "health";  // the store's settings document
// The report reads at most the newest this many runs (a bound by construction on its time and
// memory whatever the store holds); it says how many it left out.
constexpr int kHealthReportMaxRuns = 5000;

// The stored settings document, tolerant of a store written by another version or damaged: what
// does not parse is named in `problems` and left out.
health::HealthUserSettings read_health_settings(db::RunStore& store, std::vector<std::string>& problems, nlohmann::json* raw = nullptr) {
  nlohmann::json doc;
  try {
    doc = store.setting(kHealthSettings);
  } catch (const nlohmann::json::exception& e) {
    problems.push_back(std::string("the stored health settings are not JSON (") + e.what() + "); left out");
  }
  if (raw) *raw = doc;
  return health::stored_user_settings(doc, problems);
}
}  // namespace

HttpResponse Service::health_report(const Query& q) {
  std::string series;
  if (auto it = q.find("series"); it != q.end()) {
    if (it->second.empty() || it->second.size() > 300)
      return problem(422, "Out of range", "series must be a series key of 1 to 300 characters (series_keys of the report)", "series");
    series = it->second;
  }
  db::RunFilter f;
  f.descending = true;  // the newest runs, if the store holds more than the report reads
  f.limit = kHealthReportMaxRuns;
  f.exclude_sweeps = true;  // sweep members are studies, not health-check runs (and would push them out)
  std::vector<db::RunRecord> records;
  std::vector<std::string> problems;
  health::HealthUserSettings user;
  std::int64_t total = 0;
  {
    std::lock_guard<std::mutex> l(store_m_);
    records = store_.list_runs(f, &total);
    user = read_health_settings(store_, problems);
  }
  std::vector<health::RunInput> runs;
  runs.reserve(records.size());
  for (auto it = records.rbegin(); it != records.rend(); ++it)
    runs.push_back({it->id, it->status, it->started_at, std::move(it->config), std::move(it->summary)});
  json out = health::health_report(runs, user, health::default_health_settings(), series);
  out["runs_read"] = runs.size();
  out["runs_in_store"] = total;
  out["settings_problems"] = problems;
  if (!series.empty() && out["series"].empty())
    return problem(404, "", "no series \"" + series + "\" among the newest " + std::to_string(runs.size()) +
                                " runs; the keys are the report's series_keys (GET /api/health-report)", "series");
  return json_response(200, out);
}

HttpResponse Service::get_health_settings() {
  std::vector<std::string> problems;
  health::HealthUserSettings user;
  {
    std::lock_guard<std::mutex> l(store_m_);
    user = read_health_settings(store_, problems);
  }
  json out = health::to_json(user);
  json params = json::array();
  for (const auto& p : health::threshold_parameters())
    params.push_back({{"parameter", p.key}, {"unit", p.unit}, {"minimum", p.lo}, {"maximum", p.hi}});
  out["threshold_parameters"] = params;
  out["problems"] = problems;
  return json_response(200, out);
}

HttpResponse Service::patch_health_settings(const std::string& body) {
  json patch;
  HttpResponse err;
  if (!parse_body(body, patch, err, false)) return err;
  if (!patch.is_object()) return problem(422, "Invalid field", "the body must be a JSON object (a merge patch of the health settings)", "");
  std::lock_guard<std::mutex> l(store_m_);  // read, merge, validate and write as one
  std::vector<std::string> problems;
  json doc = health::to_json(read_health_settings(store_, problems));  // what is valid of the stored one
  doc.merge_patch(patch);  // RFC 7386: arrays (run id lists) are replaced, null removes
  if (doc.contains("baseline") && doc["baseline"].is_object())  // [] unmarks a series, as null does
    for (auto it = doc["baseline"].begin(); it != doc["baseline"].end();)
      it = it->is_array() && it->empty() ? doc["baseline"].erase(it) : std::next(it);
  const health::HealthUserSettings user = health::user_settings_from_json(doc, "health settings");  // FieldError: 422, nothing stored
  // The runs a patch marks must be runs of that series (a baseline of other runs monitors nothing).
  if (patch.contains("baseline") && patch["baseline"].is_object())
    for (auto it = patch["baseline"].begin(); it != patch["baseline"].end(); ++it) {
      const auto u = user.baseline.find(it.key());
      if (u == user.baseline.end()) continue;
      for (std::size_t i = 0; i < u->second.size(); ++i) {
        const auto r = store_.get_run(u->second[i]);
        const std::string field = "baseline." + it.key() + "[" + std::to_string(i) + "]";
        if (!r) return problem(422, "Invalid field", "run " + std::to_string(u->second[i]) + " does not exist", field);
        const std::string key = health::series_key({r->id, r->status, r->started_at, r->config, r->summary});
        if (key != it.key())
          return problem(422, "Invalid field",
                         "run " + std::to_string(r->id) + " is not a run of series \"" + it.key() + "\" (its series: \"" + key + "\")", field);
      }
    }
  const json clean = health::to_json(user);
  store_.set_setting(kHealthSettings, clean);
  return json_response(200, clean);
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
  if (!r) return no_run(id);
  json j = run_json(with_store_error(*r), true);
  json ev = json::array();
  for (const auto& e : store_.events(id)) ev.push_back({{"t_s", e.t_s}, {"kind", e.kind}, {"data", e.data}});
  j["events"] = ev;
  return json_response(200, j);
}

HttpResponse Service::get_run_experiment(std::int64_t id) {
  std::lock_guard<std::mutex> l(store_m_);
  const auto r = store_.get_run(id);
  if (!r) return no_run(id);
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

HttpResponse Service::get_samples(std::int64_t id, const Query& q) {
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
  if (!r) return no_run(id);
  std::vector<std::size_t> cols;
  if (!selected_columns(q, r->columns, cols, err)) return err;
  std::vector<std::string> names;
  for (std::size_t i : cols) names.push_back(r->columns[i]);
  // Read on a connection of its own (a WAL reader: the writer goes on) and sent a part at a time:
  // a 600 s run is ~440 MB of CSV, which used to be built in memory on the I/O thread.
  auto reader = std::make_shared<db::SampleReader>(cfg_.db_path, id, every);
  const bool csv = format == "csv";
  HttpResponse out;
  std::string head;
  if (csv) {
    out.content_type = "text/csv";
    out.headers.emplace_back("Content-Disposition", "attachment; filename=\"run_" + std::to_string(id) + "_samples.csv\"");
    for (std::size_t i = 0; i < names.size(); ++i) head += (i ? "," : "") + names[i];
    head += "\n";
  } else {
    head = "{\"run_id\":" + std::to_string(id) + ",\"every\":" + std::to_string(every) + ",\"columns\":" +
           dump_safe(names) + ",\"rows\":[";
  }
  out.stream = [reader, csv, cols = std::move(cols), head = std::move(head), started = false,
                first = true](std::string& part) mutable {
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
      for (std::size_t k = 0; k < cols.size(); ++k) {
        if (k) part += ',';
        append_number(part, cols[k] < v.size() ? v[cols[k]] : NAN, csv);
      }
      part += csv ? "\n" : "]";
    }
    return true;
  };
  return out;
}

namespace {

// The MCAP export's state between parts: the store cursor, the run's events (few: held, merged in
// by time) and the writer, whose sink collects the bytes of the part being made.
struct McapExport {
  std::unique_ptr<db::SampleReader> reader;
  std::vector<db::EventRecord> events;
  std::size_t next_event = 0;
  std::string out;  // what the writer emitted since the last part
  std::optional<interop::RunMcap> mcap;
  bool closed = false;

  // Events at or before `t_ns` (a change applies at a tick boundary, before that tick's sample).
  void events_until(std::uint64_t t_ns) {
    for (; next_event < events.size() && interop::seconds_to_ns(events[next_event].t_s) <= t_ns; ++next_event)
      mcap->event(events[next_event].t_s, events[next_event].kind, events[next_event].data);
  }
  // Appends at least kPartBytes (a chunk at a time: ~1 MiB of records, compressed) or the rest.
  bool part(std::string& into) {
    std::int64_t seq = 0;
    std::span<const double> v;
    while (out.size() < kPartBytes && !closed) {
      if (reader->next(seq, v)) {
        events_until(interop::sample_time_ns(v));
        mcap->sample(seq, v);
        continue;
      }
      events_until(UINT64_MAX);
      mcap->close();
      closed = true;
    }
    into += out;
    out.clear();
    return !closed;
  }
};

}  // namespace

HttpResponse Service::export_mcap(std::int64_t id) {
  std::optional<db::RunRecord> r;
  auto state = std::make_shared<McapExport>();
  {
    std::lock_guard<std::mutex> l(store_m_);
    r = store_.get_run(id);
    if (!r) return no_run(id);
    *r = with_store_error(std::move(*r));
    if (r->status == "running")  // its summary is not there yet, and samples keep coming
      return problem(409, "", "run " + std::to_string(id) + " is still running; export it once it has ended");
    state->events = store_.events(id);
  }
  try {
    state->mcap.emplace([s = state.get()](std::string_view b) { s->out += b; }, r->columns);
  } catch (const std::invalid_argument& e) {  // a store of another version, columns without the plant state
    return problem(409, "", "run " + std::to_string(id) + " cannot be exported: " + e.what());
  }
  const std::string run_id = std::to_string(id);
  state->mcap->config(r->config.dump(-1, ' ', false, json::error_handler_t::replace), {{"run_id", run_id},
                                         {"name", r->name},
                                         {"kind", r->kind},
                                         {"controller", r->controller},
                                         {"estimator", r->estimator},
                                         {"started_at", r->started_at},
                                         {"sample_every", std::to_string(r->sample_every)}});
  state->mcap->summary(r->summary.dump(-1, ' ', false, json::error_handler_t::replace), r->status, {{"run_id", run_id}, {"finished_at", r->finished_at}, {"error", r->error}});
  state->reader = std::make_unique<db::SampleReader>(cfg_.db_path, id, 1);  // what is stored (decimated or not)
  HttpResponse out;
  out.content_type = "application/octet-stream";  // MCAP has no registered media type
  out.headers.emplace_back("Content-Disposition", "attachment; filename=\"run-" + std::to_string(id) + ".mcap\"");
  out.stream = [state](std::string& part) { return state->part(part); };
  return out;
}

}  // namespace hydroarm::server
