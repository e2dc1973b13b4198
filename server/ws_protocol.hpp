#pragma once
// What a WebSocket client may send on /ws, as a plain function (no sockets: unit-tested and
// fuzzed, fuzz/fuzz_ws_message.cpp). The only client message today:
//   {"type": "subscribe", "rate_hz": R, "every": N}   R in [1, 200] frames/s, N in [1, 1000]
// Both fields are optional; a message with any bad field changes nothing and is answered with
// an error naming the field, the value and the allowed range.

#include <cstddef>
#include <optional>
#include <string>
#include <string_view>

namespace hydroarm::server {

// Largest client message accepted (the subscribe message is ~50 bytes); Beast closes a
// connection whose message is longer with code 1009 (message too big).
inline constexpr std::size_t kWsMaxMessageBytes = 4096;
inline constexpr double kWsMinRateHz = 1.0, kWsMaxRateHz = 200.0;
inline constexpr int kWsMaxEvery = 1000;

struct WsClientSettings {
  double rate_hz = 50.0;  // telemetry frames per second
  int every = 1;          // every N-th control-rate sample
};

// Applies one client text message to `s`. Returns nullopt when applied, else the error to send
// back (then `s` is unchanged).
std::optional<std::string> apply_client_message(std::string_view text, WsClientSettings& s);

}  // namespace hydroarm::server
