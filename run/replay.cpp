#include "run/replay.hpp"

#include "run/closed_loop.hpp"
#include "run/experiment.hpp"

namespace hydroarm::run {

nlohmann::ordered_json replay_file(const nlohmann::json& config, const std::vector<RecordedChange>& changes,
                                   std::optional<double> ended_at_s, const std::string& source) {
  nlohmann::json file = config;
  const nlohmann::json own = config.contains("events") ? config["events"] : nlohmann::json::array();
  nlohmann::json live = nlohmann::json::array();
  for (const RecordedChange& c : changes) {
    nlohmann::json ev = event_file_json(c.kind, c.t_s, c.data);
    if (!ev.is_null()) live.push_back(std::move(ev));  // "rejected" changed nothing
  }
  // One list in the order the loop applied them at a tick: the file's events at t = 0 in the
  // constructor before any live change, at a later tick the live changes (taken before the step)
  // before the file's events (applied inside it).
  nlohmann::json events = nlohmann::json::array();
  std::size_t i = 0, j = 0;
  auto t_of = [](const nlohmann::json& e) { return e.at("t_s").get<double>(); };
  while (i < own.size() || j < live.size()) {
    bool take_own;
    if (i == own.size()) take_own = false;
    else if (j == live.size()) take_own = true;
    else if (t_of(own[i]) == t_of(live[j])) take_own = t_of(own[i]) <= 1e-12;
    else take_own = t_of(own[i]) < t_of(live[j]);
    events.push_back(take_own ? own[i++] : live[j++]);
  }
  file["events"] = events;
  if (ended_at_s) {
    // A stopped run: it ran this long. Its file events past that time never happened.
    file["duration_s"] = *ended_at_s;
    nlohmann::json kept = nlohmann::json::array();
    for (const auto& e : events)
      if (t_of(e) <= *ended_at_s) kept.push_back(e);
    file["events"] = kept;
  }
  // Read back strictly: the file loads, and it is written with whole values (Event).
  return to_json(experiment_from_json(file, source));
}

}  // namespace hydroarm::run
