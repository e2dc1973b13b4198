#pragma once
// The rig settings' schema (GET /api/rig "schema"): for every leaf path of the settings, what the
// parser enforces (type, the effective min and max, unit, enum values: run::settings_schema, the
// same declarations JsonIn reads with) and what a person reads (label, the paper's symbol,
// description: server/settings_descriptions.json, compiled in) and when a change applies
// ("live" or "next run"). Per-joint fields of trajectory.joints are listed per index, with the
// paths the parser's errors name ("trajectory.joints[0].amplitude_rad"); labels count joints
// from 1 ("joint 1 (swing) amplitude"). A vector's min and max are per entry.

#include <nlohmann/json.hpp>

#include "run/experiment.hpp"

namespace hydroarm::server {

nlohmann::ordered_json settings_schema_json(const run::Experiment& settings);

// The descriptions file (server/settings_descriptions.json, compiled in).
const char* settings_descriptions_json_text();

}  // namespace hydroarm::server
