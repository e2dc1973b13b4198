// The coupling of mechanics and fluid within a rigid-body step (IntegrationParams::coupling,
// sim/README.md "Integration"): the observed order of both schemes, the error of the default
// against a Richardson-extrapolated reference of the plant itself on the open-loop demo, and
// the energy drift of the conservative plant (no friction, leakage or relief; valves closed
// after a pulse). Every figure is computed here, for both schemes, in the same run.

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <iostream>
#include <map>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "control/nominal_model.hpp"
#include "model/cylinder_geometry.hpp"
#include "model/hydraulics.hpp"
#include "sim/plant.hpp"
#include "sim/valve_profile.hpp"
#include "test_support.hpp"

namespace hydroarm {
namespace {

using model::Vec3;
constexpr int kSignals = 9;  // q1..q3, p1_1..p1_3, p2_1..p2_3, sampled every 1 ms
using Sample = std::array<double, kSignals>;
using Trace = std::vector<Sample>;
const char* const kNames[kSignals] = {"q1", "q2", "q3", "p1_1", "p1_2", "p1_3", "p2_1", "p2_2", "p2_3"};

constexpr double kSamplePeriodS = 1e-3;  // the control period and samples.csv's row period
constexpr double kDemoDurationS = 10.0;  // as the README runs the demo: --duration 10 --payload-kg 22.5
constexpr double kDemoPayloadKg = 22.5;

model::PlantParams scheme(const std::string& coupling, double rigid_step_s) {
  model::PlantParams p = test::defaults();
  p.integration.coupling = coupling;
  p.integration.rigid_body_step_s = rigid_step_s;
  p.integration.hydraulic_step_s = rigid_step_s;  // one RK4 substep per rigid step, as the defaults
  p.integration.control_period_s = kSamplePeriodS;
  return p;
}

template <class OnSample>
void run(const model::PlantParams& p, const sim::ValveProfile& profile, double payload_kg, double duration_s,
         OnSample&& on_sample) {
  sim::Plant plant(p, Vec3(0.0, 0.3, -1.2), payload_kg);
  const long n = std::lround(duration_s / kSamplePeriodS);
  for (long k = 0; k < n; ++k) {
    plant.step_control_period(profile.at(static_cast<double>(k) * kSamplePeriodS));  // as tools/openloop.cpp
    on_sample(plant);
  }
}

// The open-loop demo (experiments/openloop_demo.csv) of a scheme at a rigid step; runs are cached.
void no_friction(model::PlantParams& p) {
  for (auto& a : p.arm.actuators) {
    a.cylinder.viscous_friction_n_s_m = 0.0;
    a.cylinder.coulomb_friction_n = 0.0;
  }
}

const Trace& demo(const std::string& coupling, double rigid_step_s, bool friction = true) {
  static std::map<std::tuple<std::string, double, bool>, Trace> cache;
  auto [it, fresh] = cache.try_emplace({coupling, rigid_step_s, friction});
  if (fresh) {
    static const auto profile = sim::load_valve_profile(std::string(HYDROARM_SOURCE_DIR) + "/experiments/openloop_demo.csv");
    model::PlantParams p = scheme(coupling, rigid_step_s);
    if (!friction) no_friction(p);
    run(p, profile, kDemoPayloadKg, kDemoDurationS, [&](const sim::Plant& plant) {
      const auto& s = plant.truth().state;
      it->second.push_back({s.q_rad[0], s.q_rad[1], s.q_rad[2], s.p1_pa[0], s.p1_pa[1], s.p1_pa[2], s.p2_pa[0],
                            s.p2_pa[1], s.p2_pa[2]});
    });
  }
  return it->second;
}

Sample max_abs_diff(const Trace& a, const Trace& b) {
  Sample d{};
  for (std::size_t k = 0; k < a.size(); ++k)
    for (int j = 0; j < kSignals; ++j) d[j] = std::max(d[j], std::abs(a[k][j] - b[k][j]));
  return d;
}

Sample signal_range(const Trace& a) {
  Sample lo = a[0], hi = a[0];
  for (const auto& s : a)
    for (int j = 0; j < kSignals; ++j) {
      lo[j] = std::min(lo[j], s[j]);
      hi[j] = std::max(hi[j], s[j]);
    }
  Sample r{};
  for (int j = 0; j < kSignals; ++j) r[j] = hi[j] - lo[j];
  return r;
}

// Richardson extrapolation of a scheme of order `order` from steps h and h/2:
// y = y(h/2) + (y(h/2) - y(h)) / (2^order - 1), error O(h^(order+1)).
Trace richardson(const Trace& coarse, const Trace& fine, int order) {
  const double f = 1.0 / (std::pow(2.0, order) - 1.0);
  Trace r = fine;
  for (std::size_t k = 0; k < r.size(); ++k)
    for (int j = 0; j < kSignals; ++j) r[k][j] += f * (fine[k][j] - coarse[k][j]);
  return r;
}

// The candidate of issue 15: the second-order coupling at one rigid step per 1 ms control period.
const std::string kCandidate = "second_order";
constexpr double kCandidateStepS = 1e-3;

// The reference of both accuracy tests: the second-order scheme at 1/8 and 1/16 ms, extrapolated.
constexpr double kRefCoarseS = 1.25e-4, kRefFineS = 6.25e-5;
const Trace& reference() {
  static const Trace r = richardson(demo("second_order", kRefCoarseS), demo("second_order", kRefFineS), 2);
  return r;
}

// Observed order: when the step halves, the change between successive halvings shrinks by 2^p
// (order 2: 4, order 1: 2). Measured (22.5 kg, 1 -> 0.5 -> 0.25 ms), with friction: first_order
// 0.98-2.7, second_order 1.9-3.2; without friction both 3.97-4.01 on the boom and stick signals
// (q2, q3, p*_2, p*_3) and 2.2-3.0 on the swing's (q1, p*_1): the swing hits its end stop
// (see the next test).
TEST(Coupling, ObservedOrderWhenHalvingTheStep) {
  const double h = 1e-3;  // 1, 0.5, 0.25 ms: the range the defaults are chosen from
  for (const bool friction : {true, false})
    for (const std::string c : {"first_order", "second_order"}) {
      const Sample d1 = max_abs_diff(demo(c, h, friction), demo(c, h / 2, friction));
      const Sample d2 = max_abs_diff(demo(c, h / 2, friction), demo(c, h / 4, friction));
      std::cout << c << (friction ? "" : " (no friction)") << ": ratio of changes (1 -> 0.5 ms) / (0.5 -> 0.25 ms):";
      Sample ratio{};
      for (int j = 0; j < kSignals; ++j) {
        ratio[j] = d1[j] / d2[j];
        std::cout << " " << kNames[j] << " " << ratio[j];
      }
      std::cout << "\n";
      if (c == "second_order" && !friction) {
        // Boom and stick: second order (4; 3.5 leaves room for the 1e-3 spread measured).
        for (int j : {1, 2, 4, 5, 7, 8}) EXPECT_GT(ratio[j], 3.5) << kNames[j];
      }
      if (c == "first_order" && friction) {
        // Today's scheme with friction: at most about first order on some signal (else this
        // test would not tell the schemes apart).
        EXPECT_LT(*std::min_element(ratio.begin(), ratio.end()), 3.0);
      }
    }
}

// The same before the demo's first non-smooth event: the swing reaches its stroke end (the
// end stop, a compressive-only spring-damper, Eq. F_stop) at 1.954 s and its rod chamber the
// cavitation floor at 1.987 s (measured on the reference). Over the first 1.5 s, measured with
// friction: second_order 3.88-4.01 on every signal, first_order 1.77-2.87; without friction
// both 3.86-4.01. So today's first order is the friction's half-step velocity lag, which the
// second-order coupling removes; over the whole demo the end-stop impact and the cavitation
// bound both schemes' order (no fixed-step scheme crosses a kink at second order).
TEST(Coupling, ObservedOrderBeforeTheSwingsEndStop) {
  constexpr long kWindow = 1500;  // samples (1 ms): 0 - 1.5 s
  const Trace& ref = reference();
  for (int i = 0; i < model::kJoints; ++i) {  // the window is smooth: every joint inside its stroke
    const auto r = model::joint_range(model::make_cylinder_geometry(test::defaults().arm.actuators[i].cylinder));
    for (long k = 0; k < kWindow; ++k) ASSERT_TRUE(ref[k][i] >= r.lo_rad && ref[k][i] <= r.hi_rad) << i << " " << k;
  }
  auto cut = [](const Trace& t) { return Trace(t.begin(), t.begin() + kWindow); };
  for (const std::string c : {"first_order", "second_order"}) {
    const Sample d1 = max_abs_diff(cut(demo(c, 1e-3)), cut(demo(c, 5e-4)));
    const Sample d2 = max_abs_diff(cut(demo(c, 5e-4)), cut(demo(c, 2.5e-4)));
    Sample ratio{};
    std::cout << c << ", first 1.5 s: ratio of changes (1 -> 0.5 ms) / (0.5 -> 0.25 ms):";
    for (int j = 0; j < kSignals; ++j) {
      ratio[j] = d1[j] / d2[j];
      std::cout << " " << kNames[j] << " " << ratio[j];
    }
    std::cout << "\n";
    const double worst = *std::min_element(ratio.begin(), ratio.end());
    if (c == "second_order") {
      EXPECT_GT(worst, 3.5);  // order 2 (4) on every signal; 3.5 leaves room for the measured 3.88
    } else {
      EXPECT_LT(worst, 3.0);  // order 1 (2) somewhere: the test tells the schemes apart
    }
  }
}

// Issue 15's target, not met (kept to show the figure: run with --gtest_also_run_disabled_tests):
// every signal of the second-order scheme at order 2 with friction on, over the whole demo
// (the swing's end-stop impact included).
TEST(Coupling, DISABLED_SecondOrderOnEverySignalWithFriction) {
  const Sample d1 = max_abs_diff(demo("second_order", 1e-3), demo("second_order", 5e-4));
  const Sample d2 = max_abs_diff(demo("second_order", 5e-4), demo("second_order", 2.5e-4));
  for (int j = 0; j < kSignals; ++j) EXPECT_GT(d1[j] / d2[j], 3.0) << kNames[j];
}

// Errors against a Richardson reference of the plant itself (the second-order scheme at 1/8
// and 1/16 ms, extrapolated as order 2), as fractions of each signal's range over the demo.
// Measured: first_order at 0.25 ms 1.8e-5-3.9e-5 (angles), 3.8e-4-1.7e-3 (pressures);
// second_order at 0.5 ms 4.9e-6-1.7e-5 and 9.8e-5-1.1e-3, better on every signal; at 1 ms
// 1.5e-5-5.2e-5 and 3.1e-4-3.3e-3, worse on the pressures. The reference's own spread
// ((coarse - fine)/3) is up to 2.9e-5 of a pressure's range and the first-order scheme's own
// reference (order 1, 1/16 and 1/32 ms) agrees with it to 6.4e-5: the swing's order reduction
// (see above) limits the reference too, so comparisons are trusted only beyond ~1e-4.
Sample error_of(const std::string& coupling, double h) { return max_abs_diff(demo(coupling, h), reference()); }

TEST(Coupling, ErrorsAgainstRichardsonReference) {
  const Trace& ref = reference();
  const Sample range = signal_range(ref);
  const Sample ref_spread = max_abs_diff(demo("second_order", kRefCoarseS), demo("second_order", kRefFineS));
  const Trace ref1 = richardson(demo("first_order", kRefFineS), demo("first_order", kRefFineS / 2), 1);
  const Sample ref_agree = max_abs_diff(ref, ref1);
  struct Case {
    std::string coupling;
    double h;
  };
  for (const Case& c : {Case{"first_order", 2.5e-4}, Case{"second_order", 5e-4}, Case{"second_order", 1e-3}}) {
    const Sample e = error_of(c.coupling, c.h);
    std::cout << c.coupling << " at " << c.h * 1e3 << " ms: max error / range:";
    for (int j = 0; j < kSignals; ++j) std::cout << " " << kNames[j] << " " << e[j] / range[j];
    std::cout << "\n";
  }
  std::cout << "reference: min, max";
  Sample lo = ref[0], hi = ref[0];
  for (const auto& s : ref)
    for (int j = 0; j < kSignals; ++j) lo[j] = std::min(lo[j], s[j]), hi[j] = std::max(hi[j], s[j]);
  for (int j = 0; j < kSignals; ++j) std::cout << " " << kNames[j] << " " << lo[j] << ", " << hi[j];
  std::cout << "\nreference: (coarse - fine)/3 / range, first-order reference - it / range:";
  for (int j = 0; j < kSignals; ++j)
    std::cout << " " << kNames[j] << " " << ref_spread[j] / 3 / range[j] << ", " << ref_agree[j] / range[j];
  std::cout << "\n";
  // The second-order scheme at 0.5 ms (half today's cost) is more accurate than today's scheme at
  // 0.25 ms on every signal (measured margins 1.5x (p1_3) to 5x (p2_1)). The two references
  // (second and first order) differ by at most 0.4x the smaller error (q1, p2_1), so the
  // comparison is resolved; the bound 0.5 keeps that checked.
  const Sample e_old = error_of("first_order", 2.5e-4), e_new = error_of("second_order", 5e-4);
  for (int j = 0; j < kSignals; ++j) {
    EXPECT_LT(e_new[j], e_old[j]) << kNames[j];
    EXPECT_LT(ref_agree[j], 0.5 * e_new[j]) << kNames[j];  // the reference resolves the comparison
  }
}

// Issue 15's target, not met: the candidate (second_order at 1 ms) within 1e-4 of each
// signal's range of the reference (measured: pressures 3.1e-4-3.3e-3).
TEST(Coupling, DISABLED_CandidateWithinOneTenThousandthOfRange) {
  const Sample range = signal_range(reference());
  const Sample e = error_of(kCandidate, kCandidateStepS);
  for (int j = 0; j < kSignals; ++j) EXPECT_LT(e[j], 1e-4 * range[j]) << kNames[j];
}

// The conservative plant: friction, leakage and relief off, valves closed after a pulse. Then
// kinetic + potential + the fluid's stored energy is a constant of the motion (Eq. 1 and 5 with
// Q = 0). The fluid's energy: with dP/dt = -beta_e/V dV/dt, V e^{P/beta_e} is constant and
// E = V beta_e (e^{P/beta_e} - 1 - P/beta_e) has dE/dt = -P dV/dt, the work the chamber does on
// the piston.
struct EnergyRun {
  double drift_j = 0.0;    // max |E(t) - E(t0)| after the valves closed
  double peak_ke_j = 0.0;  // peak kinetic energy over the run
};

EnergyRun energy_run(const std::string& coupling, double rigid_step_s) {
  model::PlantParams p = scheme(coupling, rigid_step_s);
  no_friction(p);
  for (auto& a : p.arm.actuators) {
    a.cylinder.internal_leakage_m3_s_pa = 0.0;
    a.valve.null_leakage_m3_s_pa = 0.0;
  }
  p.arm.hydraulics.relief_gain_m3_s_pa = 0.0;  // off (below the loader's range: set here only)
  // A 0.1 s pulse on every joint, then closed: the spools settle as e^{-zeta wn t} (wn = 377
  // rad/s, zeta = 0.7: e^{-264 t}), so from t0 = 0.3 s the metered flows are below 1e-20 of
  // their pulse values and the energy is conserved.
  const auto profile = sim::parse_valve_profile("t_s,u1,u2,u3\n0,0.3,0.3,-0.3\n0.1,0,0,0\n", "pulse");
  constexpr double kClosedFromS = 0.3, kDurationS = 5.0;
  const auto nominal = control::make_nominal_arm(p.arm);
  std::array<model::ActuatorModel, model::kJoints> act;
  for (int i = 0; i < model::kJoints; ++i) act[i] = model::make_actuator_model(p.arm.actuators[i]);
  EnergyRun r;
  double e0 = 0.0;
  bool have_e0 = false;
  run(p, profile, kDemoPayloadKg, kDurationS, [&](const sim::Plant& plant) {
    const auto& s = plant.truth().state;
    const auto m = control::inertia_split(nominal, s.q_rad);
    const double ke = 0.5 * s.qd_rad_s.dot((m.mc + m.ml * kDemoPayloadKg) * s.qd_rad_s);
    double e = ke + model::potential_energy_j(p.arm, s.q_rad, kDemoPayloadKg);
    for (int i = 0; i < model::kJoints; ++i) {
      const double beta = model::cylinder_bulk_modulus_pa(p.arm, i);
      const auto v = model::chamber_volumes(act[i].a1_m2, act[i].a2_m2, act[i].stroke_m, act[i].vh1_m3, act[i].vh2_m3,
                                            p.arm.hydraulics.min_volume_m3, s.x_m[i]);
      for (const auto& [vol, pa] : {std::pair{v.v1_m3, s.p1_pa[i]}, std::pair{v.v2_m3, s.p2_pa[i]}})
        e += vol * beta * std::expm1(pa / beta) - vol * pa;  // V beta (e^{P/beta} - 1 - P/beta)
    }
    r.peak_ke_j = std::max(r.peak_ke_j, ke);
    if (s.t_s < kClosedFromS - 1e-9) return;
    if (!have_e0) {
      e0 = e;
      have_e0 = true;
    }
    r.drift_j = std::max(r.drift_j, std::abs(e - e0));
  });
  return r;
}

// Measured: first_order at 0.25 ms 8.2e-2 J (0.54 % of the 15 J peak kinetic energy);
// second_order at 1 ms 1.7e-2 J (4.9x smaller), at 0.5 ms 4.0e-3 J (20x smaller).
TEST(Coupling, EnergyDriftOfTheConservativePlant) {
  const EnergyRun old = energy_run("first_order", 2.5e-4);  // today's scheme and step
  const EnergyRun one = energy_run("second_order", 1e-3);
  const EnergyRun half = energy_run("second_order", 5e-4);
  std::cout << "energy drift: first_order at 0.25 ms " << old.drift_j << " J (" << 100 * old.drift_j / old.peak_ke_j
            << " % of peak KE " << old.peak_ke_j << " J); second_order at 1 ms " << one.drift_j << " J, at 0.5 ms "
            << half.drift_j << " J\n";
  EXPECT_GT(old.peak_ke_j, 0.5);               // the pulse really moves the arm
  EXPECT_LT(10.0 * half.drift_j, old.drift_j);  // the factor, at 0.5 ms
  EXPECT_LT(one.drift_j, old.drift_j);          // at 1 ms: smaller, not 10x (measured 4.9x)
  // Second order: the drift falls as h^2 (ratio 4 from 1 to 0.5 ms; 3 leaves room).
  EXPECT_GT(one.drift_j / half.drift_j, 3.0);
}

// Issue 15's target, not met at 1 ms: 10x smaller drift than today's at one rigid step per period.
TEST(Coupling, DISABLED_CandidateEnergyDriftTenTimesSmaller) {
  EXPECT_LT(10.0 * energy_run(kCandidate, kCandidateStepS).drift_j, energy_run("first_order", 2.5e-4).drift_j);
}

}  // namespace
}  // namespace hydroarm
