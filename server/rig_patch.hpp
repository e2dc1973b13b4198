#pragma once
// PATCH /api/rig parsed and validated once into a typed patch: the settings after it (strict,
// as an experiment file, and startable), the live change a running loop takes at its next tick,
// the target real-time factor, and the echo the API answers with. Nothing here touches the rig,
// so a bad patch changes nothing.

#include <optional>
#include <set>
#include <string>

#include <nlohmann/json.hpp>

#include "run/experiment.hpp"

namespace hydroarm::server {

// Settings a running loop takes at its next control tick (the rest wait for the next run).
const std::set<std::string>& live_settings();

struct RigPatch {
  run::Experiment next;                          // the rig's settings after the patch
  run::LiveChange live;                          // the patch's live parts, validated values
  std::optional<double> target_realtime_factor;  // 0 or [kMinRealtimeFactor, kMaxRealtimeFactor]
  nlohmann::json live_echo = nlohmann::json::object();      // live keys -> the validated values
  nlohmann::json next_run_echo = nlohmann::json::object();  // the keys that wait for the next run, as sent
};

// Throws FieldError naming the field (a value out of range, an unknown key, settings no run could
// start from: q0_rad outside the strokes, a payload over the arm's limit, bad gains).
RigPatch parse_rig_patch(const nlohmann::json& patch, const run::Experiment& settings);

}  // namespace hydroarm::server
