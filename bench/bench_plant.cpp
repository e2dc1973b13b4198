// Plant benchmarks (run on purpose, not in the test suite):
//   ./build/bench/bench_plant
// Reports the cost of the pieces of one control period and the real-time factor of a 3-DOF
// open-loop run (simulated seconds per wall-clock second).

#include <benchmark/benchmark.h>

#include "model/hydraulics.hpp"
#include "sim/actuator_step.hpp"
#include "sim/ode_arm.hpp"
#include "sim/plant.hpp"
#include "sim/valve_profile.hpp"

namespace {

using hydroarm::model::Vec3;

const hydroarm::model::PlantParams& params() {
  static const auto p = hydroarm::model::default_plant_params();
  return p;
}

void BM_OdeArmStep(benchmark::State& st) {
  hydroarm::sim::OdeArm arm(params().arm, params().integration, Vec3(0.0, 0.3, -1.2), 22.5);
  const Vec3 tau(0.0, 700.0, 150.0);
  for (auto _ : st) arm.step(tau, params().integration.rigid_body_step_s);
  benchmark::DoNotOptimize(arm.q_rad());
}
BENCHMARK(BM_OdeArmStep);

void BM_HydraulicRk4Step(benchmark::State& st) {
  const auto m = hydroarm::model::make_actuator_model(params().arm.actuators[0]);
  hydroarm::model::ActuatorState s{3e6, 2e6, 0.2, 0.0};
  for (auto _ : st) {
    s = hydroarm::sim::actuator_rk4_step(m, params().arm.hydraulics, s, 0.1, 0.01, 0.3,
                                         params().integration.hydraulic_step_s);
    benchmark::DoNotOptimize(s);
  }
}
BENCHMARK(BM_HydraulicRk4Step);

// A coupling scheme and rigid step (IntegrationParams; sim/README.md "Integration").
hydroarm::model::PlantParams with_scheme(const char* coupling, double rigid_step_s) {
  auto p = params();
  p.integration.coupling = coupling;
  p.integration.rigid_body_step_s = rigid_step_s;
  p.integration.hydraulic_step_s = rigid_step_s;
  return p;
}

// One plant step of one control period (1 ms) of a scheme.
void plant_control_period(benchmark::State& st, const hydroarm::model::PlantParams& p) {
  hydroarm::sim::Plant plant(p, Vec3(0.0, 0.3, -1.2), 22.5);
  long k = 0;
  for (auto _ : st) {
    const double s = ((k++ / 500) % 2 == 0) ? 0.3 : -0.3;  // back and forth, inside the strokes
    plant.step_control_period(Vec3(s, 0.5 * s, -0.5 * s));
  }
  st.counters["realtime_factor"] = benchmark::Counter(
      static_cast<double>(st.iterations()) * p.integration.control_period_s, benchmark::Counter::kIsRate);
}
// The defaults (model/params/default_plant.json).
void BM_PlantControlPeriod(benchmark::State& st) { plant_control_period(st, params()); }
BENCHMARK(BM_PlantControlPeriod);
// The baseline: first-order coupling at 0.25 ms (4 rigid steps per period), the defaults before issue 15.
void BM_PlantControlPeriod_FirstOrder_0_25ms(benchmark::State& st) {
  plant_control_period(st, with_scheme("first_order", 2.5e-4));
}
BENCHMARK(BM_PlantControlPeriod_FirstOrder_0_25ms);
// The second-order coupling at 1 ms (one rigid step per period) and 0.5 ms.
void BM_PlantControlPeriod_SecondOrder_1ms(benchmark::State& st) {
  plant_control_period(st, with_scheme("second_order", 1e-3));
}
BENCHMARK(BM_PlantControlPeriod_SecondOrder_1ms);
void BM_PlantControlPeriod_SecondOrder_0_5ms(benchmark::State& st) {
  plant_control_period(st, with_scheme("second_order", 5e-4));
}
BENCHMARK(BM_PlantControlPeriod_SecondOrder_0_5ms);

// A whole 5 s 3-DOF open-loop run, including the valve-profile lookup (what `openloop` does
// minus the CSV output).
void BM_OpenLoop5s(benchmark::State& st) {
  const auto profile = hydroarm::sim::parse_valve_profile(
      "t_s,u1,u2,u3\n0,0,0,0\n0.2,0.4,0.3,-0.3\n1.2,-0.4,-0.2,0.4\n2.2,0.4,0.3,-0.3\n3.2,-0.4,-0.3,0.3\n4.2,0,0,0\n",
      "bench");
  for (auto _ : st) {
    hydroarm::sim::Plant plant(params(), Vec3(0.0, 0.3, -1.2), 22.5);
    for (int k = 0; k < 5000; ++k) plant.step_control_period(profile.at(k * 1e-3));
    benchmark::DoNotOptimize(plant.truth().state.q_rad);
  }
  st.counters["realtime_factor"] = benchmark::Counter(static_cast<double>(st.iterations()) * 5.0,
                                                      benchmark::Counter::kIsRate);
}
BENCHMARK(BM_OpenLoop5s)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
