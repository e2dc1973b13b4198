#pragma once
// One Runner for every run (issue 10 item 2): the real-time rig (server/rig.cpp), the batch pool
// (server/service.cpp) and `hydroarm-sim run` (tools/run_experiment.cpp) all drive their
// ClosedLoop through it. Per control tick:
//   change source (at the tick boundary: live changes, stop) -> step -> flatten the sample once
//   -> every sink in order -> pacing (wall clock at the target real-time factor, or none).
// What differs between the three is only which sinks they hand it (CSV files, the SQLite store,
// the telemetry stream), which change source, and the pacing they set.
//
// The tick path allocates nothing after the loop's first ticks (tests/test_realtime_alloc.cpp):
// the row is flattened into a buffer that keeps its capacity, the sinks are a fixed list, the
// pacing and jitter statistics are preallocated. A live change allocates (it is rare).

#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "run/closed_loop.hpp"

namespace hydroarm::run {

// The pacing policy: the target real-time factor, 0 = as fast as possible. The owner may change
// it while the run goes on (another thread); the Runner reads it once per tick and restarts its
// pacing from the current instant when it changed (no catching up on the past).
struct Pacing {
  std::atomic<double> target_rtf{0.0};
};

// Jitter statistics with O(1) work per tick: over a sliding window (a ring of the last values and
// its histogram) and over the whole run (a second histogram); 1 us bins, values beyond the last
// bin count in it; percentiles scan the bins.
class JitterWindow {
 public:
  JitterWindow(std::size_t window, std::size_t bins_us)
      : ring_(window, 0), hist_(bins_us + 1, 0), run_hist_(bins_us + 1, 0) {}
  void add(double jitter_us);
  double percentile(double p) const { return percentile_of(hist_, count_, p); }       // window
  double run_percentile(double p) const { return percentile_of(run_hist_, run_count_, p); }  // run
  double max_us() const { return max_us_; }

 private:
  static double percentile_of(const std::vector<std::uint64_t>& hist, std::uint64_t count, double p);
  std::vector<std::uint32_t> ring_;
  std::vector<std::uint64_t> hist_, run_hist_;
  std::size_t next_ = 0, count_ = 0;
  std::uint64_t run_count_ = 0;
  double max_us_ = 0.0;
};

// Where a run's samples, events and end go. Called on the Runner's thread only, in this order:
// begin, then sample/event interleaved as they happen, then drain, then end (always, also after
// a failure or a stop).
class SampleSink {
 public:
  virtual ~SampleSink() = default;
  virtual void begin(const std::vector<std::string>& columns) { (void)columns; }
  // Every sample the loop produces, seq 0 (t = 0) first, then one per control tick (seq = tick);
  // a sink decimates on its own. `row` is in the order of the columns and valid during the call.
  // false: the sink failed (error() says why) and the run ends "error"; the sinks after it in
  // the list do not get this sample.
  virtual bool sample(std::int64_t seq, const std::vector<double>& row) = 0;
  // A change the loop applied at a tick boundary (kind, the value as an experiment file writes
  // it), or "rejected" ({"change", "reason"}) for a part it refused. At t_s, before that tick's
  // sample.
  virtual void event(double t_s, const std::string& kind, const nlohmann::json& data) {
    (void)t_s, (void)kind, (void)data;
  }
  // The run is over: deliver what is still held (may wait). Before the wall time is taken.
  virtual void drain() {}
  // The run's end: status (completed | diverged | stopped | interrupted | error), its error
  // (empty unless "error" or "interrupted") and the summary (ClosedLoop::summary with the final status, and the pacing figures
  // when RunnerOptions::pacing_summary).
  virtual void end(const std::string& status, const std::string& error, const nlohmann::ordered_json& summary) {
    (void)status, (void)error, (void)summary;
  }
  virtual std::string error() const { return {}; }  // why sample() returned false
  // Wall time this sink has waited for its destination so far [s] (the store, faster than real
  // time): the Runner adds it to store_wait_s and restarts its pacing after a wait.
  virtual double waited_s() const { return 0.0; }
};

class Runner;

// The owner's voice at each tick boundary (on the Runner's thread): applies the changes queued
// since the last tick with Runner::apply and may read Runner::stats() (to publish a status);
// returns true to stop the run before the next tick. A real-time source must not wait (try_lock).
class ChangeSource {
 public:
  virtual ~ChangeSource() = default;
  virtual bool poll(Runner& runner) = 0;
  // Why the stop poll() asked for is an interruption (the server shutting down): non-empty, the
  // run ends "interrupted" with this as its error, so it is not taken for an operator's stop.
  virtual std::string interruption() const { return {}; }
};

// A stop flag as a change source (hydroarm-sim's SIGINT, a batch run's cancel).
class StopFlag : public ChangeSource {
 public:
  explicit StopFlag(const std::atomic<bool>& stop) : stop_(stop) {}
  bool poll(Runner&) override { return stop_.load(std::memory_order_relaxed); }

