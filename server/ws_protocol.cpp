#include "server/ws_protocol.hpp"

#include <cmath>

#include "model/json_fields.hpp"

namespace hydroarm::server {

using nlohmann::json;

std::optional<std::string> apply_client_message(std::string_view text, WsClientSettings& s) {
  json m;
  try {
    m = parse_json_text(std::string(text), "message");
  } catch (const FieldError& e) {
    return e.what();
  }
  if (!m.is_object() || !m.contains("type") || !m["type"].is_string())
    return "message: expected a JSON object with a string field 'type' (allowed: \"subscribe\")";
  if (m["type"] != "subscribe") return "message: field 'type' is not allowed; expected \"subscribe\"";
  WsClientSettings next = s;
  for (auto it = m.begin(); it != m.end(); ++it) {
    const std::string& key = it.key();
    const json& v = *it;
    if (key == "type") continue;
    // Range checks on the double before any conversion: a cast of 1e20 to int is undefined.
    const bool number = v.is_number() && std::isfinite(v.get<double>());
    if (key == "rate_hz") {
      if (!number || v.get<double>() < kWsMinRateHz || v.get<double>() > kWsMaxRateHz)
        return "message: field 'rate_hz' = " + v.dump(-1, ' ', false, json::error_handler_t::replace) +
               " must be a number in [1, 200] frames/s";
      next.rate_hz = v.get<double>();
    } else if (key == "every") {
      if (!number || v.get<double>() < 1 || v.get<double>() > kWsMaxEvery || std::floor(v.get<double>()) != v.get<double>())
        return "message: field 'every' = " + v.dump(-1, ' ', false, json::error_handler_t::replace) +
               " must be an integer in [1, 1000] (every N-th sample)";
      next.every = static_cast<int>(v.get<double>());
    } else {
      return "message: field " + json(key).dump(-1, ' ', false, json::error_handler_t::replace) +
             " is not a known field (allowed: type, rate_hz, every)";
    }
  }
  s = next;
  return std::nullopt;
}

}  // namespace hydroarm::server
