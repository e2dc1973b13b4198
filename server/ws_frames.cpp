#include "server/ws_frames.hpp"

#include <cmath>

#include <nlohmann/json.hpp>

namespace hydroarm::server {

bool frame_due(std::uint64_t prev, std::uint64_t tick, double rate_hz) {
  const auto steps = [rate_hz](std::uint64_t n) { return std::floor(static_cast<double>(n) * rate_hz / kTickHz); };
  return tick > prev && steps(tick) != steps(prev);
}

std::string telemetry_head_text(const TelemetryHead& h) {
  const nlohmann::json head = {{"type", "telemetry"},
                               {"run_id", h.run_id},
                               {"every", h.every},
                               {"newest_sample_wall_s", h.newest_sample_wall_s},
                               {"dropped", h.dropped},
                               {"skipped_samples", h.skipped_samples},
                               {"rig_dropped", h.rig_dropped},
                               {"realtime_factor", h.realtime_factor},
                               {"jitter_p99_us", h.jitter_p99_us}};
  std::string text = head.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
  text.pop_back();  // '}': the shared samples array goes in as the last member
  text += ",\"samples\":";
  return text;
}

}  // namespace hydroarm::server
