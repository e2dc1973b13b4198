#include "model/hydraulics.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "model/cylinder_geometry.hpp"

namespace hydroarm::model {

ActuatorModel make_actuator_model(const ActuatorParams& p) {
  const CylinderGeometry g = make_cylinder_geometry(p.cylinder);
  ActuatorModel m{};
  m.a1_m2 = g.area_cap_m2;
  m.a2_m2 = g.area_rod_m2;
  m.stroke_m = p.cylinder.stroke_m;
  m.vh1_m3 = p.cylinder.hose_volume_cap_m3;
  m.vh2_m3 = p.cylinder.hose_volume_rod_m3;
  m.kq1 = p.valve.flow_gain_cap_m3_s_sqrtpa;
  m.kq2 = p.valve.flow_gain_rod_m3_s_sqrtpa;
  m.wn_rad_s = 2.0 * std::numbers::pi * p.valve.spool_natural_frequency_hz;
  m.zeta = p.valve.spool_damping_ratio;
  m.c_null_m3_s_pa = p.valve.null_leakage_m3_s_pa;
  m.c_int_m3_s_pa = p.cylinder.internal_leakage_m3_s_pa;
  m.b_n_s_m = p.cylinder.viscous_friction_n_s_m;
  m.fc_n = p.cylinder.coulomb_friction_n;
  m.vc_m_s = p.cylinder.coulomb_velocity_m_s;
  m.k_stop_n_m = p.cylinder.end_stop_stiffness_n_m;
  m.c_stop_n_s_m = p.cylinder.end_stop_damping_n_s_m;
  m.beta_factor = p.cylinder.bulk_modulus_factor;
  return m;
}

double orifice_sqrt(double dp_pa, double p_transition_pa) {
  // Turbulent sgn(dp) sqrt|dp| far from 0, laminar (linear) near it: integrable at dp = 0.
  return dp_pa / std::sqrt(std::sqrt(dp_pa * dp_pa + p_transition_pa * p_transition_pa));
}

ActuatorFlows actuator_flows(const ActuatorModel& m, const HydraulicParams& h, const ActuatorState& s) {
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

ActuatorState actuator_derivative(const ActuatorModel& m, const HydraulicParams& h, const ActuatorState& s,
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

PistonForce piston_force(const ActuatorModel& m, const ActuatorState& s, double x_m, double xdot_m_s) {
  PistonForce f{};
  f.pressure_n = m.a1_m2 * s.p1_pa - m.a2_m2 * s.p2_pa;
  f.friction_n = m.b_n_s_m * xdot_m_s + m.fc_n * std::tanh(xdot_m_s / m.vc_m_s);
  if (x_m < 0.0) {
    f.end_stop_n = std::max(0.0, -m.k_stop_n_m * x_m - m.c_stop_n_s_m * xdot_m_s);
  } else if (x_m > m.stroke_m) {
    f.end_stop_n = -std::max(0.0, m.k_stop_n_m * (x_m - m.stroke_m) + m.c_stop_n_s_m * xdot_m_s);
  }
  return f;
}

double friction_slope_n_s_m(const ActuatorModel& m, double xdot_m_s) {
  const double t = std::tanh(xdot_m_s / m.vc_m_s);
  return m.b_n_s_m + m.fc_n / m.vc_m_s * (1.0 - t * t);
}

}  // namespace hydroarm::model
