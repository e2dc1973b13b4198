// Controller benchmarks (run on purpose, not in the test suite):
//   ./build/bench/bench_control
// Cost of one controller update for each controller, of the estimator alone, and the
// real-time factor of the swing and 3-joint experiments in batch mode (one core).

#include <benchmark/benchmark.h>

#include <chrono>
#include <filesystem>
#include <optional>

#include "control/arc.hpp"
#include "control/estimator.hpp"
#include "run/closed_loop.hpp"
#include "run/runner.hpp"
#include "tools/run_sinks.hpp"

namespace {

using namespace hydroarm;

run::Experiment load(const std::string& name) {
  return run::load_experiment_file(std::string(HYDROARM_SOURCE_DIR) + "/experiments/" + name + ".json");
}

// A controller update on a recorded-like stream: a closed loop advanced to mid-run, then the
// controller alone is updated on the current measurement (the plant is not stepped).
// automatic: the ARC law with the forward-AD derivatives of P_Ld (the reference) instead of the
// closed form.
void controller_update(benchmark::State& st, const std::string& file, const std::string& controller,
                       bool automatic = false) {
  auto e = load(file);
  e.controller = controller;
  run::ClosedLoop loop(e, file);
  for (int k = 0; k < 2000; ++k) loop.step();  // mid-move
  const auto params = loop.plant_params();
  auto ctrl = run::make_controller(e, params);
  if (automatic) dynamic_cast<control::ArcController&>(*ctrl).set_derivatives(control::PldDerivatives::automatic);
  sim::Sensors sensors(params.sensors, params.integration.control_period_s);
  const model::Measurement m = sensors.sample(loop.sample().truth->state);
  const auto ref = control::evaluate(e.trajectory, loop.sample().t_s);
  for (auto _ : st) benchmark::DoNotOptimize(ctrl->update(m, ref));
}
void BM_Update_DIARC(benchmark::State& st) { controller_update(st, "swing_diarc_ls", "diarc"); }
void BM_Update_IARC(benchmark::State& st) { controller_update(st, "swing_diarc_ls", "iarc"); }
void BM_Update_DARC(benchmark::State& st) { controller_update(st, "swing_darc", "darc"); }
void BM_Update_Baseline(benchmark::State& st) { controller_update(st, "swing_baseline", "baseline"); }
void BM_Update_DIARC_AD(benchmark::State& st) { controller_update(st, "swing_diarc_ls", "diarc", true); }
void BM_Update_IARC_AD(benchmark::State& st) { controller_update(st, "swing_diarc_ls", "iarc", true); }
void BM_Update_DARC_AD(benchmark::State& st) { controller_update(st, "swing_darc", "darc", true); }
BENCHMARK(BM_Update_DIARC);
BENCHMARK(BM_Update_IARC);
BENCHMARK(BM_Update_DARC);
BENCHMARK(BM_Update_Baseline);
BENCHMARK(BM_Update_DIARC_AD);
BENCHMARK(BM_Update_IARC_AD);
BENCHMARK(BM_Update_DARC_AD);

void BM_RegressionAndLeastSquares(benchmark::State& st) {
  const auto e = load("swing_diarc_ls");
  const auto arm = control::make_nominal_arm(model::default_plant_params().arm);
  const auto box = run::parameter_box(e.parameters);
  control::PhysicalRegression reg(arm, box.size(), 8.0, 1.0, 1e-3, 1e-3);
  auto est = control::make_estimator(box, run::estimator_gains(e), run::initial_estimate(e.parameters), 1e-3);
  const control::Vec3 q(0.1, 0.3, -1.2), qd(0.5, 0.0, 0.0), f(300.0, 1700.0, -500.0);
  for (auto _ : st) {
    est->update(reg.update(q, qd, f));
    benchmark::DoNotOptimize(est->theta());
  }
}
BENCHMARK(BM_RegressionAndLeastSquares);

// A whole experiment in batch mode: plant + sensors + controller, as `hydroarm-sim run`
// without the CSV output.
void experiment(benchmark::State& st, const std::string& file) {
  const auto e = load(file);
  double sim_s = 0.0;
  for (auto _ : st) {
    run::ClosedLoop loop(e, file);
    while (loop.step()) {
    }
    sim_s += loop.sample().t_s;
  }
  st.counters["realtime_factor"] = benchmark::Counter(sim_s, benchmark::Counter::kIsRate);
}
void BM_SwingExperiment(benchmark::State& st) { experiment(st, "swing_diarc_ls"); }
void BM_Arm3Experiment(benchmark::State& st) { experiment(st, "arm3_diarc_ls"); }
BENCHMARK(BM_SwingExperiment)->Unit(benchmark::kMillisecond)->Iterations(3);
BENCHMARK(BM_Arm3Experiment)->Unit(benchmark::kMillisecond)->Iterations(3);

// `hydroarm-sim run`'s engine with its sample file (issue 15 goal 3: writing at most 10 % of the
// run): 0 none, 1 samples.csv formatted on the run's thread, 2 samples.npy, 3 samples.csv on a
// writer thread (what `hydroarm-sim run` does). Wall time (UseRealTime: the real-time factor is
// over it) and the process's CPU time over all threads (MeasureProcessCPUTime: the writer
// thread's work counted too). Written to the system's temp directory, removed after.
void BM_SwingRunWithSamples(benchmark::State& st) {
  const auto e = load("swing_diarc_ls");
  const auto dir = std::filesystem::temp_directory_path() / "hydroarm_bench_output";
  std::filesystem::create_directories(dir);
  double sim_s = 0.0;
  const auto kind = st.range(0);
  for (auto _ : st) {
    run::ClosedLoop loop(e, "swing_diarc_ls");
    const int every = tools::control_periods_per_sample(loop.plant_params().integration.control_period_s);
    std::optional<tools::CsvSink> csv;
    std::optional<tools::NpySink> npy;
    std::vector<run::SampleSink*> sinks;
    if (kind == 1) sinks.push_back(&csv.emplace(dir / "samples.csv", every));
    if (kind == 2) sinks.push_back(&npy.emplace(dir / "samples.npy", every));
    if (kind == 3) sinks.push_back(&csv.emplace(dir / "samples.csv", every, 0, tools::SinkThread::Background));
    const run::Pacing as_fast_as_possible;
    run::Runner runner(loop, sinks, as_fast_as_possible, nullptr);
    const run::RunResult r = runner.run();
    if (r.status != "completed") st.SkipWithError(r.error.c_str());
    sim_s += loop.sample().t_s;
  }
  std::filesystem::remove_all(dir);
  st.counters["realtime_factor"] = benchmark::Counter(sim_s, benchmark::Counter::kIsRate);
  static const char* const kLabels[] = {"no file", "samples.csv", "samples.npy", "samples.csv, writer thread"};
  st.SetLabel(kLabels[kind]);
}
BENCHMARK(BM_SwingRunWithSamples)->DenseRange(0, 3)->Unit(benchmark::kMillisecond)->Iterations(3)->UseRealTime()->MeasureProcessCPUTime();

}  // namespace

BENCHMARK_MAIN();
