#pragma once
// Telemetry frames of the JSON protocol on /ws, as plain code (no sockets: unit-tested,
// tests/test_ws_frames.cpp). The broadcaster (http_server.cpp) ticks at kTickHz; a session is
// due on the ticks `frame_due` says, the same ticks for every session at the same rate, so all
// sessions with one subscription at the live edge get the same frame, and `TelemetryFrames`
// encodes it once per tick for all of them (head and samples; a session that differs in its
// `dropped`/`skipped_samples` gets its own head, the samples still shared).

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <tuple>
#include <vector>

namespace hydroarm::server {

inline constexpr int kTickHz = 1000;  // the broadcaster's timer: 1 ms, on absolute deadlines
inline constexpr int kFoxgloveTicks = 5;  // Foxglove sessions are served every 5th tick (200 Hz)

// Broadcaster ticks are numbered by wall time (tick n due n / kTickHz s after the server
// started). True when a session at `rate_hz` frames/s gets a frame on the tick `tick` that
// follows the tick `prev` (prev < tick; a late tick may skip numbers): when floor(n * rate /
// kTickHz) steps in (prev, tick]. So rate 50 is every 4th tick, a rate that does not divide
// kTickHz is spread evenly, a late I/O thread still sends `rate` frames a second (no frame is
// lost to a skipped tick), and every session at one rate is due on the same ticks (their frames
// coincide and are encoded once).
bool frame_due(std::uint64_t prev, std::uint64_t tick, double rate_hz);

// Whether a session's due frame goes out on this tick: when a sample it keeps (seq % every == 0,
// at or after its cursor) came in this tick (seq >= fresh_from; the buffer ends at `end`), so
// the frame's newest sample is fresh, not up to every - 1 samples old; or when it has waited
// `waited_ticks` of a whole frame period (1 / rate_hz) for one (a paused or ended run: whatever
// it has then). Sessions of one subscription at one cursor decide alike (their frames coincide).
bool send_now(std::uint64_t cursor, std::uint64_t fresh_from, std::uint64_t end, std::uint64_t every,
              std::uint64_t waited_ticks, double rate_hz);

// What a telemetry frame says besides its samples; `samples` is the rows as a JSON array.
struct TelemetryHead {
  std::int64_t run_id = 0;
  int every = 1;
  double newest_sample_wall_s = 0;
  std::uint64_t dropped = 0, skipped_samples = 0, rig_dropped = 0;
  double realtime_factor = 0, jitter_p99_us = 0;
};
// The frame's text without its samples and closing brace: `{..., "samples":`. The frame on the
// wire is head + samples + "}" (three buffers, nothing copied per session).
std::string telemetry_head_text(const TelemetryHead& h);

// One tick's frames by (first sample seq, decimation, end seq) and, for the heads, also the
// per-session counters: each encoded once, shared by every session that gets that frame.
class TelemetryFrames {
 public:
  struct Encoded {
    std::shared_ptr<const std::string> head, samples;
  };
  // `rows()` makes the samples array text, `head()` the TelemetryHead, each only when not cached.
  template <class Rows, class Head>
  Encoded get(std::uint64_t first, int every, std::uint64_t stop, std::uint64_t dropped, std::uint64_t skipped, Rows&& rows,
              Head&& head) {
    auto& samples = samples_[{first, every, stop}];
    if (!samples) samples = std::make_shared<const std::string>(rows());
    auto& text = heads_[{first, every, stop, dropped, skipped}];
    if (!text) text = std::make_shared<const std::string>(telemetry_head_text(head()));
    return {text, samples};
  }
  std::size_t encoded_samples() const { return samples_.size(); }
  std::size_t encoded_heads() const { return heads_.size(); }

 private:
  std::map<std::tuple<std::uint64_t, int, std::uint64_t>, std::shared_ptr<const std::string>> samples_;
  std::map<std::tuple<std::uint64_t, int, std::uint64_t, std::uint64_t, std::uint64_t>, std::shared_ptr<const std::string>>
      heads_;
};

}  // namespace hydroarm::server
