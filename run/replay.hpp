#pragma once
// A run's record turned back into an experiment file that replays it (GET /api/runs/{id}/experiment):
// the experiment the run started from, its live changes as timed events, and, for a run that
// ended early (stopped), the duration it reached. `hydroarm-sim run` on that file gives the run's
// samples again, bit for bit (tests/test_service.cpp, tests/test_live_changes.cpp).

#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace hydroarm::run {

// A change as the rig stored it: ClosedLoop::apply's report (kind, data) at the tick t_s.
struct RecordedChange {
  double t_s = 0.0;
  std::string kind;
  nlohmann::json data;
};

// `config`: the experiment file the run started from (runs.config). `ended_at_s`: the simulated
// time a run that did not complete reached (its duration in the replay). Throws FieldError when
// the result does not load (it always should: the record is what the loop accepted).
nlohmann::ordered_json replay_file(const nlohmann::json& config, const std::vector<RecordedChange>& changes,
                                   std::optional<double> ended_at_s, const std::string& source);

}  // namespace hydroarm::run
