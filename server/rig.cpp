#include "server/rig.hpp"

#include <pthread.h>
#include <sched.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <stdexcept>

#include "control/arc.hpp"
#include "control/registry.hpp"
#include "run/realtime.hpp"

namespace hydroarm::server {

TelemetryRing::TelemetryRing(std::size_t capacity) : slots_(capacity + 1) {
  // Sized here, on the constructing thread: the loop must not allocate a slot on its first use
  // (with 20 000 slots that was 20 s of one malloc per tick, seen as mprotect calls by strace).
  for (auto& s : slots_) s.values.reserve(kTelemetrySlotValues);
}

bool TelemetryRing::push(std::int64_t run_id, std::span<const double> values, double wall_s) {
  const std::size_t tail = tail_.load(std::memory_order_relaxed);
  const std::size_t next = (tail + 1) % slots_.size();
  if (next == head_.load(std::memory_order_acquire)) {  // full: the consumer is behind
    dropped_.fetch_add(1, std::memory_order_relaxed);
    return false;
  }
  TelemetrySample& slot = slots_[tail];
  slot.run_id = run_id;
  slot.values.assign(values.begin(), values.end());  // the slot keeps its capacity: no allocation
  slot.wall_s = wall_s;
  tail_.store(next, std::memory_order_release);  // publishes the slot
  return true;
}

std::vector<TelemetrySample> TelemetryRing::drain() {
  std::vector<TelemetrySample> out;
  std::size_t head = head_.load(std::memory_order_relaxed);
  const std::size_t tail = tail_.load(std::memory_order_acquire);
  out.reserve((tail + slots_.size() - head) % slots_.size());
  for (; head != tail; head = (head + 1) % slots_.size()) out.push_back(slots_[head]);  // copies
  head_.store(head, std::memory_order_release);  // hands the slots back to the producer
  return out;
}

Rig::Rig(db::StoreWriter& writer, db::RunStore& store, std::mutex& store_mutex, std::size_t telemetry_capacity)
    : writer_(writer), store_(store), store_mutex_(store_mutex), telemetry_(telemetry_capacity) {
  status_.status = "idle";
  pacing_.target_rtf = 1.0;
}

Rig::~Rig() { interrupt(); }

void Rig::interrupt() {
  RigChange c;
  c.stop = true;
  c.interruption = kServerStoppedReason;
  change(c);
  join();
}

std::int64_t Rig::start(const run::Experiment& e, double target_rtf, int store_every) {
  if (active_.exchange(true)) throw std::invalid_argument("a run is already active on the rig");
  join();  // a finished previous thread
  std::int64_t id = 0;
  try {
    // Validate by building the loop once before creating the run.
    run::ClosedLoop probe(e, "experiment");
    std::lock_guard<std::mutex> l(store_mutex_);
    id = store_.create_run("realtime", run::to_json(e), run::sample_columns(e), store_every,
                           control::effective_estimator(e.controller, e.estimator));
  } catch (...) {
    active_ = false;
    throw;
  }
  {
    std::lock_guard<std::mutex> l(status_m_);
    status_ = RigStatus{};
    status_.running = true;
    status_.run_id = id;
    status_.status = "running";
    status_.controller = e.controller;
    status_.estimator = e.estimator;
    status_.target_realtime_factor = target_rtf;
    columns_ = run::sample_columns(e);
  }
  pacing_.target_rtf = target_rtf;
  {
    std::lock_guard<std::mutex> l(change_m_);
    changes_.clear();
  }
  interruption_.clear();  // the previous run's thread has ended (join above)
  thread_ = std::thread([this, e, id, store_every] { loop(e, id, store_every); });
  return id;
}

void Rig::change(const RigChange& c) {
  std::lock_guard<std::mutex> l(change_m_);
  changes_.push_back(c);
}

std::vector<nlohmann::json> Rig::drain_events() { return events_.drain(); }

void Rig::set_target_realtime_factor(double rtf) {
  pacing_.target_rtf = rtf;
  std::lock_guard<std::mutex> l(status_m_);
  status_.target_realtime_factor = rtf;
}

void Rig::join() {
  if (thread_.joinable()) thread_.join();
}

RigStatus Rig::status() const {
  std::lock_guard<std::mutex> l(status_m_);
  RigStatus s = status_;
  s.telemetry_dropped = const_cast<TelemetryRing&>(telemetry_).dropped();
  s.realtime_priority = realtime_priority_;
  s.rig_cpu = rig_cpu_;
  s.memory_locked = run::rt::memory_locked();
  s.cpu_latency_target_held = cpu_latency_held_;
  return s;
}

std::vector<std::string> Rig::columns() const {
  std::lock_guard<std::mutex> l(status_m_);
  return columns_;
}

bool Rig::poll(run::Runner& runner) {
  bool stop = false;
  {
    std::unique_lock<std::mutex> l(change_m_, std::try_to_lock);  // never blocking
    if (l.owns_lock() && !changes_.empty()) {
      for (const RigChange& c : changes_) {
        if (c.stop) {
          stop = true;
          if (!c.interruption.empty()) interruption_ = c.interruption;
        }
        // Each part on its own: one the running loop refuses becomes a "rejected" event, the rest
        // apply (the service checks what it can before queuing; this keeps the loop alive
        // whatever comes). An applied part is stored with its value as the experiment file writes
        // it (the same JSON PATCH /api/rig echoes), so GET /api/runs/{id}/experiment can replay it
        // as a timed event.
        runner.apply(c.live);
        std::lock_guard<std::mutex> sl(status_m_);  // rare: a change, not a tick
        status_.controller = runner.loop().experiment().controller;
        status_.estimator = runner.loop().experiment().estimator;
      }
      changes_.clear();
    }
  }
  if (runner.ticks() > 0 && runner.ticks() % 100 == 0) {
    std::unique_lock<std::mutex> l(status_m_, std::try_to_lock);  // never wait on a reader
    if (l.owns_lock()) {
      status_.pacing = runner.stats();
    }
  }
  return stop;
}

void Rig::loop(run::Experiment e, std::int64_t run_id, int store_every) {
  // The loop thread's set-up (run/realtime.hpp): named "hydroarm-rig", pinned to the rig's CPU
  // (--rig-cpu; the other threads were kept off it at start-up), real-time priority when the
  // process may have it (root or CAP_SYS_NICE: on two cores the store writer and the I/O thread
  // otherwise preempt the loop, measured p99 jitter ~1 ms), its stack prefaulted. Syscalls here,
  // once per run; none per tick but the sleep to the next deadline.
  const run::rt::RigThreadResult placed = run::rt::enter_rig_thread(run::rt::rig_priority());
  realtime_priority_ = placed.realtime_priority;
  rig_cpu_ = placed.cpu;
  // The CPUs kept out of slow idle states while the run goes on, as cyclictest keeps them.
  const run::rt::CpuLatencyTarget pm_qos(run::rt::cpu_latency_target_us());
  cpu_latency_held_ = pm_qos.held();
  run::ClosedLoop loop(e, "experiment");
  TelemetrySink telemetry(telemetry_, events_, run_id);
  StoreSink store(writer_, run_id, store_every, pacing_, StoreSink::Mode::RealTime);
  // Telemetry first: a sample reaches the stream even on the tick the store fails.
  run::Runner runner(loop, {&telemetry, &store}, pacing_, this, run::RunnerOptions{.pacing_summary = true, .counters = &loop_counters_});
  const run::RunResult r = runner.run();
  {
    std::lock_guard<std::mutex> l(status_m_);
    status_.running = false;
    status_.status = r.status;
    status_.pacing.sim_time_s = loop.sample().t_s;
    status_.error = r.error;
  }
  active_ = false;
}

}  // namespace hydroarm::server
