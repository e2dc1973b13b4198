// Fuzz target: one WebSocket client message -> server::apply_client_message (server/ws_protocol.hpp).
//
// Whatever the text: no exception, no sanitizer report, and the settings stay in their ranges
// (1 <= rate_hz <= 200 and finite, 1 <= every <= 1000); a message answered with an error leaves
// the settings as they were (the header's contract). Each input is applied twice: to the
// defaults and to non-default settings, so "unchanged" is checked against both.

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "fuzz/fuzz_check.hpp"
#include "server/ws_protocol.hpp"

using namespace hydroarm;

namespace {

std::string show(const server::WsClientSettings& s) {
  return "rate_hz = " + std::to_string(s.rate_hz) + ", every = " + std::to_string(s.every);
}

void apply(std::string_view text, server::WsClientSettings s) {
  const server::WsClientSettings before = s;
  std::optional<std::string> err;
  try {
    err = server::apply_client_message(text, s);
  } catch (const std::exception& ex) {
    fuzz::unexpected("apply_client_message", ex);
  }
  FUZZ_CHECK(std::isfinite(s.rate_hz) && s.rate_hz >= 1.0 && s.rate_hz <= 200.0, show(s));
  FUZZ_CHECK(s.every >= 1 && s.every <= 1000, show(s));
  if (err) {
    FUZZ_CHECK(s.rate_hz == before.rate_hz && s.every == before.every,
               "an error (\"" + *err + "\") changed the settings: " + show(before) + " -> " + show(s));
    FUZZ_CHECK(!err->empty(), "an empty error text");
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  apply(text, server::WsClientSettings{});
  apply(text, server::WsClientSettings{7.5, 13});
  return 0;
}