 private:
  const std::atomic<bool>& stop_;
};

struct RunnerStats {
  std::int64_t ticks = 0;
  double sim_time_s = 0.0;
  double wall_time_s = 0.0;       // since run() began
  double realtime_factor = 0.0;   // sim_time_s / wall_time_s
  double jitter_p50_us = 0.0, jitter_p99_us = 0.0, jitter_max_us = 0.0;  // over the last 10 000 ticks
  double run_jitter_p50_us = 0.0, run_jitter_p99_us = 0.0;                // over the whole run
  std::uint64_t overruns = 0;     // ticks that ended more than a period after their due time
  // Wake-up latency (paced runs), cyclictest's measure: how long after its absolute due time the
  // loop actually began each tick (woken by clock_nanosleep, or found already past due after an
  // overlong tick), over the whole run. A late tick began more than one period after its due time.
  std::uint64_t late_ticks = 0;
  // The same counted as cyclictest counts (like with like, bench/rt_loop.py): cyclictest skips
  // the due times that passed while it was held up, so one stall is one late wake-up, whereas the
  // rig runs every missed tick (the simulation keeps step with the wall clock) and a 5 ms stall
  // makes about 4 late ticks. A wake-up is a tick whose due time was still ahead when the
  // previous tick began (not a catch-up tick); a late wake-up is one over a period late.
  std::uint64_t wakeups = 0, late_wakeups = 0;
  double wake_latency_p50_us = 0.0, wake_latency_p99_us = 0.0, wake_latency_p999_us = 0.0, wake_latency_max_us = 0.0;
  double store_wait_s = 0.0;      // time the sinks waited for their destination (waited_s)
};

struct RunResult {
  std::string status;  // completed | diverged | stopped | interrupted | error
  std::string error;   // the failing sink's message (or an exception's) for "error", the reason for "interrupted"
  nlohmann::ordered_json summary;
};

// Counters over every run of one owner (the rig), for monitoring (the server's /metrics): the
// Runner bumps them each tick with relaxed atomic adds (never a lock, never an allocation) and
// any thread reads them. Jitter counts in fixed buckets (not cumulative; the last is beyond the
// last bound); its sum in nanoseconds.
struct LoopCounters {
  static constexpr std::array<double, 9> kJitterBoundsUs{10, 50, 100, 250, 500, 1000, 2500, 5000, 10000};
  std::atomic<std::uint64_t> ticks{0}, overruns{0}, jitter_sum_ns{0};
  std::array<std::atomic<std::uint64_t>, kJitterBoundsUs.size() + 1> jitter_buckets{};
  void add_jitter(double jitter_us);
};

struct RunnerOptions {
  // Adds jitter_p50_us, jitter_p99_us, jitter_max_us (over the whole run), overruns and
  // store_wait_s to the summary (the real-time rig's runs; batch and CLI summaries keep without).
  bool pacing_summary = false;
  LoopCounters* counters = nullptr;  // bumped each tick when given (must outlive the Runner)
};

class Runner {
 public:
  // The loop, sinks, pacing and source must outlive the Runner; `source` may be null.
  Runner(ClosedLoop& loop, std::vector<SampleSink*> sinks, const Pacing& pacing, ChangeSource* source,
         RunnerOptions options = {});

  // Runs to the end (completed, diverged, stopped by the source, or error: a sink failed or an
  // exception came out of the loop or a sink, its message in RunResult::error), then drains and
  // ends every sink. Once.
  RunResult run();

  // For ChangeSource::poll: applies a live change at this tick boundary, part by part
  // (ClosedLoop::apply); each applied part goes to every sink's event(), a refused one as
  // "rejected" with its reason.
  void apply(const LiveChange& c);

  ClosedLoop& loop() { return loop_; }
  std::int64_t ticks() const { return tick_; }  // control ticks done
  // The figures so far (the Runner's thread: ChangeSource::poll, or after run()).
  RunnerStats stats() const;

 private:
  bool deliver(std::int64_t seq);  // flattens the sample and hands it to every sink
  void pace();

  ClosedLoop& loop_;
  // The experiment the run started with: its columns stay the run's whatever switches live
  // (a switch to the baseline must not drop the friction columns).
  const Experiment exp_;
  std::vector<SampleSink*> sinks_;
  const Pacing& pacing_;
  ChangeSource* source_;
  RunnerOptions options_;
  std::vector<double> row_;
  std::string error_;
  // Pacing state.
  using clock = std::chrono::steady_clock;
  clock::time_point t0_, last_tick_, wall_t0_;
  double sim_t0_ = 0.0;
  double rtf_seen_ = 0.0;
  JitterWindow jitter_{10000, 20000};  // the last 10 s at 1 kHz; bins to 20 ms
  JitterWindow latency_{1000, 20000};  // wake-up latency (its run histogram is what counts)
  std::uint64_t overruns_ = 0, late_ticks_ = 0, wakeups_ = 0, late_wakeups_ = 0;
  double store_wait_s_ = 0.0;
  std::int64_t tick_ = 0;
  bool ran_ = false;
};

}  // namespace hydroarm::run
