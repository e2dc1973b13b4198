// Hydraulics (paper Eq. 5-8 + design reference section 3): the orifice law and its flow
// directions, and the full plant through hard valve reversals, stroke-end impacts, overrunning
// loads and a closed valve holding the arm.

#include <gtest/gtest.h>

#include <cmath>

#include "model/hydraulics.hpp"
#include "sim/plant.hpp"
#include "test_support.hpp"

namespace hydroarm {
namespace {

using model::Vec3;

const model::HydraulicParams& hyd() { return test::defaults().arm.hydraulics; }

TEST(Orifice, SignedRegularizedSquareRoot) {
  const double pcr = hyd().orifice_transition_pa;
  EXPECT_EQ(model::orifice_sqrt(0.0, pcr), 0.0);
  for (double dp : {1e3, 1e5, 1e6, 7e6}) {
    EXPECT_DOUBLE_EQ(model::orifice_sqrt(-dp, pcr), -model::orifice_sqrt(dp, pcr));  // odd
    EXPECT_LT(model::orifice_sqrt(dp, pcr), std::sqrt(dp));                         // below sqrt
  }
  // Turbulent far from 0: (1 + (pcr/dp)^2)^(-1/4) -> within 1e-4 of sqrt at dp = 100 p_cr.
  EXPECT_NEAR(model::orifice_sqrt(100 * pcr, pcr) / std::sqrt(100 * pcr), 1.0, 1e-4);
  // Laminar near 0: slope dp / sqrt(p_cr) (finite, so the ODE stays integrable).
  EXPECT_NEAR(model::orifice_sqrt(1.0, pcr), 1.0 / std::sqrt(pcr), 1e-9 / std::sqrt(pcr));
  // Monotonic.
  double prev = -1e9;
  for (double dp = -1e6; dp <= 1e6; dp += 1e3) {
    const double f = model::orifice_sqrt(dp, pcr);
    EXPECT_GT(f, prev);
    prev = f;
  }
}

TEST(Orifice, FlowDirectionsIncludingOverrunningAndIntensification) {
  const auto m = model::make_actuator_model(test::defaults().arm.actuators[1]);
  const auto& h = hyd();
  const double ps = h.supply_pressure_pa, pr = h.tank_pressure_pa;
  auto flows = [&](double p1, double p2, double xv) { return model::actuator_flows(m, h, {p1, p2, xv, 0.0}); };
  // Extending (xv > 0): P -> chamber 1, chamber 2 -> T.
  EXPECT_GT(flows(3e6, 2e6, 0.5).q1_in, 0.0);
  EXPECT_GT(flows(3e6, 2e6, 0.5).q2_out, 0.0);
  // Retracting (xv < 0): chamber 1 -> T, P -> chamber 2.
  EXPECT_LT(flows(3e6, 2e6, -0.5).q1_in, 0.0);
  EXPECT_LT(flows(3e6, 2e6, -0.5).q2_out, 0.0);
  // Overrunning load pushing against the supply: P1 > Ps with xv > 0 flows back to P.
  EXPECT_LT(flows(ps + 5e5, 2e6, 0.5).q1_in, 0.0);
  // Rod-side intensification, P2 > Ps with xv < 0: chamber 2 -> P (out of chamber 2).
  EXPECT_GT(flows(1e6, ps + 5e5, -0.5).q2_out, 0.0);
  // A cavitating return chamber takes oil from tank: P2 < Pr with xv > 0 flows in.
  EXPECT_LT(flows(3e6, 0.5 * pr, 0.5).q2_out, 0.0);
  // Closed valve: no metered flow.
  EXPECT_EQ(flows(3e6, 2e6, 0.0).q1_in, 0.0);
  EXPECT_EQ(flows(3e6, 2e6, 0.0).q2_out, 0.0);
}

// Every physical invariant of the plant at one instant.
void expect_physical(const sim::Plant& plant, double end_margin_m) {
  const auto& s = plant.truth().state;
  const auto& h = hyd();
  for (int i = 0; i < model::kJoints; ++i) {
    ASSERT_TRUE(std::isfinite(s.p1_pa[i]) && std::isfinite(s.p2_pa[i]) && std::isfinite(s.q_rad[i]))
        << "t " << s.t_s << " joint " << i;
    // Cavitation floor below, relief (never above 1.2 Ps) above.
    EXPECT_GE(s.p1_pa[i], h.cavitation_floor_pa);
    EXPECT_GE(s.p2_pa[i], h.cavitation_floor_pa);
    EXPECT_LE(s.p1_pa[i], 1.2 * h.supply_pressure_pa) << "t " << s.t_s << " joint " << i;
    EXPECT_LE(s.p2_pa[i], 1.2 * h.supply_pressure_pa) << "t " << s.t_s << " joint " << i;
    EXPECT_LE(std::abs(s.xv[i]), 1.0);
    const double stroke = test::defaults().arm.actuators[i].cylinder.stroke_m;
    EXPECT_GE(s.x_m[i], -end_margin_m) << "t " << s.t_s << " joint " << i;
    EXPECT_LE(s.x_m[i], stroke + end_margin_m) << "t " << s.t_s << " joint " << i;
  }
}

TEST(PlantHydraulics, HardValveReversalsStayPhysical) {
  // Full +-1 reversals every 50 ms for 2 s from mid-stroke. Extension and retraction speeds
  // differ (A1 != A2), so the duty cycle is skewed by A2/A1 to stay off the stroke ends.
  Vec3 q0;
  for (int i = 0; i < model::kJoints; ++i) {
    const auto r = model::joint_range(model::make_cylinder_geometry(test::defaults().arm.actuators[i].cylinder));
    q0[i] = 0.5 * (r.lo_rad + r.hi_rad);
  }
  sim::Plant plant(test::defaults(), q0, 50.0);
  double max_dp_dt = 0.0;
  Vec3 p_prev = plant.truth().state.p1_pa;
  for (int k = 0; k < 2000; ++k) {
    const double s = (k % 100) < 40 ? 1.0 : -1.0;  // 40 ms extend, 60 ms retract
    plant.step_control_period(Vec3(s, s, s));
    expect_physical(plant, 0.0);
    max_dp_dt = std::max(max_dp_dt, (plant.truth().state.p1_pa - p_prev).cwiseAbs().maxCoeff() / 1e-3);
    p_prev = plant.truth().state.p1_pa;
  }
  EXPECT_GT(max_dp_dt, 1e8);  // the reversals were hard: pressures swing by > 100 MPa/s
}

TEST(PlantHydraulics, StrokeEndImpactsStayPhysical) {
  sim::Plant plant(test::defaults(), Vec3(0.0, 0.3, -1.2), 22.5);
  double max_p = 0.0;
  for (int k = 0; k < 6000; ++k) {  // full speed into one end (3 s), then into the other
    const double s = k < 3000 ? 1.0 : -1.0;
    plant.step_control_period(Vec3(s, s, s));
    // End-stop spring 2e7 N/m against at most ~20 kN: penetration below 1.5 mm; bound 3 mm.
    expect_physical(plant, 3e-3);
    const auto& st = plant.truth().state;
    max_p = std::max({max_p, st.p1_pa.maxCoeff(), st.p2_pa.maxCoeff()});
  }
  // The impacts drove a chamber through the relief cracking pressure (so relief was exercised).
  EXPECT_GT(max_p, hyd().relief_crack_pa);
}

TEST(PlantHydraulics, OverrunningLoadLowersWithoutBreakingPhysics) {
  // Boom lowering (retract) with the heaviest payload: gravity helps the motion; chamber 1
  // carries the load and meters out to tank, chamber 2 is filled from supply.
  sim::Plant plant(test::defaults(), Vec3(0.0, 0.6, -1.2), 50.0);
  for (int k = 0; k < 800; ++k) {
    plant.step_control_period(Vec3(0.0, -0.6, 0.0));
    expect_physical(plant, 0.0);
  }
  const auto& s = plant.truth().state;
  EXPECT_LT(s.qd_rad_s[1], 0.0);  // moving down
  const auto m = model::make_actuator_model(test::defaults().arm.actuators[1]);
  const auto f = model::actuator_flows(m, hyd(), {s.p1_pa[1], s.p2_pa[1], s.xv[1], 0.0});
  EXPECT_LT(f.q1_in, 0.0);   // out of chamber 1, to tank
  EXPECT_LT(f.q2_out, 0.0);  // into chamber 2, from supply
  EXPECT_GT(m.a1_m2 * s.p1_pa[1], m.a2_m2 * s.p2_pa[1]);  // the cap side holds the load
}

TEST(PlantHydraulics, ClosedValveHoldsTheArm) {
  // Valves closed for 10 s at the home pose. The arm only creeps through the cylinders'
  // internal leakage (Ct = 2e-13 m^3/(s Pa)) and the valves' null leakage: measured at most
  // 2.0 mm (stick, 50 kg) in 10 s. Bound 3 mm, against a free fall of the full stroke in < 1 s.
  for (double payload : {0.0, 22.5, 50.0}) {
    sim::Plant plant(test::defaults(), Vec3(0.0, 0.3, -1.2), payload);
    const Vec3 x0 = plant.truth().state.x_m;
    for (int k = 0; k < 10000; ++k) plant.step_control_period(Vec3::Zero());
    const Vec3 drift = plant.truth().state.x_m - x0;
    for (int i = 0; i < model::kJoints; ++i) EXPECT_LT(std::abs(drift[i]), 3e-3) << "payload " << payload << " joint " << i;
    EXPECT_LT(plant.truth().state.qd_rad_s.norm(), 2e-3);
    expect_physical(plant, 0.0);
  }
}

}  // namespace
}  // namespace hydroarm
