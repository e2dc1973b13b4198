#include "server/rig.hpp"

#include <pthread.h>
#include <sched.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <stdexcept>

#include "control/arc.hpp"
#include "control/registry.hpp"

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

void JitterWindow::add(double j) {
  const auto bin = static_cast<std::uint32_t>(std::min<double>(std::max(j, 0.0), static_cast<double>(hist_.size() - 1)));
  if (count_ == ring_.size()) {
    --hist_[ring_[next_]];
  } else {
    ++count_;
  }
  ring_[next_] = bin;
  ++hist_[bin];
  ++run_hist_[bin];
  ++run_count_;
  next_ = (next_ + 1) % ring_.size();
  max_us_ = std::max(max_us_, j);
}

double JitterWindow::percentile_of(const std::vector<std::uint64_t>& hist, std::uint64_t count, double p) {
  if (count == 0) return 0.0;
  const auto target = static_cast<std::uint64_t>(std::ceil(p * static_cast<double>(count)));
  std::uint64_t seen = 0;
  for (std::size_t b = 0; b < hist.size(); ++b) {
    seen += hist[b];
    if (seen >= target) return static_cast<double>(b);
  }
  return static_cast<double>(hist.size() - 1);
}

Rig::Rig(db::StoreWriter& writer, db::RunStore& store, std::mutex& store_mutex, std::size_t telemetry_capacity)
    : writer_(writer), store_(store), store_mutex_(store_mutex), telemetry_(telemetry_capacity) {
  status_.status = "idle";
}

Rig::~Rig() {
  RigChange c;
  c.stop = true;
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
  target_rtf_ = target_rtf;
  {
    std::lock_guard<std::mutex> l(change_m_);
    changes_.clear();
  }
  thread_ = std::thread([this, e, id, store_every] { loop(e, id, store_every); });
  return id;
}

void Rig::change(const RigChange& c) {
  std::lock_guard<std::mutex> l(change_m_);
  changes_.push_back(c);
}

void Rig::apply_change(run::ClosedLoop& loop, const RigChange& c, std::int64_t run_id) {
  const double t = loop.sample().t_s;
  // Each part on its own: one the running loop refuses becomes a "rejected" event, the rest apply
  // (the service checks what it can before queuing; this keeps the loop alive whatever comes).
  // An applied part is stored with its value as the experiment file writes it (the same JSON
  // PATCH /api/rig echoes), so GET /api/runs/{id}/experiment can replay it as a timed event.
  loop.apply(c.live, [&](const std::string& kind, const nlohmann::json& data, bool applied) {
    if (applied)
      publish_event(run_id, t, kind, data);
    else
      publish_event(run_id, t, "rejected", {{"change", kind}, {"reason", data}});
  });
  std::lock_guard<std::mutex> l(status_m_);  // rare: a change, not a tick
  status_.controller = loop.experiment().controller;
  status_.estimator = loop.experiment().estimator;
}

void Rig::publish_event(std::int64_t run_id, double t_s, const std::string& kind, const nlohmann::json& data) {
  unstored_events_.push_back({run_id, t_s, kind, data});  // the store gets every one: flush_events
  std::unique_lock<std::mutex> l(events_m_, std::try_to_lock);  // the stream may miss one; the store does not
  if (l.owns_lock() && events_.size() < 1000)
    events_.push_back({{"run_id", run_id}, {"t_s", t_s}, {"kind", kind}, {"data", data}});
}

void Rig::flush_events(bool wait) {
  while (!unstored_events_.empty()) {
    auto& e = unstored_events_.front();
    if (writer_.try_event(e.run_id, e.t_s, e.kind, e.data)) {
      unstored_events_.pop_front();
    } else if (wait) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    } else {
      return;  // the writer is busy: retry at the next tick
    }
  }
}

std::vector<nlohmann::json> Rig::drain_events() {
  std::lock_guard<std::mutex> l(events_m_);
  std::vector<nlohmann::json> out;
  out.swap(events_);
  return out;
}

void Rig::set_target_realtime_factor(double rtf) {
  target_rtf_ = rtf;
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
  return s;
}

std::vector<std::string> Rig::columns() const {
  std::lock_guard<std::mutex> l(status_m_);
  return columns_;
}

