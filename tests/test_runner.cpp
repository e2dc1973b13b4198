// run::Runner, the one driver of every run (rig, batch pool, hydroarm-sim): pacing as fast as
// possible and at a real-time factor (changed while running) give the same samples; a sink's
// failure ends the run "error" with its message; a stop ends it "stopped" with every produced
// sample delivered; live changes applied at tick boundaries reach the sinks as events, in order.
// Assertions are on samples, simulated time and the order of calls, never on wall-clock
// durations (timing belongs to the benchmarks).

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <functional>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "run/closed_loop.hpp"
#include "run/experiment.hpp"
#include "run/runner.hpp"

namespace hydroarm {
namespace {

run::Experiment short_swing(double duration_s = 0.2) {
  auto e = run::load_experiment_file(std::string(HYDROARM_SOURCE_DIR) + "/experiments/swing_diarc_ls.json");
  e.duration_s = duration_s;
  return e;
}

bool same_bits(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0);
}

// Records every call, in order, into its own lists and a log shared by the sinks of one run.
struct Recorder : run::SampleSink {
  explicit Recorder(std::string n, std::vector<std::string>* shared_log = nullptr) : name(std::move(n)), log(shared_log) {}
  void begin(const std::vector<std::string>& c) override {
    columns = c;
    note("begin");
  }
  bool sample(std::int64_t seq, const std::vector<double>& row) override {
    if (seq == throw_at) throw std::runtime_error("write failed: no space left");
    seqs.push_back(seq);
    rows.push_back(row);
    note("sample " + std::to_string(seq));
    return seq != fail_at;
  }
  void event(double t_s, const std::string& kind, const nlohmann::json& data) override {
    events.push_back({{"t_s", t_s}, {"kind", kind}, {"data", data}});
    note("event " + kind);
  }
  void drain() override { note("drain"); }
  void end(const std::string& status, const std::string& error, const nlohmann::ordered_json& summary) override {
    end_status = status;
    end_error = error;
    end_summary = summary;
    note("end " + status);
  }
  std::string error() const override { return "disk on fire"; }
  void note(const std::string& what) {
    if (log) log->push_back(name + ": " + what);
  }
  std::string name;
  std::vector<std::string>* log;
  std::int64_t fail_at = -1, throw_at = -1;
  std::vector<std::string> columns;
  std::vector<std::int64_t> seqs;
  std::vector<std::vector<double>> rows;
  std::vector<nlohmann::json> events;
  std::string end_status = "(not ended)", end_error;
  nlohmann::ordered_json end_summary;
};

// A change source from a function of the runner (called at every tick boundary).
struct Source : run::ChangeSource {
  explicit Source(std::function<bool(run::Runner&)> f) : fn(std::move(f)) {}
  bool poll(run::Runner& r) override { return fn(r); }
  std::function<bool(run::Runner&)> fn;
};

// The samples a plain ClosedLoop produces: seq 0 (t = 0), then one per tick; `changes(k, loop)`
// at each tick boundary k (before tick k + 1).
std::vector<std::vector<double>> closed_loop_samples(const run::Experiment& e,
                                                     const std::function<void(long, run::ClosedLoop&)>& changes = nullptr) {
  run::ClosedLoop loop(e, "experiment");
  std::vector<std::vector<double>> out;
  std::vector<double> row;
  long k = 0;
  if (changes) changes(k, loop);
  run::flatten_sample(e, loop.sample(), row);
  out.push_back(row);
  do {
    loop.step();
    ++k;
    run::flatten_sample(e, loop.sample(), row);
    out.push_back(row);
    if (changes && !loop.finished()) changes(k, loop);
  } while (!loop.finished());
  return out;
}

std::vector<std::int64_t> iota_seqs(std::int64_t n) {
  std::vector<std::int64_t> v(static_cast<std::size_t>(n));
  for (std::int64_t i = 0; i < n; ++i) v[static_cast<std::size_t>(i)] = i;
  return v;
}

TEST(Runner, AsFastAsPossibleAndAtAFactorDeliverTheSameSamples) {
  const auto e = short_swing(0.2);  // 200 ticks of 1 ms
  const auto expected = closed_loop_samples(e);
  ASSERT_EQ(expected.size(), 201u);

  auto run_with = [&](run::Pacing& pacing, run::ChangeSource* source, Recorder& sink) {
    run::ClosedLoop loop(e, "experiment");
    run::Runner runner(loop, {&sink}, pacing, source);
    const auto r = runner.run();
    EXPECT_EQ(r.status, "completed") << r.error;
    EXPECT_EQ(runner.stats().ticks, 200);
    EXPECT_DOUBLE_EQ(runner.stats().sim_time_s, loop.sample().t_s);
    EXPECT_NEAR(r.summary["sim_time_s"].get<double>(), 0.2, 1e-12);
    return r;
  };
  run::Pacing fast;  // 0: as fast as possible
  Recorder a("fast");
  const auto ra = run_with(fast, nullptr, a);
  run::Pacing paced;
  paced.target_rtf = 20.0;  // 200 ms of simulated time at 20x
  Recorder b("paced");
  run_with(paced, nullptr, b);
  // Changed while running: from 10x to as fast as possible at tick 50, and back at tick 150.
  run::Pacing changing;
  changing.target_rtf = 10.0;
  Source switcher([&](run::Runner& r) {
    if (r.ticks() == 50) changing.target_rtf = 0.0;
    if (r.ticks() == 150) changing.target_rtf = 50.0;
    return false;
  });
  Recorder c("changing");
  run_with(changing, &switcher, c);

  for (const Recorder* s : {&a, &b, &c}) {
    EXPECT_EQ(s->seqs, iota_seqs(201)) << s->name;
    ASSERT_EQ(s->rows.size(), expected.size()) << s->name;
    for (std::size_t k = 0; k < expected.size(); ++k) ASSERT_TRUE(same_bits(s->rows[k], expected[k])) << s->name << " sample " << k;
    EXPECT_EQ(s->columns, run::sample_columns(e));
    EXPECT_EQ(s->end_status, "completed");
    EXPECT_EQ(s->end_summary["status"], "completed");
  }
  // Without RunnerOptions::pacing_summary the summary is the ClosedLoop's (hydroarm-sim, batch).
  EXPECT_FALSE(ra.summary.contains("jitter_p99_us"));
}

TEST(Runner, PacingSummaryAddsTheRigsFigures) {
  const auto e = short_swing(0.05);
  run::ClosedLoop loop(e, "experiment");
  run::Pacing pacing;
  pacing.target_rtf = 10.0;
  Recorder s("s");
  const auto r = run::Runner(loop, {&s}, pacing, nullptr, run::RunnerOptions{.pacing_summary = true}).run();
  for (const char* k : {"jitter_p50_us", "jitter_p99_us", "jitter_max_us", "overruns", "late_ticks",
                        "wake_latency_p99_us", "wake_latency_max_us", "store_wait_s"})
    EXPECT_TRUE(r.summary.contains(k)) << k;
  // Counts, not timing: a late tick is one whose wake-up came over a period late, so at most all.
  EXPECT_LE(r.summary["late_ticks"].get<std::int64_t>(), static_cast<std::int64_t>(0.05 / 0.001) + 1);
  EXPECT_LE(r.summary["overruns"].get<std::int64_t>(), r.summary["late_ticks"].get<std::int64_t>());
  EXPECT_GE(r.summary["wake_latency_max_us"].get<double>(), r.summary["wake_latency_p99_us"].get<double>());
  EXPECT_EQ(r.summary["store_wait_s"], 0.0);  // no sink waited
}

// A stall of 5 periods: the rig runs every missed tick (late ticks), cyclictest's count sees one
// late wake-up. Bounds, not timing: the sleep is at least 5 ms, and any other stall of a loaded
// machine only adds late wake-ups and catch-up ticks.
struct StallingSink : run::SampleSink {
  bool sample(std::int64_t seq, const std::vector<double>&) override {
    if (seq == 20) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    return true;
  }
};

TEST(Runner, AStallIsOneLateWakeUpAndSeveralLateTicks) {
  const auto e = short_swing(0.1);
  run::ClosedLoop loop(e, "experiment");
  run::Pacing pacing;
  pacing.target_rtf = 1.0;
  StallingSink stall;
  const auto r = run::Runner(loop, {&stall}, pacing, nullptr, run::RunnerOptions{.pacing_summary = true}).run();
  ASSERT_EQ(r.status, "completed");
  const auto late_ticks = r.summary["late_ticks"].get<std::int64_t>();
  const auto late_wakeups = r.summary["late_wakeups"].get<std::int64_t>();
  const auto wakeups = r.summary["wakeups"].get<std::int64_t>();
  // Tick 21 wakes ~4 ms late (a late wake-up); ticks 22 and 23, due before tick 21 began, run at
  // once ~3 and ~2 ms late (late ticks, not wake-ups); 24 too (not late).
  EXPECT_GE(late_wakeups, 1);
  EXPECT_GE(late_ticks, late_wakeups + 2);
  EXPECT_LE(wakeups, 100 - 3);  // 100 paced ticks, at least 3 of them catch-ups
  EXPECT_LE(late_wakeups, wakeups);
}

TEST(Runner, ASinkFailureEndsTheRunErrorWithTheSinksMessage) {
  const auto e = short_swing(0.2);
  run::ClosedLoop loop(e, "experiment");
  std::vector<std::string> log;
  Recorder first("first", &log), failing("failing", &log), last("last", &log);
  failing.fail_at = 30;
  run::Pacing fast;
  run::Runner runner(loop, {&first, &failing, &last}, fast, nullptr);
  const auto r = runner.run();
  EXPECT_EQ(r.status, "error");
  EXPECT_EQ(r.error, "disk on fire");
  EXPECT_EQ(r.summary["status"], "error");
  EXPECT_EQ(runner.stats().ticks, 30);  // no tick after the failing one
  EXPECT_EQ(first.seqs, iota_seqs(31));
  EXPECT_EQ(failing.seqs, iota_seqs(31));
  EXPECT_EQ(last.seqs, iota_seqs(30));  // the sinks after the failing one do not get its sample
  for (const Recorder* s : {&first, &failing, &last}) {
    EXPECT_EQ(s->end_status, "error") << s->name;
    EXPECT_EQ(s->end_error, "disk on fire") << s->name;
  }
  // Every sink is drained, then every sink ended.
  const std::vector<std::string> tail(log.end() - 6, log.end());
  EXPECT_EQ(tail, (std::vector<std::string>{"first: drain", "failing: drain", "last: drain", "first: end error",
                                            "failing: end error", "last: end error"}));
}

TEST(Runner, AnExceptionFromASinkEndsTheRunErrorWithItsMessage) {
  const auto e = short_swing(0.1);
  run::ClosedLoop loop(e, "experiment");
  Recorder s("s");
  s.throw_at = 5;
  run::Pacing fast;
  const auto r = run::Runner(loop, {&s}, fast, nullptr).run();
  EXPECT_EQ(r.status, "error");
  EXPECT_EQ(r.error, "write failed: no space left");
  EXPECT_EQ(s.end_status, "error");
  EXPECT_EQ(s.seqs, iota_seqs(5));
}

TEST(Runner, AStopEndsTheRunStoppedWithEveryProducedSampleDelivered) {
  const auto e = short_swing(0.2);
  const auto expected = closed_loop_samples(e);
  for (const std::int64_t stop_at : {std::int64_t{0}, std::int64_t{1}, std::int64_t{40}}) {
    run::ClosedLoop loop(e, "experiment");
    std::vector<std::string> log;
    Recorder s("s", &log);
    std::atomic<bool> flag{false};
    run::StopFlag stop(flag);
    Source source([&](run::Runner& r) {
      if (r.ticks() == stop_at) flag = true;  // as a signal handler or a cancel would
      return stop.poll(r);
    });
    run::Pacing fast;
    run::Runner runner(loop, {&s}, fast, &source);
    const auto r = runner.run();
    EXPECT_EQ(r.status, "stopped");
    EXPECT_TRUE(r.error.empty());
    EXPECT_EQ(r.summary["status"], "stopped");
    EXPECT_EQ(runner.stats().ticks, stop_at);
    EXPECT_NEAR(r.summary["sim_time_s"].get<double>(), 1e-3 * static_cast<double>(stop_at), 1e-12);
    // Every sample the loop produced, seq 0 to the stop's tick, reached the sink, in order.
    EXPECT_EQ(s.seqs, iota_seqs(stop_at + 1)) << "stop at " << stop_at;
    for (std::size_t k = 0; k < s.rows.size(); ++k) ASSERT_TRUE(same_bits(s.rows[k], expected[k]));
    EXPECT_EQ(s.end_status, "stopped");
    ASSERT_GE(log.size(), 3u);
    EXPECT_EQ(log[log.size() - 2], "s: drain");
    EXPECT_EQ(log.back(), "s: end stopped");
  }
}

TEST(Runner, LiveChangesAtTickBoundariesReachTheEventSinksInOrder) {
  const auto e = short_swing(0.1);
  run::LiveChange payload, to_baseline, estimator;
  payload.payload_kg = 10.0;
  to_baseline.controller = "baseline";  // fewer estimates: the run keeps its columns, NaN
  estimator.estimator = "gradient";  // the baseline has no estimator: refused, the run goes on
  run::ClosedLoop loop(e, "experiment");
  std::vector<std::string> log;
  Recorder store("store", &log), stream("stream", &log);
  Source source([&](run::Runner& r) {
    if (r.ticks() == 10) r.apply(payload);
    if (r.ticks() == 15) r.apply(to_baseline);
    if (r.ticks() == 20) r.apply(estimator);
    return false;
  });
  run::Pacing fast;
  const auto r = run::Runner(loop, {&store, &stream}, fast, &source).run();
  ASSERT_EQ(r.status, "completed") << r.error;

  for (const Recorder* s : {&store, &stream}) {
    ASSERT_EQ(s->events.size(), 3u) << s->name;
    EXPECT_EQ(s->events[0]["kind"], "payload");
    EXPECT_EQ(s->events[0]["data"], (nlohmann::json{{"payload_kg", 10.0}}));
    EXPECT_DOUBLE_EQ(s->events[0]["t_s"].get<double>(), 0.010);
    EXPECT_EQ(s->events[1]["kind"], "controller");
    EXPECT_DOUBLE_EQ(s->events[1]["t_s"].get<double>(), 0.015);
    EXPECT_EQ(s->events[2]["kind"], "rejected");
    EXPECT_EQ(s->events[2]["data"]["change"], "estimator");
    EXPECT_DOUBLE_EQ(s->events[2]["t_s"].get<double>(), 0.020);
  }
  // Each event between the sample of its tick boundary and the next tick's, to every sink.
  auto at = [&](const std::string& line) { return std::find(log.begin(), log.end(), line) - log.begin(); };
  EXPECT_EQ(at("store: event payload"), at("stream: sample 10") + 1);
  EXPECT_EQ(at("stream: event payload"), at("store: event payload") + 1);
  EXPECT_EQ(at("store: sample 11"), at("stream: event payload") + 1);
  EXPECT_EQ(at("store: event controller"), at("stream: sample 15") + 1);
  EXPECT_EQ(at("store: event rejected"), at("stream: sample 20") + 1);

  // The samples: those of a ClosedLoop with the same changes at the same boundaries, bit for bit.
  const auto expected = closed_loop_samples(e, [&](long k, run::ClosedLoop& l) {
    if (k == 10) l.apply(payload, [](auto&&...) {});
    if (k == 15) l.apply(to_baseline, [](auto&&...) {});
    if (k == 20) l.apply(estimator, [](auto&&...) {});
  });
  ASSERT_EQ(store.rows.size(), expected.size());
  for (std::size_t k = 0; k < expected.size(); ++k) ASSERT_TRUE(same_bits(store.rows[k], expected[k])) << "sample " << k;
  const auto col = std::find(store.columns.begin(), store.columns.end(), "payload_true_kg") - store.columns.begin();
  EXPECT_EQ(store.rows[10][col], e.payload_kg);  // the change applies from the next tick on
  EXPECT_EQ(store.rows[11][col], 10.0);
  // After the switch to the baseline the run keeps its first controller's columns; the
  // estimates the baseline does not have are NaN.
  for (const auto& row : store.rows) ASSERT_EQ(row.size(), store.columns.size());
  const auto est = std::find(store.columns.begin(), store.columns.end(), "payload_hat_kg") - store.columns.begin();
  EXPECT_FALSE(std::isnan(store.rows[15][est]));
  EXPECT_TRUE(std::isnan(store.rows[16][est]));
}

}  // namespace
}  // namespace hydroarm
