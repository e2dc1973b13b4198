// hydroarm-server: the real-time rig service (REST under /api, live stream at /ws, the dashboard
// from the web root), with the embedded SQLite run store.
//   hydroarm-server [--host 127.0.0.1] [--port 8080] [--db data/hydroarm.db] [--web-root web]
//                   [--experiment experiments/swing_diarc_ls.json] [--api-token T | $HYDROARM_API_TOKEN]
//                   [--realtime-factor 1.0] [--batch-workers 1] [--store-every 1]
//                   [--allowed-origin O,...] [--max-queued-seconds 3600] [--max-connections 512]
//                   [--max-ws-sessions 256] [--sweep-dir <db dir>/sweeps] [--max-sweep-seconds 1e6]
//                   [--sim-exe <this dir>/../tools/hydroarm-sim]
//                   [--rig-cpu auto|N] [--rig-priority P] [--cpu-latency-us US] [--no-cpu-placement] [--no-mlock]   (server/README.md: real-time)
// SIGINT/SIGTERM: the active run ends as "stopped" with every sample produced stored.

#include <cstdlib>
#include <iostream>
#include <stdexcept>

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include "run/realtime.hpp"
#include "server/http_server.hpp"

namespace {
// 127.0.0.0/8 or ::1 (the default bind address is loopback; the container binds 0.0.0.0).
bool is_loopback_address(const std::string& host) {
  return host == "::1" || host == "localhost" || host.rfind("127.", 0) == 0;
}
}  // namespace

