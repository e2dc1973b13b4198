// The rig API: GET and PATCH /api/rig, GET /api/plant, POST /api/runs (start the real-time run)
// and POST /api/runs/{id}/stop.
#include "control/registry.hpp"
#include "model/json_fields.hpp"
#include "server/rig_patch.hpp"
#include "server/service.hpp"
#include "server/settings_schema.hpp"

namespace hydroarm::server {

using nlohmann::json;

namespace {

json rig_status_json(const RigStatus& s) {
  return {{"running", s.running},
          {"run_id", s.run_id ? json(s.run_id) : json(nullptr)},
          {"status", s.status},
          {"controller", s.controller.empty() ? json(nullptr) : json(s.controller)},
          {"estimator", s.estimator.empty() ? json(nullptr) : json(s.estimator)},
          {"sim_time_s", s.pacing.sim_time_s},
          {"realtime_factor", s.pacing.realtime_factor},
          {"target_realtime_factor", s.target_realtime_factor},
          {"jitter_p50_us", s.pacing.jitter_p50_us},
          {"jitter_p99_us", s.pacing.jitter_p99_us},
          {"jitter_max_us", s.pacing.jitter_max_us},
          {"run_jitter_p50_us", s.pacing.run_jitter_p50_us},
          {"run_jitter_p99_us", s.pacing.run_jitter_p99_us},
          {"overruns", s.pacing.overruns},
          {"late_ticks", s.pacing.late_ticks},
          {"wakeups", s.pacing.wakeups},
          {"late_wakeups", s.pacing.late_wakeups},
          {"ticks", s.pacing.ticks},
          {"wake_latency_p50_us", s.pacing.wake_latency_p50_us},
          {"wake_latency_p99_us", s.pacing.wake_latency_p99_us},
          {"wake_latency_p999_us", s.pacing.wake_latency_p999_us},
          {"wake_latency_max_us", s.pacing.wake_latency_max_us},
          {"store_wait_s", s.pacing.store_wait_s},
          {"telemetry_dropped", s.telemetry_dropped},
          {"realtime_priority", s.realtime_priority},
          {"rig_cpu", s.rig_cpu >= 0 ? json(s.rig_cpu) : json(nullptr)},
          {"memory_locked", s.memory_locked},
          {"cpu_latency_target_held", s.cpu_latency_target_held},
          {"error", s.error.empty() ? json(nullptr) : json(s.error)}};
}

HttpResponse stopping(std::int64_t id) { return json_response(202, {{"run_id", id}, {"status", "stopping"}}); }

}  // namespace

HttpResponse Service::get_rig() {
  std::lock_guard<std::mutex> l(settings_m_);
  const RigStatus s = rig_.status();
  json settings = run::to_json(settings_);
  settings["target_realtime_factor"] = s.target_realtime_factor;
  return json_response(200, {{"settings", settings},
                             {"schema", json::parse(settings_schema_json(settings_).dump())},
                             {"kinds", control::kinds_json()},
                             {"live_settings", live_settings()},
                             {"next_run_settings", {"parameters", "estimation",
                                                    "plant_overrides", "duration_s", "seed", "sensor_noise"}},
                             {"status", rig_status_json(s)}});
}

HttpResponse Service::get_plant() {
  std::lock_guard<std::mutex> l(settings_m_);  // the next run's plant: defaults + plant_overrides
  return json_response(200, json::parse(model::to_json(run::plant_params_for(settings_, "rig settings")).dump()));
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
  if (s.running && !p.live.empty()) rig_.change(RigChange{p.live, false, {}});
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

HttpResponse Service::stop_run(std::int64_t id) {
  const RigStatus s = rig_.status();
  if (s.running && s.run_id == id) {
    RigChange c;
    c.stop = true;
    rig_.change(c);
    return stopping(id);
  }
  if (stop_batch_run(id)) return stopping(id);
  std::lock_guard<std::mutex> l(store_m_);
  if (!store_.get_run(id)) return problem(404, "", "no run " + std::to_string(id));
  return problem(409, "", "run " + std::to_string(id) + " is not running");
}

std::vector<std::string> Service::next_run_columns() {
  std::lock_guard<std::mutex> l(settings_m_);
  return run::sample_columns(settings_);
}

}  // namespace hydroarm::server
