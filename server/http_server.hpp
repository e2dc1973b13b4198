#pragma once
// HTTP + WebSocket transport (Boost.Beast) for a Service, on one port: /ws upgrades to the live
// stream, everything else goes to Service::handle. Beast stays inside http_server.cpp.
//
// WebSocket /ws: a `hello` on connect (schema version, channels, current run, columns), then
// `telemetry` frames at 50 Hz by default (a client may send {"type": "subscribe", "rate_hz": R,
// "every": N}: R in [1, 200] frames/s, every N-th control-rate sample) carrying every sample since
// the previous frame (or every N-th), `run_status` messages when the rig's run changes, and
// `event` messages ({"type": "event", "run_id", "t_s", "kind", "data"}) for each change applied.
// Each client has a bounded queue (64 frames) with one write outstanding; a client that does not
// keep up loses frames (counted and reported in each frame as `dropped`), and one whose queue
// stays full for 5 s is disconnected. Beast's websocket timeouts send pings and drop dead peers.

#include <memory>
#include <string>

#include "server/service.hpp"

namespace hydroarm::server {

class HttpServer {
 public:
  HttpServer(Service& service, const std::string& host, unsigned short port);
  ~HttpServer();
  // Runs the event loop on the calling thread until stop() (or SIGINT/SIGTERM if handle_signals).
  void run(bool handle_signals);
  void stop();
  unsigned short port() const;  // the bound port (useful with port 0)

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace hydroarm::server