int main(int argc, char** argv) {
  hydroarm::server::ServiceConfig cfg;
  std::string host = "127.0.0.1";
  unsigned short port = 8080;
  CLI::App app{"hydroarm-server: real-time DIARC rig service"};
  app.add_option("--host", host, "Address to bind (loopback by default)")->capture_default_str()->envname("HYDROARM_HOST");
  app.add_option("--port", port, "TCP port for HTTP and WebSocket")->capture_default_str()->envname("HYDROARM_PORT");
  app.add_option("--db", cfg.db_path, "SQLite run store")->capture_default_str()->envname("HYDROARM_DB");
  app.add_option("--web-root", cfg.web_root, "Static dashboard files")->capture_default_str();
  app.add_option("--experiment", cfg.experiment_path, "The rig's initial settings")->capture_default_str();
  app.add_option("--api-token", cfg.api_token, "Token required by state-changing requests")->envname("HYDROARM_API_TOKEN");
  app.add_option("--realtime-factor", cfg.target_realtime_factor, "Target real-time factor (0: as fast as possible)")
      ->check(CLI::Validator(
          [](std::string& v) {
            try {
              if (hydroarm::server::valid_realtime_factor(std::stod(v))) return std::string();
            } catch (const std::exception&) {
            }
            return "must be 0 (as fast as possible) or in [" + std::to_string(hydroarm::server::kMinRealtimeFactor) +
                   ", " + std::to_string(hydroarm::server::kMaxRealtimeFactor) + "], got " + v;
          },
          "0 or [0.01, 1000]"))
      ->capture_default_str()
      ->envname("HYDROARM_REALTIME_FACTOR");
  app.add_option("--batch-workers", cfg.batch_workers, "Threads for batch experiments")->check(CLI::Range(1, 64))->capture_default_str();
  app.add_option("--store-every", cfg.store_every, "Store every N-th control-rate sample")->check(CLI::Range(1, 1000))->capture_default_str();
  app.add_option("--allowed-origin", cfg.allowed_origins,
                 "Origin (scheme://host:port) besides the server's own that may send state-changing requests")
      ->envname("HYDROARM_ALLOWED_ORIGINS")
      ->delimiter(',');
  app.add_option("--max-queued-seconds", cfg.max_queued_experiment_s,
                 "Simulated seconds of batch experiments that may be queued or running at once")
      ->check(CLI::Range(1.0, 1e7))
      ->capture_default_str();
  app.add_option("--sweep-dir", cfg.sweep_dir, "Directory of the sweeps' directories (default: <db dir>/sweeps)");
  app.add_option("--max-sweep-seconds", cfg.max_sweep_seconds, "Simulated seconds one sweep may add up to (members x duration_s)")
      ->check(CLI::Range(1.0, 1e9))
      ->capture_default_str();
  app.add_option("--sim-exe", cfg.sim_executable,
                 "hydroarm-sim as Slurm nodes run it (default: beside this executable, build/tools/hydroarm-sim in a build tree)");
  hydroarm::server::HttpServerLimits limits;
  app.add_option("--max-connections", limits.max_connections,
                 "HTTP and WebSocket connections at once (also kept below the descriptor limit)")
      ->check(CLI::Range(1, 1 << 20))
      ->capture_default_str();
  app.add_option("--max-ws-sessions", limits.max_ws_sessions, "WebSocket sessions at once (beyond: close 1013)")
      ->check(CLI::Range(1, 1 << 20))
      ->capture_default_str();
  std::string rig_cpu = "auto";
  bool no_cpu_placement = false, no_mlock = false;
  app.add_option("--rig-cpu", rig_cpu, "CPU of the rig's loop thread; every other thread on the others (auto: the last CPU; no-op on one)")
      ->capture_default_str()
      ->envname("HYDROARM_RIG_CPU");
  int rig_priority = hydroarm::run::rt::kDefaultRigPriority;
  app.add_option("--rig-priority", rig_priority, "SCHED_FIFO priority of the rig's loop thread (when the process may have it)")
      ->check(CLI::Range(1, 99))
      ->capture_default_str();
  int cpu_latency_us = hydroarm::run::rt::kDefaultCpuLatencyTargetUs;
  app.add_option("--cpu-latency-us", cpu_latency_us,
                 "CPU wake-up latency target held during real-time runs (/dev/cpu_dma_latency, as cyclictest; 0: idle CPUs poll; -1: none)")
      ->check(CLI::Range(-1, 1000000))
      ->capture_default_str();
  app.add_flag("--no-cpu-placement", no_cpu_placement, "Leave every thread on every CPU");
  app.add_flag("--no-mlock", no_mlock, "Do not lock the process's memory (mlockall)");
  CLI11_PARSE(app, argc, argv);
  try {
    // Before any thread exists: the threads inherit the narrowed CPU mask and the locked memory.
    int requested_cpu = -1;
    if (rig_cpu != "auto") {
      const auto cpus = hydroarm::run::rt::parse_cpu_list(rig_cpu);
      if (cpus.size() != 1) throw std::invalid_argument("--rig-cpu takes one CPU (or auto), got " + rig_cpu);
      requested_cpu = cpus.front();
    }
    hydroarm::run::rt::set_rig_priority(rig_priority);
    hydroarm::run::rt::set_cpu_latency_target_us(cpu_latency_us);
    const auto placed = hydroarm::run::rt::place_process(requested_cpu, no_cpu_placement);
    spdlog::info("{}", placed.message);
    if (no_mlock) {
      spdlog::info("memory not locked (--no-mlock)");
    } else {
      const auto lock = hydroarm::run::rt::lock_memory();
      if (lock.locked) spdlog::info("{}", lock.message);
      else spdlog::warn("{}", lock.message);
    }
    cfg.loopback_hosts_only = is_loopback_address(host);
    hydroarm::server::Service service(cfg);
    if (service.interrupted_at_start() > 0)
      spdlog::warn("{} run(s) left running by a previous process marked interrupted", service.interrupted_at_start());
    hydroarm::server::HttpServer server(service, host, port, limits);
    spdlog::info("hydroarm-server {} on http://{}:{} (db {}, web root {}{})", hydroarm::server::kVersion, host,
                 server.port(), cfg.db_path, cfg.web_root, cfg.api_token.empty() ? "" : ", token required");
    spdlog::info("limits: {} connections, {} WebSocket sessions, {} KiB queued per session, {} s of queued batch work",
                 server.limits().max_connections, server.limits().max_ws_sessions,
                 server.limits().ws_queue_bytes / 1024, cfg.max_queued_experiment_s);
    server.run(true);
    spdlog::info("stopping the rig and draining the store");
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
    return 1;
  }
  spdlog::info("bye");
  return 0;
}
