#include "sim/plant.hpp"

#include "sim/actuator_step.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

namespace hydroarm::sim {

namespace {
std::array<CylinderGeometry, kJoints> make_geometry(const ArmParams& arm) {
  std::array<CylinderGeometry, kJoints> g;
  for (int i = 0; i < kJoints; ++i) g[i] = make_cylinder_geometry(arm.actuators[i].cylinder);
  return g;
}
std::array<ActuatorModel, kJoints> make_models(const ArmParams& arm) {
  std::array<ActuatorModel, kJoints> m;
  for (int i = 0; i < kJoints; ++i) m[i] = make_actuator_model(arm.actuators[i]);
  return m;
}
}  // namespace

namespace {
// cylinder_x and cylinder_dx_dq at each joint angle, sharing the pin length: one cos and one sqrt
// instead of two of each (the same expressions on the same operands, so the same bits). The
// plant needs both at every rigid step's end; model::cylinder_kinematics would add d2x/dq2.
void piston_kinematics(const std::array<CylinderGeometry, kJoints>& geom, const Vec3& q_rad, Vec3& x_m,
                       Vec3& dx_dq_m_rad) {
  for (int i = 0; i < kJoints; ++i) {
    const double phi = pin_angle(geom[i], q_rad[i]);
    const double l = pin_length_at(geom[i], std::cos(phi));
    x_m[i] = l - geom[i].l_min_m;
    dx_dq_m_rad[i] = moment_arm_at(geom[i], std::sin(phi), l);
  }
}

// Validates the start before the ODE world is built.
const ArmParams& checked_arm(const ArmParams& arm, const std::array<CylinderGeometry, kJoints>& geom, const Vec3& q0,
                             double payload_kg) {
  check_payload(arm, payload_kg);
  check_joint_angles(geom, q0);
  return arm;
}
}  // namespace

std::vector<std::string> plant_state_columns() {
  std::vector<std::string> c{"t_s"};
  auto add = [&c](const std::string& pre, const std::string& post) {
    for (int i = 1; i <= kJoints; ++i) c.push_back(pre + std::to_string(i) + post);
  };
  add("q", "_rad");
  add("qd", "_rad_s");
  add("x", "_m");
  add("p1_", "_pa");
  add("p2_", "_pa");
  add("xv", "");
  add("u", "");
  return c;
}

void append_plant_state(const PlantState& s, std::vector<double>& row) {
  row.push_back(s.t_s);
  for (const Vec3* v : {&s.q_rad, &s.qd_rad_s, &s.x_m, &s.p1_pa, &s.p2_pa, &s.xv, &s.u})
    for (int i = 0; i < kJoints; ++i) row.push_back((*v)[i]);
}

void check_payload(const ArmParams& arm, double payload_kg) {
  if (!std::isfinite(payload_kg) || payload_kg < 0.0 || payload_kg > arm.payload_max_kg) {
    std::ostringstream os;
    os << "payload_kg = " << payload_kg << " is out of range; allowed [0, " << arm.payload_max_kg << "] kg";
    throw std::invalid_argument(os.str());
  }
}

void check_joint_angles(const std::array<CylinderGeometry, kJoints>& geom, const Vec3& q) {
  for (int i = 0; i < kJoints; ++i) {
    const JointRange r = joint_range(geom[i]);
    if (!std::isfinite(q[i]) || q[i] < r.lo_rad || q[i] > r.hi_rad) {
      std::ostringstream os;
      os << "q0[" << i << "] = " << q[i] << " rad is outside the cylinder stroke; allowed [" << r.lo_rad << ", "
         << r.hi_rad << "] rad";
      throw std::invalid_argument(os.str());
    }
  }
}

Plant::Plant(const PlantParams& params, const Vec3& q0, double payload_kg)
    : params_(params),
      geom_(make_geometry(params.arm)),
      act_(make_models(params.arm)),
      arm_(checked_arm(params.arm, geom_, q0, payload_kg), params.integration, q0, payload_kg),
      n_hyd_(hydraulic_substeps(params.integration)),
      second_order_(params.integration.coupling == "second_order") {
  const HydraulicParams& h = params_.arm.hydraulics;
  const Vec3 g = gravity_torque_nm(params_.arm, q0, payload_kg);
  Vec3 force = Vec3::Zero();
  for (int i = 0; i < kJoints; ++i) {
    // Static balance: (dx/dq) (A1 P1 - A2 P2) = G  ->  P1 = (G / (dx/dq) + A2 P2) / A1.
    const double arm_m = cylinder_dx_dq(geom_[i], q0[i]);
    const double p2 = h.initial_rod_pressure_pa;
    const double p1 = (g[i] / arm_m + act_[i].a2_m2 * p2) / act_[i].a1_m2;
    fluid_[i] = {std::clamp(p1, h.cavitation_floor_pa, h.relief_crack_pa), p2, 0.0, 0.0};
    force[i] = act_[i].a1_m2 * fluid_[i].p1_pa - act_[i].a2_m2 * fluid_[i].p2_pa;
  }
  truth_.payload_kg = payload_kg;
  const Vec3 q = arm_.q_rad();  // ODE's reading of q0, as every later step reads q
  Vec3 x, dxdq;
  piston_kinematics(geom_, q, x, dxdq);
  refresh_state(q, Vec3::Zero(), x, dxdq);
  refresh_outputs({force, Vec3::Zero()});
}

void Plant::set_payload_kg(double payload_kg) {
  check_payload(params_.arm, payload_kg);
  arm_.set_payload_kg(payload_kg);
  truth_.payload_kg = payload_kg;
}

void Plant::update_hydraulic_params(const ArmParams& arm) {
  params_.arm.hydraulics = arm.hydraulics;
  for (int i = 0; i < kJoints; ++i) {
    params_.arm.actuators[i] = arm.actuators[i];
    act_[i] = make_actuator_model(arm.actuators[i]);
  }
}

void Plant::step(const Vec3& u_in, double dt_s) {
  const double hr = params_.integration.rigid_body_step_s;
  const double n = std::round(dt_s / hr);
  if (n < 1.0 || std::abs(dt_s - n * hr) > 1e-9 * dt_s)
    throw std::invalid_argument("Plant::step: dt_s must be a whole number of rigid_body_step_s");
  Vec3 u;
  for (int i = 0; i < kJoints; ++i) u[i] = std::isfinite(u_in[i]) ? std::clamp(u_in[i], -1.0, 1.0) : 0.0;
  StepForces last{};
  for (int k = 0; k < static_cast<int>(n); ++k) last = rigid_step(u);
  refresh_outputs(last);  // what only the caller reads: once per step, not per rigid step
  truth_.state.u = u;
}

Plant::StepForces Plant::rigid_step(const Vec3& u) {
  // Mechanics first, then the fluid over the same interval with the piston motion ODE
  // actually produced: the chamber volumes the pressures see are exactly the arm's.
  //
  // dWorldStep is a kick then a drift: v' = v + h a(q_n, v, F_n), q_{n+1} = q_n + h v'. With
  // the pressures P_n synchronous with q_n and the fluid advanced along the straight piston
  // path x_n -> x_{n+1}, that is Stormer-Verlet (leapfrog) if v' is read as the mid-step
  // velocity v_{n+1/2} (Hairer, Lubich, Wanner, "Geometric numerical integration", 2006,
  // Sec. I.1.4: second order, symplectic, no energy drift). "first_order" reads it as the
  // step-end velocity v_{n+1} (symplectic Euler): the reported q-dot and the friction at the
  // next step's start are off by h/2 * qdd, which makes the whole trajectory O(h).
  // "second_order" takes the step-end velocity as v_{n+1} = v_{n+1/2} + (h/2) a_n with the
  // acceleration the kick applied, a_n = (v_{n+1/2} - v_{n-1/2}) / h: an O(h^2) velocity, used
  // for the report, the sensors' truth and the velocity-dependent forces (friction, end-stop
  // damping) at the next step's start. Same cost: one dWorldStep and one fluid update per step.
  const double hr = params_.integration.rigid_body_step_s;
  const double hh = params_.integration.hydraulic_step_s;
  const HydraulicParams& hp = params_.arm.hydraulics;
  const PlantState& s0 = truth_.state;  // q, x, qd, xd at the start of the step (qd, xd: see above)
  const Vec3& dxdq = dx_dq_;  // at s0.q_rad: computed when the last step ended
  Vec3 tau, force, friction;
  for (int i = 0; i < kJoints; ++i) {
    const PistonForce f = piston_force(act_[i], fluid_[i], s0.x_m[i], s0.xd_m_s[i]);
    force[i] = f.total_n();
    friction[i] = f.friction_n;
    tau[i] = dxdq[i] * force[i];
  }
  if (second_order_) {
    // The friction's tanh is stiff near xdot = 0 (Fc/v_c = 1.5e5 N*s/m against ~40 kg of
    // stick at the piston: an explicit force is unstable for h > ~0.5 ms). Its linearization
    // c = dF/dxdot is added implicitly, c (v_pred - v_{n+1/2}) with v_pred = 2 v_{n-1/2} -
    // v_{n-3/2} the linear prediction of the velocity the step produces: the difference is
    // O(h^2), so the scheme stays second order, and the damper is solved at the step's end
    // velocity (stable for any c, linearly implicit as a Rosenbrock method).
    Vec3 c, target;
    for (int i = 0; i < kJoints; ++i) c[i] = friction_slope_n_s_m(act_[i], s0.xd_m_s[i]) * dxdq[i] * dxdq[i];
    target = 2.0 * qd_mid_rad_s_ - qd_mid_prev_rad_s_;
    arm_.set_implicit_damping(c, target);
  }
  const Vec3 x0 = s0.x_m;
  arm_.step(tau, hr);
  const Vec3 q1 = arm_.q_rad();
  Vec3 x1, dxdq1;
  piston_kinematics(geom_, q1, x1, dxdq1);
  for (int i = 0; i < kJoints; ++i) {
    const double xd = (x1[i] - x0[i]) / hr;  // mean piston velocity over the step
    for (int k = 0; k < n_hyd_; ++k)
      fluid_[i] = actuator_rk4_step(act_[i], hp, fluid_[i], x0[i] + k * hh * xd, xd, u[i], hh);
  }
  ++rigid_steps_;
  truth_.state.t_s = static_cast<double>(rigid_steps_) * hr;
  const Vec3 qd_ode = arm_.qd_rad_s();
  if (second_order_) {
    const Vec3 qd_end = qd_ode + 0.5 * (qd_ode - qd_mid_rad_s_);  // v_{n+1/2} + (h/2) a_n
    qd_mid_prev_rad_s_ = qd_mid_rad_s_;
    qd_mid_rad_s_ = qd_ode;
    refresh_state(q1, qd_end, x1, dxdq1);
  } else {
    refresh_state(q1, qd_ode, x1, dxdq1);
  }
  return {force, friction};
}

void Plant::refresh_state(const Vec3& q_rad, const Vec3& qd_rad_s, const Vec3& x_m, const Vec3& dx_dq_m_rad) {
  PlantState& s = truth_.state;
  s.q_rad = q_rad;
  s.qd_rad_s = qd_rad_s;
  s.x_m = x_m;
  dx_dq_ = dx_dq_m_rad;
  for (int i = 0; i < kJoints; ++i) {
    s.xd_m_s[i] = dx_dq_[i] * s.qd_rad_s[i];
    s.p1_pa[i] = fluid_[i].p1_pa;
    s.p2_pa[i] = fluid_[i].p2_pa;
    s.xv[i] = fluid_[i].xv;
  }
}

void Plant::refresh_outputs(const StepForces& last) {
  for (int i = 0; i < kJoints; ++i) truth_.friction_torque_nm[i] = dx_dq_[i] * last.friction_n[i];
  truth_.cylinder_force_n = last.force_n;
  truth_.tip_position_m = arm_.tip_position_m();
}

}  // namespace hydroarm::sim
