#pragma once
// The real-time rig: one ClosedLoop run at wall-clock pace (target real-time factor, 0 = as fast
// as possible) on its own thread, driven by a run::Runner (run/runner.hpp: the pacing and its
// statistics) with the store and telemetry sinks (server/run_sinks.hpp). The loop never waits on
// the network or the disk:
//  - changes (payload, estimator, stop) are queued by the API and drained with try_lock at a
//    control-tick boundary (Rig::poll); each applied change is stored as an event of the run;
//  - telemetry leaves through a bounded ring (a slow consumer loses samples, counted);
//  - stored samples leave in batches through StoreWriter::try_append (never dropped: if the
//    store cannot keep up the run ends with status "error").
// The rig reports its actual real-time factor, control-period jitter (p50/p99/max) and deadline
// overruns (the Runner's figures).

#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <span>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "run/closed_loop.hpp"
#include "run/runner.hpp"
#include "db/run_store.hpp"
#include "server/run_sinks.hpp"

namespace hydroarm::server {

// Target real-time factors: 0 (as fast as possible) or in [kMinRealtimeFactor, kMaxRealtimeFactor].
// The loop takes changes (a stop too) at tick boundaries; at 0.01 a 1 ms tick lasts 10 ms of wall
// time. Slower factors would leave a stop waiting for minutes (1e-6: 1000 s a tick).
inline constexpr double kMinRealtimeFactor = 0.01, kMaxRealtimeFactor = 1000.0;
inline bool valid_realtime_factor(double rtf) {
  return rtf == 0.0 || (rtf >= kMinRealtimeFactor && rtf <= kMaxRealtimeFactor);  // false for NaN
}

// One telemetry sample (the stored columns) with its run.
struct TelemetrySample {
  std::int64_t run_id = 0;
  std::vector<double> values;
  double wall_s = 0.0;  // system clock [s since the epoch] when the loop produced it (latency)
};

// Values a telemetry slot holds without allocating (a run's sample has 39-45 columns).
inline constexpr std::size_t kTelemetrySlotValues = 64;

// Bounded hand-off from the loop to the stream: a lock-free single-producer (the loop) /
// single-consumer (the broadcaster) ring. The producer never waits; it drops a sample (counted)
// only when the ring is full. The slots are preallocated and keep their capacity, so the loop
// neither allocates nor frees memory the consumer thread allocated.
class TelemetryRing {
 public:
  explicit TelemetryRing(std::size_t capacity);
  bool push(std::int64_t run_id, std::span<const double> values, double wall_s);  // the loop thread only
  std::vector<TelemetrySample> drain();  // one consumer thread only; copies out, oldest first
  std::uint64_t dropped() const { return dropped_.load(); }

 private:
  std::vector<TelemetrySample> slots_;  // one slot stays empty to tell full from empty
  std::atomic<std::size_t> head_{0}, tail_{0};
  std::atomic<std::uint64_t> dropped_{0};
};

struct RigStatus {
  bool running = false;
  std::int64_t run_id = 0;
  std::string status;  // running | completed | diverged | stopped | error | idle
  std::string controller, estimator;  // of the running (or last) run, after live switches
  double target_realtime_factor = 1.0;
  // The Runner's figures (sim time, real-time factor, jitter over the last 10 s and the run,
  // overruns, store_wait_s), published every 100 ticks and at the end.
  run::RunnerStats pacing;
  std::uint64_t telemetry_dropped = 0;
  bool realtime_priority = false;  // the loop thread runs SCHED_FIFO
  int rig_cpu = -1;                // the CPU the loop thread is pinned to (-1: not pinned)
  bool memory_locked = false;      // the process's memory is locked (mlockall)
  bool cpu_latency_target_held = false;  // the run holds the CPUs' wake-up latency target (PM QoS)
  std::string error;
};

struct RigChange {
  run::LiveChange live;  // applied part by part at the next tick (ClosedLoop::apply)
  bool stop = false;
  std::string interruption;  // with stop: the run ends "interrupted" with this reason (server shutdown)
};

// Why a run ended "interrupted": the server stopped (SIGTERM, the Service destroyed) while it
// ran or waited in the batch queue. A run left "running" by a process that died is marked at
// the next start (db::RunStore::mark_interrupted).
inline constexpr const char* kServerStoppedReason = "the server stopped while the run was running";
inline constexpr const char* kServerStoppedQueuedReason = "the server stopped before the run started";

// The rig's loop is a run::Runner with the store and telemetry sinks (server/run_sinks.hpp); the
// rig is its change source (the queued RigChanges, drained with try_lock at tick boundaries) and
// publishes the Runner's figures as its status every 100 ticks.
class Rig : private run::ChangeSource {
 public:
  Rig(db::StoreWriter& writer, db::RunStore& store, std::mutex& store_mutex, std::size_t telemetry_capacity);
  ~Rig();  // interrupt()

  // Starts a run of `e` (throws std::invalid_argument if one is active). Returns the run id.
  std::int64_t start(const run::Experiment& e, double target_rtf, int store_every);
  // Queued, applied at the next tick boundary.
  void change(const RigChange& c);
  void set_target_realtime_factor(double rtf);
  // Blocks until the active run (if any) has ended.
  void join();
  // The server stops: a running run ends "interrupted" (kServerStoppedReason, not "stopped": no
  // operator stopped it); joins.
  void interrupt();
  RigStatus status() const;
  TelemetryRing& telemetry() { return telemetry_; }
  // Changes applied by the loop since the last call, as {"run_id", "t_s", "kind", "data"}.
  std::vector<nlohmann::json> drain_events();
  std::vector<std::string> columns() const;
  bool realtime_priority() const { return realtime_priority_; }
  // Ticks, overruns and the jitter buckets over every run since the rig was built (lock-free;
  // read at any time: the server's /metrics).
  const run::LoopCounters& loop_counters() const { return loop_counters_; }

 private:
  void loop(run::Experiment e, std::int64_t run_id, int store_every);
  bool poll(run::Runner& runner) override;  // the loop thread, at each tick boundary
  std::string interruption() const override { return interruption_; }

  db::StoreWriter& writer_;
  db::RunStore& store_;
  std::mutex& store_mutex_;
  TelemetryRing telemetry_;
  std::thread thread_;
  std::atomic<bool> active_{false};
  std::atomic<bool> realtime_priority_{false};
  std::atomic<int> rig_cpu_{-1};
  std::atomic<bool> cpu_latency_held_{false};
  run::LoopCounters loop_counters_;
  run::Pacing pacing_;  // the target real-time factor, read by the Runner each tick
  mutable std::mutex status_m_;
  RigStatus status_;
  std::vector<std::string> columns_;
  std::mutex change_m_;
  std::vector<RigChange> changes_;
  std::string interruption_;  // the loop thread's: the stop's reason, if it is an interruption
  EventFeed events_;  // for the stream; the store sink has its own copy
};

}  // namespace hydroarm::server
