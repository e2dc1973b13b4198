#pragma once
// HTTP + WebSocket transport (Boost.Beast) for a Service, on one port: /ws upgrades to the live
// stream, everything else goes to Service::handle. Beast stays inside http_server.cpp (and the
// shared framing code in http_codec.hpp).
//
// WebSocket /ws: a `hello` on connect (schema version, channels, current run, columns), then
// `telemetry` frames at 50 Hz by default (a client may send {"type": "subscribe", "rate_hz": R,
// "every": N}: server/ws_protocol.hpp) carrying every sample since the previous frame (or every
// N-th, at most kMaxFrameSamples per frame: a client behind gets several frames),
// `run_status` messages when the rig's run changes, `event` messages for each change applied,
// `sweep_progress` messages as a sweep's members end (throttled by the service),
// and `error` messages answering a bad client message. A client offering the subprotocol
// foxglove.websocket.v1 (or foxglove.sdk.v1) gets it echoed and the Foxglove WebSocket protocol
// instead (server/foxglove_protocol.hpp; server/README.md), with the same queues and stall rule.
//
// Bounds that hold whatever clients do (HttpServerLimits):
//  - connections: at most max_connections (never more than the descriptor limit allows); at the
//    cap the longest-idle keep-alive HTTP connection is closed for the new one, and if none is
//    idle the new one is answered 503. Accept errors (EMFILE) back off instead of spinning.
//  - WebSocket sessions: at most max_ws_sessions; beyond, the handshake completes and the
//    session is closed with 1013 (try again later).
//  - per-session queue: at most ws_queue_bytes; the oldest frames not being written are dropped
//    (counted in `dropped`); frames share their samples text between sessions; a session whose
//    write has not completed for 5 s is disconnected (checked on a timer).
//  - client messages: at most kWsMaxMessageBytes (Beast closes with 1009 beyond).

#include <cstddef>
#include <memory>
#include <string>

#include "server/service.hpp"

namespace hydroarm::server {

struct HttpServerLimits {
  std::size_t max_connections = 512;   // HTTP and WebSocket together
  std::size_t max_ws_sessions = 256;
  std::size_t ws_queue_bytes = 512 * 1024;  // per session: ~0.5 s of every sample at 200 Hz
};

class HttpServer {
 public:
  HttpServer(Service& service, const std::string& host, unsigned short port, HttpServerLimits limits = {});
  ~HttpServer();
  // Runs the event loop on the calling thread until stop() (or SIGINT/SIGTERM if handle_signals).
  // One thread only: sessions and the broadcaster never run concurrently.
  void run(bool handle_signals);
  void stop();
  unsigned short port() const;  // the bound port (useful with port 0)
  const HttpServerLimits& limits() const;  // after clamping to the descriptor limit

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace hydroarm::server
