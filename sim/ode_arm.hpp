#pragma once
// The arm's rigid-body dynamics on ODE (Open Dynamics Engine, double precision).
//
// Three bodies (turret, boom, stick) chained by hinges as in arm_kinematics.hpp; the tool and
// the payload are point masses at the stick tip, merged into the stick body (ODE bodies have
// their origin at their COM, so a payload change moves the stick body's origin and re-anchors
// its hinge, keeping the motion of every material point). Joint torques are applied with
// dJointAddHingeTorque; joint angles and rates are read from the bodies' relative rotations.
//
// Threading: each OdeArm owns its world and a self-threaded ODE threading implementation, so
// arms can be stepped in different threads (each thread is prepared for ODE on first use).
// ODE types stay inside ode_arm.cpp.

#include <memory>

#include "model/arm_kinematics.hpp"
#include "model/params.hpp"

namespace hydroarm::sim {

using namespace hydroarm::model;  // sim is built on the model's parameters and relations

class OdeArm {
 public:
  OdeArm(const ArmParams& arm, const IntegrationParams& integration, const Vec3& q0_rad, double payload_kg);
  ~OdeArm();
  OdeArm(OdeArm&&) noexcept;
  OdeArm& operator=(OdeArm&&) noexcept;
  OdeArm(const OdeArm&) = delete;
  OdeArm& operator=(const OdeArm&) = delete;

  // Places all bodies for joint angles q and rates qd (exactly consistent with the hinges).
  void set_state(const Vec3& q_rad, const Vec3& qd_rad_s);
  // Changes the tip point mass between steps; the arm's motion is kept.
  void set_payload_kg(double payload_kg);
  double payload_kg() const;

  // One dWorldStep with joint torques tau held over dt [N*m, s].
  void step(const Vec3& joint_torque_nm, double dt_s);
  // Adds to the next steps, per hinge, the torque c_i (target_i - qd_i') [N*m] with qd_i' the
  // joint rate the step produces: a linear damper solved implicitly by ODE (a hinge motor whose
  // constraint force mixing is 1/c_i: J v' = target - CFM lambda). c_i = 0 removes it.
  void set_implicit_damping(const Vec3& c_nm_s_rad, const Vec3& target_rad_s);

  Vec3 q_rad() const;
  Vec3 qd_rad_s() const;
  Vec3 tip_position_m() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace hydroarm::sim
