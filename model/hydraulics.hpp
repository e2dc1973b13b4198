#pragma once
// Valve-controlled single-rod cylinder: paper Eq. (5)-(8) plus what a real rig has
// (design reference section 3). Per actuator, absolute pressures [Pa]:
//   dP1/dt = beta_e / V1(x) * ( Q1 - A1 xdot - Q_int + Q_null1 - Q_relief1)        Eq. (5)
//   dP2/dt = beta_e / V2(x) * (-Q2 + A2 xdot + Q_int + Q_null2 - Q_relief2)
//   V1 = max(Vh1 + A1 x, V_min),  V2 = max(Vh2 + A2 (stroke - x), V_min)
//   Q1 = kq1 xv f(Ps - P1) (xv >= 0),  kq1 xv f(P1 - Pr) (xv < 0)                  Eq. (6)-(8)
//   Q2 = kq2 xv f(P2 - Pr) (xv >= 0),  kq2 xv f(Ps - P2) (xv < 0)   (flow out of chamber 2)
//   f(dp) = dp / (dp^2 + p_cr^2)^(1/4)   signed, regularized sqrt: -> sgn(dp) sqrt|dp|
//   Q_int = Ct (P1 - P2);  Q_null_i = C_null ((Ps - Pi) + (Pr - Pi));  Q_relief = k_r max(0, P - P_crack)
//   spool: xv'' = wn^2 (u - xv) - 2 zeta wn xv',  |xv| <= 1, |u| <= 1
// The cavitation floor is a constraint: at the floor a falling pressure stops falling.
// Piston force on the load (positive extends, x increasing):
//   F = A1 P1 - A2 P2 - b xdot - Fc tanh(xdot / v_c) + F_stop(x, xdot)
// with F_stop a compressive-only spring-damper beyond both ends of the stroke.

#include <algorithm>
#include <cmath>

#include "model/params.hpp"

