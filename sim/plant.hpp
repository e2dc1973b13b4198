#pragma once
// The simulated rig: ODE rigid-body arm + three valve-controlled cylinders.
//
// Loop contract: step(u, dt) holds the valve commands u (normalized, |u| <= 1) for dt, which
// must be a whole number of rigid-body steps. Each rigid-body step of length h_r: the piston
// forces at the step's start, applied as joint torques tau_i = dx_i/dq_i * F_i (paper Eq. 1,
// corrected: tau = (dx/dq)^T F) over one ODE dWorldStep; then the pressures and spools advance
// by RK4 substeps of h_h with the pistons moving at the mean velocity of that step. The step
// sizes and the coupling scheme (first or second order) come from IntegrationParams;
// sim/README.md, "Integration".
//
// What the controller may see is a model::Measurement (sensors.hpp). Everything true (state,
// payload, friction) is only in the GroundTruth record, for logging and scoring.

#include <array>
#include <string>
#include <vector>

#include "model/arm_kinematics.hpp"
#include "model/cylinder_geometry.hpp"
#include "model/hydraulics.hpp"
#include "sim/ode_arm.hpp"
#include "model/params.hpp"

namespace hydroarm::sim {

using namespace hydroarm::model;  // sim is built on the model's parameters and relations

struct PlantState {
  double t_s = 0.0;
  Vec3 q_rad = Vec3::Zero();
  Vec3 qd_rad_s = Vec3::Zero();
  Vec3 x_m = Vec3::Zero();      // cylinder displacements
  Vec3 xd_m_s = Vec3::Zero();
  Vec3 p1_pa = Vec3::Zero();    // chamber 1 (cap side), absolute
  Vec3 p2_pa = Vec3::Zero();    // chamber 2 (rod side), absolute
  Vec3 xv = Vec3::Zero();       // spool positions, normalized
  Vec3 u = Vec3::Zero();        // valve commands applied (after the |u| <= 1 limit)
};

// The plant's truth: for logging, scoring and tests, never for a controller.
struct GroundTruth {
  PlantState state;
  double payload_kg = 0.0;
  Vec3 cylinder_force_n = Vec3::Zero();    // total piston force, mean over the last step
  Vec3 friction_torque_nm = Vec3::Zero();  // (dx/dq) * friction force: part of the lumped disturbance T
  Vec3 tip_position_m = Vec3::Zero();
};

class Plant {
 public:
  // Starts at rest at q0 with chamber 2 at initial_rod_pressure and chamber 1 balancing gravity.
  // Throws std::invalid_argument naming the field for q0 outside the strokes or a payload
  // outside [0, payload_max_kg].
  Plant(const PlantParams& params, const Vec3& q0_rad, double payload_kg);

  void step(const Vec3& u, double dt_s);
  void step_control_period(const Vec3& u) { step(u, params_.integration.control_period_s); }

  // Between steps only; the motion is kept (the payload moves with the tip).
  void set_payload_kg(double payload_kg);
  // Between steps: new friction, leakage, bulk modulus and supply pressure (plant faults) from
  // `arm`; geometry and masses must be unchanged. The state (pressures, motion) is kept.
  void update_hydraulic_params(const ArmParams& arm);

  const GroundTruth& truth() const { return truth_; }
  const PlantParams& params() const { return params_; }
  const std::array<CylinderGeometry, kJoints>& geometry() const { return geom_; }

 private:
  // The piston forces a rigid step applied (at its start) and their friction part [N].
  struct StepForces {
    Vec3 force_n = Vec3::Zero();
    Vec3 friction_n = Vec3::Zero();
  };
  StepForces rigid_step(const Vec3& u);
  // The state at a rigid step's end: what the next rigid step starts from.
  void refresh_state(const Vec3& q_rad, const Vec3& qd_rad_s, const Vec3& x_m, const Vec3& dx_dq_m_rad);
  // The rest of the truth record (forces, friction torque, tip) after the last rigid step of a step().
  void refresh_outputs(const StepForces& last);

  PlantParams params_;
  std::array<CylinderGeometry, kJoints> geom_;
  std::array<ActuatorModel, kJoints> act_;
  std::array<ActuatorState, kJoints> fluid_{};
  OdeArm arm_;
  int n_hyd_;
  bool second_order_;  // integration.coupling == "second_order"
  // second_order: the joint rates ODE left after the last step, the mid-step velocity
  // v_{n-1/2} of Stormer-Verlet (at rest at the start: the plant starts in static balance).
  Vec3 qd_mid_rad_s_ = Vec3::Zero();
  Vec3 qd_mid_prev_rad_s_ = Vec3::Zero();  // v_{n-3/2}
  long rigid_steps_ = 0;  // time = count * h_r, never accumulated
  Vec3 dx_dq_ = Vec3::Zero();  // dx/dq at truth_.state.q_rad: the moment arms the next rigid step applies
  GroundTruth truth_;
};

// The plant's columns of samples.csv (true values, SI) and a state's values in that order:
// t_s, q*_rad, qd*_rad_s, x*_m, p1_*_pa, p2_*_pa, xv*, u*.
std::vector<std::string> plant_state_columns();
void append_plant_state(const PlantState& s, std::vector<double>& row);

void check_payload(const ArmParams& arm, double payload_kg);
void check_joint_angles(const std::array<CylinderGeometry, kJoints>& geom, const Vec3& q_rad);

}  // namespace hydroarm::sim
