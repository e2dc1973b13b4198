#pragma once
// The server's sinks of a run (run::SampleSink, driven by run::Runner): the SQLite store (through
// db::StoreWriter) and the telemetry stream (TelemetryRing + the event feed). run/ does not see
// db/, so they live here; the rig and the batch pool hand them to their Runner.

#include <cstddef>
#include <cstdint>
#include <deque>
#include <mutex>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "db/run_store.hpp"
#include "run/runner.hpp"

namespace hydroarm::server {

class TelemetryRing;  // server/rig.hpp

// A run's samples and events into the store. Two modes:
//  - RealTime (the rig): the tick never waits. Stored samples (every store_every-th, seq 0
//    always) go to the writer in batches of kBatch through try_append; a refused batch stays in a
//    local backlog, retried next tick; past kBacklogMax samples the run ends "error" (stored
//    samples are never dropped silently). Faster than real time (the pacing's target 0 or > 1)
//    the sink waits for the store once the backlog passes kThrottleBacklog (waited_s(): the
//    Runner restarts its pacing after it and reports it as store_wait_s); no progress for
//    kStoreWaitMax ends the run "error". Events go with try_event, retried each tick while the
//    writer is busy (none is lost).
//  - Batch (the batch pool): samples collect up to kBatchChunk rows, then the sink waits for the
//    writer (a batch run has no deadline).
// Either mode: a write failure the writer reports for this run (error_of) ends the run "error"
// with its message. drain() hands over what is left (waiting); end() stores the run's status,
// summary and error (StoreWriter::finish).
class StoreSink : public run::SampleSink {
 public:
  enum class Mode { RealTime, Batch };
  static constexpr std::size_t kBatch = 50;          // samples per real-time hand-off
  static constexpr std::size_t kBacklogMax = 20000;  // real-time backlog before the run ends "error"
  // Faster than real time there is no deadline to keep: past this backlog the loop waits for the
  // store (the server's took ~35-45x the control rate beside its batch runs; db/README.md) instead
  // of outrunning it into an error.
  static constexpr std::size_t kThrottleBacklog = 10 * kBatch;
  static constexpr double kStoreWaitMaxS = 30.0;     // no progress this long: the store is stuck
  static constexpr std::size_t kBatchChunk = 5000;   // rows per batch-mode hand-off

  StoreSink(db::StoreWriter& writer, std::int64_t run_id, int store_every, const run::Pacing& pacing, Mode mode);

  void begin(const std::vector<std::string>& columns) override;
  bool sample(std::int64_t seq, const std::vector<double>& row) override;
  void event(double t_s, const std::string& kind, const nlohmann::json& data) override;
  void drain() override;
  void end(const std::string& status, const std::string& error, const nlohmann::ordered_json& summary) override;
  std::string error() const override { return error_; }
  double waited_s() const override { return waited_s_; }

 private:
  bool hand_off();         // real-time: false = the run must end "error"
  void flush_events(bool wait);
  void flush_samples();    // waits until the writer took `pending_`

  db::StoreWriter& writer_;
  std::int64_t run_id_;
  int store_every_;
  const run::Pacing& pacing_;
  Mode mode_;
  std::size_t ncols_ = 0;
  std::vector<double> pending_;  // rows not yet handed over; a buffer the writer recycles
  std::int64_t pending_first_ = 0;
  double waited_s_ = 0.0;
  std::string error_;
  struct UnstoredEvent {
    double t_s;
    std::string kind;
    nlohmann::json data;
  };
  std::deque<UnstoredEvent> unstored_events_;
};

// Applied changes for the stream ({"run_id", "t_s", "kind", "data"}): the loop publishes without
// waiting (try_lock; the stream may miss one, the store does not), the broadcaster drains.
class EventFeed {
 public:
  void try_publish(std::int64_t run_id, double t_s, const std::string& kind, const nlohmann::json& data);
  std::vector<nlohmann::json> drain();

 private:
  std::mutex m_;
  std::vector<nlohmann::json> events_;  // at most kMax
  static constexpr std::size_t kMax = 1000;
};

// A run's samples into the telemetry ring (each tick's, from the first tick on: the t = 0 sample
// is stored, not streamed, as before the Runner) and its events into the feed. Never waits; a
// full ring drops (TelemetryRing counts it); never fails.
class TelemetrySink : public run::SampleSink {
 public:
  TelemetrySink(TelemetryRing& ring, EventFeed& events, std::int64_t run_id)
      : ring_(ring), events_(events), run_id_(run_id) {}
  bool sample(std::int64_t seq, const std::vector<double>& row) override;
  void event(double t_s, const std::string& kind, const nlohmann::json& data) override {
    events_.try_publish(run_id_, t_s, kind, data);
  }

 private:
  TelemetryRing& ring_;
  EventFeed& events_;
  std::int64_t run_id_;
};

}  // namespace hydroarm::server
