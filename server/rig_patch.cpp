#include "server/rig_patch.hpp"

#include "model/json_fields.hpp"
#include "run/closed_loop.hpp"
#include "server/rig.hpp"

namespace hydroarm::server {

const std::set<std::string>& live_settings() {
  static const auto* k = new std::set<std::string>{  // never destroyed (threads may outlive static destruction)
      "payload_kg", "estimator", "faults", "gains", "baseline_gains", "trajectory", "controller", "target_realtime_factor"};
  return *k;
}

RigPatch parse_rig_patch(const nlohmann::json& patch_in, const run::Experiment& settings) {
  const std::string source = "PATCH /api/rig";
  if (!patch_in.is_object()) field_error(source, "(top level)", "must be a JSON object");
  nlohmann::json patch = patch_in;
  RigPatch p;
  if (patch.contains("target_realtime_factor")) {
    const nlohmann::json& v = patch["target_realtime_factor"];
    if (!v.is_number() || !valid_realtime_factor(v.get<double>()))
      field_error(source, "target_realtime_factor",
                  "= " + v.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace) +
                      " must be 0 (as fast as possible) or a number in [" + format_number(kMinRealtimeFactor) + ", " +
                      format_number(kMaxRealtimeFactor) + "]");
    p.target_realtime_factor = v.get<double>();
    patch.erase("target_realtime_factor");
  }
  // The whole new settings, strictly, as an experiment file; then what a start would refuse.
  nlohmann::json j = nlohmann::json::parse(run::to_json(settings).dump());
  model::merge_overrides(j, patch);
  p.next = run::experiment_from_json(j, source);
  run::check_startable(p.next, source);

  const nlohmann::ordered_json n = run::to_json(p.next);
  for (const auto& key : live_settings())
    if (patch.contains(key)) p.live_echo[key] = nlohmann::json::parse(n[key].dump());
  if (p.target_realtime_factor) p.live_echo["target_realtime_factor"] = *p.target_realtime_factor;
  for (auto it = patch.begin(); it != patch.end(); ++it)
    if (!live_settings().count(it.key())) p.next_run_echo[it.key()] = *it;
  auto& c = p.live;
  if (patch.contains("payload_kg")) c.payload_kg = p.next.payload_kg;
  if (patch.contains("estimator")) c.estimator = p.next.estimator;
  if (patch.contains("faults")) c.faults = p.next.faults;
  if (patch.contains("controller")) c.controller = p.next.controller;
  if (patch.contains("trajectory")) c.trajectory = p.next.trajectory;
  if (patch.contains("gains") || patch.contains("baseline_gains")) {
    c.gains = p.next.arc;
    c.baseline_gains = p.next.baseline;
  }
  return p;
}

}  // namespace hydroarm::server
