#include "server/ws_frames.hpp"

#include <algorithm>
#include <cmath>

#include <nlohmann/json.hpp>

namespace hydroarm::server {

bool frame_due(std::uint64_t prev, std::uint64_t tick, double rate_hz) {
  const auto steps = [rate_hz](std::uint64_t n) { return std::floor(static_cast<double>(n) * rate_hz / kTickHz); };
  return tick > prev && steps(tick) != steps(prev);
}

bool send_now(std::uint64_t cursor, std::uint64_t fresh_from, std::uint64_t end, std::uint64_t every,
              std::uint64_t waited_ticks, double rate_hz) {
  if (static_cast<double>(waited_ticks) * rate_hz >= kTickHz) return true;
  const std::uint64_t from = std::max(cursor, fresh_from);
  const std::uint64_t first = from + (every - from % every) % every;  // the first kept sample from there
  return first < end;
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