namespace hydroarm::model {

// Constants of one actuator, derived once from its parameters.
struct ActuatorModel {
  double a1_m2, a2_m2, stroke_m;
  double vh1_m3, vh2_m3;
  double kq1, kq2;            // m^3/(s*sqrt(Pa))
  double wn_rad_s, zeta;
  double c_null_m3_s_pa, c_int_m3_s_pa;
  double b_n_s_m, fc_n, vc_m_s;
  double k_stop_n_m, c_stop_n_s_m;
  double beta_factor;  // this cylinder's bulk modulus / hydraulics.bulk_modulus_pa
};

ActuatorModel make_actuator_model(const ActuatorParams& p);

// State of one actuator's fluid and valve.
struct ActuatorState {
  double p1_pa;
  double p2_pa;
  double xv;          // normalized spool position, [-1, 1]
  double xv_rate_1_s;
};

// Flows of one actuator at one instant [m^3/s]: the plant's pressure rates and the health
// regression's known inflows (health/pressure_regression) are both made of these.
struct ActuatorFlows {
  double q1_in;    // metered into chamber 1
  double q2_out;   // metered out of chamber 2
  double q_int;    // chamber 1 -> chamber 2 across the piston
  double q_relief1, q_relief2;
  double q_null1, q_null2;  // the closed valve's null leakage into each chamber
};

struct PistonForce {
  double pressure_n;  // A1 P1 - A2 P2
  double friction_n;  // opposing force, sign of xdot (subtracted)
  double end_stop_n;
  double total_n() const { return pressure_n - friction_n + end_stop_n; }
};

// f(dp) above. Inline, as are the flows and the pressure rates below: the plant's RK4 evaluates
// them four times per step, and inline the four evaluations compile into it without calls or
// state passed through memory (the same operations on the same operands, so the same results;
// sim/README.md, "Benchmark").
inline double orifice_sqrt(double dp_pa, double p_transition_pa) {
  // Turbulent sgn(dp) sqrt|dp| far from 0, laminar (linear) near it: integrable at dp = 0.
  return dp_pa / std::sqrt(std::sqrt(dp_pa * dp_pa + p_transition_pa * p_transition_pa));
}

// The chamber volumes of Eq. (5): V1 = max(Vh1 + A1 x, V_min), V2 = max(Vh2 + A2 (stroke - x), V_min).
// One function for the plant's pressure rates and the controller's Q_Lda and valve inversion.
struct ChamberVolumes {
  double v1_m3, v2_m3;
};
inline ChamberVolumes chamber_volumes(double a1_m2, double a2_m2, double stroke_m, double vh1_m3, double vh2_m3,
                                      double min_volume_m3, double x_m) {
  return {std::max(vh1_m3 + a1_m2 * x_m, min_volume_m3), std::max(vh2_m3 + a2_m2 * (stroke_m - x_m), min_volume_m3)};
}

// The valve's flow map (Eq. 6-8): the pressure drops across the two metering edges the spool
// opens. Extending (xv >= 0): supply -> chamber 1 and chamber 2 -> tank; retracting: chamber
// 1 -> tank and supply -> chamber 2. Q1 = kq1 xv f(dp1), Q2 = kq2 xv f(dp2) in the plant; the
// controller inverts the same map (Eq. 31) with sqrt(max(dp, dp_min)).
struct MeteringDrops {
  double dp1_pa, dp2_pa;
};
inline MeteringDrops metering_drops(double supply_pa, double tank_pa, double p1_pa, double p2_pa, bool extending) {
  return extending ? MeteringDrops{supply_pa - p1_pa, p2_pa - tank_pa} : MeteringDrops{p1_pa - tank_pa, supply_pa - p2_pa};
}

inline ActuatorFlows actuator_flows(const ActuatorModel& m, const HydraulicParams& h, const ActuatorState& s) {
  const double pcr = h.orifice_transition_pa;
  ActuatorFlows f{};
  const MeteringDrops dp = metering_drops(h.supply_pressure_pa, h.tank_pressure_pa, s.p1_pa, s.p2_pa, s.xv >= 0.0);
  f.q1_in = m.kq1 * s.xv * orifice_sqrt(dp.dp1_pa, pcr);
  f.q2_out = m.kq2 * s.xv * orifice_sqrt(dp.dp2_pa, pcr);
  f.q_int = m.c_int_m3_s_pa * (s.p1_pa - s.p2_pa);
  f.q_relief1 = h.relief_gain_m3_s_pa * std::max(0.0, s.p1_pa - h.relief_crack_pa);
  f.q_relief2 = h.relief_gain_m3_s_pa * std::max(0.0, s.p2_pa - h.relief_crack_pa);
  const double ps = h.supply_pressure_pa, pr = h.tank_pressure_pa;
  f.q_null1 = m.c_null_m3_s_pa * ((ps - s.p1_pa) + (pr - s.p1_pa));
  f.q_null2 = m.c_null_m3_s_pa * ((ps - s.p2_pa) + (pr - s.p2_pa));
  return f;
}

inline ActuatorState actuator_derivative(const ActuatorModel& m, const HydraulicParams& h, const ActuatorState& s,
                                         double x_m, double xdot_m_s, double u) {
  const ActuatorFlows f = actuator_flows(m, h, s);
  const auto [v1, v2] = chamber_volumes(m.a1_m2, m.a2_m2, m.stroke_m, m.vh1_m3, m.vh2_m3, h.min_volume_m3, x_m);

  const double beta_pa = h.bulk_modulus_pa * m.beta_factor;  // this cylinder's effective beta_e
  ActuatorState d{};
  d.p1_pa = beta_pa / v1 * (f.q1_in - m.a1_m2 * xdot_m_s - f.q_int + f.q_null1 - f.q_relief1);
  d.p2_pa = beta_pa / v2 * (-f.q2_out + m.a2_m2 * xdot_m_s + f.q_int + f.q_null2 - f.q_relief2);
  // Cavitation floor as a constraint on dP/dt, not a clip of P.
  if (s.p1_pa <= h.cavitation_floor_pa && d.p1_pa < 0.0) d.p1_pa = 0.0;
  if (s.p2_pa <= h.cavitation_floor_pa && d.p2_pa < 0.0) d.p2_pa = 0.0;

  const double uc = std::clamp(u, -1.0, 1.0);
  d.xv = s.xv_rate_1_s;
  d.xv_rate_1_s = m.wn_rad_s * m.wn_rad_s * (uc - s.xv) - 2.0 * m.zeta * m.wn_rad_s * s.xv_rate_1_s;
  // Spool against its travel limit: it cannot move further out.
  if ((s.xv >= 1.0 && d.xv > 0.0) || (s.xv <= -1.0 && d.xv < 0.0)) d.xv = 0.0;
  return d;
}

PistonForce piston_force(const ActuatorModel& m, const ActuatorState& s, double x_m, double xdot_m_s);
// d(friction_n)/d(xdot) [N*s/m] of piston_force: b + (Fc / v_c) (1 - tanh^2(xdot / v_c)).
double friction_slope_n_s_m(const ActuatorModel& m, double xdot_m_s);

}  // namespace hydroarm::model
