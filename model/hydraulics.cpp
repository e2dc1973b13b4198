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
