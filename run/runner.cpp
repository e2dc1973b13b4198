#include "run/runner.hpp"

#include <algorithm>
#include <cmath>
#include <exception>
#include <thread>

#include "run/realtime.hpp"

namespace hydroarm::run {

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

Runner::Runner(ClosedLoop& loop, std::vector<SampleSink*> sinks, const Pacing& pacing, ChangeSource* source,
               RunnerOptions options)
    : loop_(loop), exp_(loop.experiment()), sinks_(std::move(sinks)), pacing_(pacing), source_(source), options_(options) {
  row_.reserve(sample_columns(exp_).size());
}

void Runner::apply(const LiveChange& c) {
  const double t = loop_.sample().t_s;
  loop_.apply(c, [&](const std::string& kind, const nlohmann::json& data, bool applied) {
    for (SampleSink* s : sinks_) {
      if (applied)
        s->event(t, kind, data);
      else
        s->event(t, "rejected", {{"change", kind}, {"reason", data}});
    }
  });
}

bool Runner::deliver(std::int64_t seq) {
  // The run's columns are its first controller's (the experiment it started with), whatever
  // switches live later: flatten_sample fills the others' with NaN.
  flatten_sample(exp_, loop_.sample(), row_);
  double waited = 0.0;
  bool ok = true;
  for (SampleSink* s : sinks_) {
    if (!s->sample(seq, row_)) {
      error_ = s->error();
      ok = false;
      break;
    }
  }
  for (SampleSink* s : sinks_) waited += s->waited_s();
  if (waited != store_wait_s_) {
    store_wait_s_ = waited;
    rtf_seen_ = -1.0;  // restart the pacing: no catching up after a wait
  }
  return ok;
}

void LoopCounters::add_jitter(double jitter_us) {
  std::size_t b = 0;
  while (b < kJitterBoundsUs.size() && jitter_us > kJitterBoundsUs[b]) ++b;
  jitter_buckets[b].fetch_add(1, std::memory_order_relaxed);
  jitter_sum_ns.fetch_add(static_cast<std::uint64_t>(jitter_us * 1e3 + 0.5), std::memory_order_relaxed);
}

void Runner::pace() {
  const double ts = loop_.plant_params().integration.control_period_s;
  // Pace: tick k is due at wall_t0 + (sim - sim_t0) / rtf, an absolute time the thread sleeps to
  // with clock_nanosleep(TIMER_ABSTIME) (rt::sleep_until): no drift from the time the tick took,
  // no busy-wait. A changed target (or a store wait: deliver) restarts from now.
  const double rtf = pacing_.target_rtf.load();
  if (rtf != rtf_seen_) {
    rtf_seen_ = rtf;
    wall_t0_ = clock::now();
    sim_t0_ = loop_.sample().t_s;
  }
  auto now = clock::now();
  if (rtf > 0.0) {
    const auto due = rt::pacing_due(wall_t0_, loop_.sample().t_s, sim_t0_, rtf);
    const auto period = std::chrono::duration_cast<clock::duration>(std::chrono::duration<double>(ts / rtf));
    if (now > due + period) {
      ++overruns_;
      if (options_.counters) options_.counters->overruns.fetch_add(1, std::memory_order_relaxed);
    }
    // A catch-up tick: due before the previous tick began, a time cyclictest would have skipped.
    const bool wakeup = due > last_tick_;
    if (now < due) {
      rt::sleep_until(due);
      now = clock::now();
    }
    const auto late = now - due;  // >= 0: the wake-up latency (or how far past due the tick ended)
    if (late > period) ++late_ticks_;
    if (wakeup) {
      ++wakeups_;
      if (late > period) ++late_wakeups_;
    }
    latency_.add(std::chrono::duration<double, std::micro>(late).count());
  }
  // Jitter: deviation of the control period from its nominal value.
  const double nominal_us = rtf > 0 ? 1e6 * ts / rtf : 0.0;
  const double jitter_us = std::abs(std::chrono::duration<double, std::micro>(now - last_tick_).count() - nominal_us);
  jitter_.add(jitter_us);
  if (options_.counters) options_.counters->add_jitter(jitter_us);
  last_tick_ = now;
}

RunnerStats Runner::stats() const {
  RunnerStats s;
  s.ticks = tick_;
  s.sim_time_s = loop_.sample().t_s;
  s.wall_time_s = ran_ ? std::chrono::duration<double>(last_tick_ - t0_).count() : 0.0;
  s.realtime_factor = s.wall_time_s > 0 ? s.sim_time_s / s.wall_time_s : 0.0;
  s.jitter_p50_us = jitter_.percentile(0.50);
  s.jitter_p99_us = jitter_.percentile(0.99);
  s.jitter_max_us = jitter_.max_us();
  s.run_jitter_p50_us = jitter_.run_percentile(0.50);
  s.run_jitter_p99_us = jitter_.run_percentile(0.99);
  s.overruns = overruns_;
  s.late_ticks = late_ticks_;
  s.wakeups = wakeups_;
  s.late_wakeups = late_wakeups_;
  s.wake_latency_p50_us = latency_.run_percentile(0.50);
  s.wake_latency_p99_us = latency_.run_percentile(0.99);
  s.wake_latency_p999_us = latency_.run_percentile(0.999);
  s.wake_latency_max_us = latency_.max_us();
  s.store_wait_s = store_wait_s_;
  return s;
}

RunResult Runner::run() {
  RunResult r;
  if (ran_) {
    r.status = "error";
    r.error = "a Runner runs once";
    return r;
  }
  ran_ = true;
  t0_ = clock::now();
  last_tick_ = t0_;
  wall_t0_ = t0_;
  sim_t0_ = 0.0;
  rtf_seen_ = pacing_.target_rtf.load();
  try {
    const std::vector<std::string> columns = sample_columns(exp_);
    for (SampleSink* s : sinks_) s->begin(columns);
    bool stop = false;
    for (;;) {
      // Changes at the tick boundary (the source never blocks a real-time run).
      if (source_ && source_->poll(*this)) stop = true;
      // The sample at t = 0 after the changes taken at t = 0, as a file's events at t = 0 are in
      // its first sample (ClosedLoop): a run replays exactly from its stored events.
      if (tick_ == 0 && !deliver(0)) {
        r.status = "error";
        break;
      }
      if (stop) {
        r.error = source_->interruption();
        r.status = r.error.empty() ? "stopped" : "interrupted";
        break;
      }
      if (!loop_.step()) r.status = loop_.status();
      ++tick_;
      if (options_.counters) options_.counters->ticks.fetch_add(1, std::memory_order_relaxed);
      if (!deliver(tick_)) {
        r.status = "error";  // a sink's failure outweighs the loop's end at the same tick
        break;
      }
      if (!r.status.empty()) break;
      pace();
    }
    if (r.status == "error") r.error = error_;
  } catch (const std::exception& ex) {
    r.status = "error";
    r.error = ex.what();
  }
  for (SampleSink* s : sinks_) s->drain();
  const double wall = std::chrono::duration<double>(clock::now() - t0_).count();
  r.summary = loop_.summary(wall);
  r.summary["status"] = r.status;
  if (options_.pacing_summary) {
    r.summary["jitter_p50_us"] = jitter_.run_percentile(0.50);  // over the whole run
    r.summary["jitter_p99_us"] = jitter_.run_percentile(0.99);
    r.summary["jitter_max_us"] = jitter_.max_us();
    r.summary["overruns"] = overruns_;
    r.summary["late_ticks"] = late_ticks_;
    r.summary["wakeups"] = wakeups_;
    r.summary["late_wakeups"] = late_wakeups_;
    r.summary["wake_latency_p99_us"] = latency_.run_percentile(0.99);
    r.summary["wake_latency_max_us"] = latency_.max_us();
    r.summary["store_wait_s"] = store_wait_s_;  // time the sinks waited for the store (faster than real time)
  }
  for (SampleSink* s : sinks_) s->end(r.status, r.error, r.summary);
  return r;
}

}  // namespace hydroarm::run
