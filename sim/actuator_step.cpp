#include "sim/actuator_step.hpp"

#include <algorithm>

namespace hydroarm::sim {

namespace {
ActuatorState axpy(const ActuatorState& s, double k, const ActuatorState& d) {
  return {s.p1_pa + k * d.p1_pa, s.p2_pa + k * d.p2_pa, s.xv + k * d.xv, s.xv_rate_1_s + k * d.xv_rate_1_s};
}
}  // namespace

ActuatorState actuator_rk4_step(const ActuatorModel& m, const HydraulicParams& h, const ActuatorState& s,
                                double x0_m, double xdot_m_s, double u, double h_s) {
  const double xm = x0_m + 0.5 * h_s * xdot_m_s;
  const double x1 = x0_m + h_s * xdot_m_s;
  const ActuatorState k1 = actuator_derivative(m, h, s, x0_m, xdot_m_s, u);
  const ActuatorState k2 = actuator_derivative(m, h, axpy(s, 0.5 * h_s, k1), xm, xdot_m_s, u);
  const ActuatorState k3 = actuator_derivative(m, h, axpy(s, 0.5 * h_s, k2), xm, xdot_m_s, u);
  const ActuatorState k4 = actuator_derivative(m, h, axpy(s, h_s, k3), x1, xdot_m_s, u);
  ActuatorState n{};
  n.p1_pa = s.p1_pa + h_s / 6.0 * (k1.p1_pa + 2.0 * k2.p1_pa + 2.0 * k3.p1_pa + k4.p1_pa);
  n.p2_pa = s.p2_pa + h_s / 6.0 * (k1.p2_pa + 2.0 * k2.p2_pa + 2.0 * k3.p2_pa + k4.p2_pa);
  n.xv = s.xv + h_s / 6.0 * (k1.xv + 2.0 * k2.xv + 2.0 * k3.xv + k4.xv);
  n.xv_rate_1_s = s.xv_rate_1_s + h_s / 6.0 * (k1.xv_rate_1_s + 2.0 * k2.xv_rate_1_s + 2.0 * k3.xv_rate_1_s + k4.xv_rate_1_s);
  // Constraints after the step: spool travel and cavitation floor.
  if (n.xv > 1.0 || n.xv < -1.0) {
    n.xv = std::clamp(n.xv, -1.0, 1.0);
    n.xv_rate_1_s = 0.0;
  }
  n.p1_pa = std::max(n.p1_pa, h.cavitation_floor_pa);
  n.p2_pa = std::max(n.p2_pa, h.cavitation_floor_pa);
  return n;
}

}  // namespace hydroarm::sim
