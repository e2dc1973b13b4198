#pragma once
// PATCH /api/rig parsed and validated once into a typed patch: the settings after it (strict,
// as an experiment file, and startable), the live change a running loop takes at its next tick,
// the target real-time factor, and the echo the API answers with. Nothing here touches the rig,
// so a bad patch changes nothing.

#include <optional>
#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "model/json_fields.hpp"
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

// One bad field of a patch: the field's path as the errors name it and the full message.
struct FieldProblem {
  std::string field;
  std::string detail;
};

// Every bad field of a patch at once (the dashboard marks each input). what() is the first one's
// message with the count of the others, " (and 2 more errors)".
class FieldErrors : public FieldError {
 public:
  explicit FieldErrors(std::vector<FieldProblem> errors);
  const std::vector<FieldProblem>& errors() const { return errors_; }

 private:
  std::vector<FieldProblem> errors_;
};

// Throws FieldErrors naming every bad field (a value out of range, an unknown key, settings no
// run could start from: q0_rad outside the strokes, a payload over the arm's limit, bad gains).
// Each leaf of the patch (objects recurse; arrays are leaves taken whole) is first validated on
// its own against `settings`, then with the leaves that passed alone (so a leaf that needs
// another, payload0_kg above the old payload_max_kg with a new one, is no error); a patch whose
// leaves all pass but that fails as a whole reports that one (cross-field) error.
RigPatch parse_rig_patch(const nlohmann::json& patch, const run::Experiment& settings);

}  // namespace hydroarm::server