void Rig::loop(run::Experiment e, std::int64_t run_id, int store_every) {
  using clock = std::chrono::steady_clock;
  // Real-time priority when the process may have it (root or CAP_SYS_NICE): on two cores the
  // store writer and the I/O thread otherwise preempt the loop (measured: p99 jitter ~1 ms).
  sched_param sp{};
  sp.sched_priority = 20;
  realtime_priority_ = pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp) == 0;
  run::ClosedLoop loop(e, "experiment");
  const double ts = loop.plant_params().integration.control_period_s;
  const std::size_t ncols = run::sample_columns(e).size();
  constexpr std::size_t kBatch = 50;          // samples per store hand-off
  constexpr std::size_t kBacklogMax = 20000;  // local backlog before the run ends with an error
  // Faster than real time there is no deadline to keep: past this backlog the loop waits for the
  // store (which takes ~35-45x the control rate) instead of outrunning it into an error.
  constexpr std::size_t kThrottleBacklog = 10 * kBatch;
  constexpr auto kStoreWaitMax = std::chrono::seconds(30);  // no progress this long: the store is stuck
  std::vector<double> row, pending;
  std::int64_t pending_first = 0, next_seq = 0;
  JitterWindow jitter(10000, 20000);  // last 10 s at 1 kHz; bins to 20 ms
  std::uint64_t overruns = 0;
  std::string final_status, error;
  bool stop = false;

  const auto t0 = clock::now();
  auto last_tick = t0;
  double sim_t0 = 0.0;
  auto wall_t0 = t0;
  double rtf_seen = target_rtf_.load();

  auto store_sample = [&](std::int64_t seq) {
    if (pending.empty()) pending_first = seq;
    pending.insert(pending.end(), row.begin(), row.end());
  };
  pending.reserve(kBatch * ncols);
  double store_wait_s = 0.0;
  auto hand_off = [&](bool force) {
    if (pending.empty() || (!force && pending.size() < kBatch * ncols)) return true;
    if (writer_.try_append(run_id, pending_first, pending)) return true;  // pending: a recycled buffer
    const double rtf = target_rtf_.load();
    if ((rtf == 0.0 || rtf > 1.0) && pending.size() >= kThrottleBacklog * ncols) {
      const auto w0 = clock::now();
      while (!writer_.try_append(run_id, pending_first, pending)) {
        if (writer_.error_of(run_id) || clock::now() - w0 > kStoreWaitMax) return false;
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
      }
      store_wait_s += std::chrono::duration<double>(clock::now() - w0).count();
      return true;
    }
    return pending.size() < kBacklogMax * ncols;  // keep and retry next tick
  };

  std::int64_t tick = 0;
  while (!stop) {
    // Changes at the tick boundary (never blocking).
    {
      std::unique_lock<std::mutex> l(change_m_, std::try_to_lock);
      if (l.owns_lock() && !changes_.empty()) {
        for (const RigChange& c : changes_) {
          if (c.stop) stop = true;
          apply_change(loop, c, run_id);
        }
        changes_.clear();
      }
    }
    // The sample at t = 0 after the changes taken at t = 0, as a file's events at t = 0 are in its
    // first sample (ClosedLoop): the run replays exactly from GET /api/runs/{id}/experiment.
    if (next_seq == 0) {
      run::flatten_sample(e, loop.sample(), row);
      store_sample(next_seq++);
    }
    if (stop) {
      final_status = "stopped";
      break;
    }
    if (!loop.step()) final_status = loop.status();
    ++tick;
    run::flatten_sample(e, loop.sample(), row);
    if (tick % store_every == 0) store_sample(next_seq);
    ++next_seq;
    telemetry_.push(run_id, row,
                    std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count());
    flush_events(false);
    const double waited_before = store_wait_s;
    if (!hand_off(false)) {
      final_status = "error";
      error = "the run store could not keep up (backlog over " + std::to_string(kBacklogMax) + " samples)";
      break;
    }
    if (store_wait_s != waited_before) rtf_seen = -1.0;  // restart the pacing: no catching up after a wait
    if (writer_.any_error()) {
      if (auto err = writer_.error_of(run_id)) {
        final_status = "error";
        error = *err;
        break;
      }
    }
    if (!final_status.empty()) break;

    // Pace: tick k is due at wall_t0 + (sim - sim_t0) / rtf.
    const double rtf = target_rtf_.load();
    if (rtf != rtf_seen) {
      rtf_seen = rtf;
      wall_t0 = clock::now();
      sim_t0 = loop.sample().t_s;
    }
    auto now = clock::now();
    if (rtf > 0.0) {
      const auto due = wall_t0 + std::chrono::duration_cast<clock::duration>(
                                     std::chrono::duration<double>((loop.sample().t_s - sim_t0) / rtf));
      if (now > due + std::chrono::duration<double>(ts / rtf)) ++overruns;
      while ((now = clock::now()) < due) {
        const auto left = due - now;
        if (left > std::chrono::microseconds(200)) std::this_thread::sleep_for(left - std::chrono::microseconds(100));
      }
    }
    // Jitter: deviation of the control period from its nominal value.
    const double nominal_us = rtf > 0 ? 1e6 * ts / rtf : 0.0;
    jitter.add(std::abs(std::chrono::duration<double, std::micro>(now - last_tick).count() - nominal_us));
    last_tick = now;
    if (tick % 100 == 0) {
      std::unique_lock<std::mutex> l(status_m_, std::try_to_lock);  // never wait on a reader
      if (l.owns_lock()) {
        status_.sim_time_s = loop.sample().t_s;
        const double wall = std::chrono::duration<double>(now - t0).count();
        status_.realtime_factor = wall > 0 ? loop.sample().t_s / wall : 0.0;
        status_.jitter_p50_us = jitter.percentile(0.50);
        status_.jitter_p99_us = jitter.percentile(0.99);
        status_.jitter_max_us = jitter.max_us();
        status_.run_jitter_p50_us = jitter.run_percentile(0.50);
        status_.run_jitter_p99_us = jitter.run_percentile(0.99);
        status_.overruns = overruns;
        status_.store_wait_s = store_wait_s;
      }
    }
  }
  flush_events(true);
  while (!pending.empty() && !writer_.try_append(run_id, pending_first, pending))
    std::this_thread::sleep_for(std::chrono::milliseconds(1));  // the run is over: the rest must reach the store
  const double wall = std::chrono::duration<double>(clock::now() - t0).count();
  auto summary = loop.summary(wall);
  summary["status"] = final_status;
  summary["jitter_p50_us"] = jitter.run_percentile(0.50);  // over the whole run
  summary["jitter_p99_us"] = jitter.run_percentile(0.99);
  summary["jitter_max_us"] = jitter.max_us();
  summary["overruns"] = overruns;
  summary["store_wait_s"] = store_wait_s;  // time the loop waited for the store (faster than real time)
  writer_.finish(run_id, final_status, summary, error);
  {
    std::lock_guard<std::mutex> l(status_m_);
    status_.running = false;
    status_.status = final_status;
    status_.sim_time_s = loop.sample().t_s;
    status_.error = error;
  }
  active_ = false;
}

}  // namespace hydroarm::server
