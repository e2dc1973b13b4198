#pragma once
// Forward kinematics of the 3-DOF backhoe arm (design reference section 2), world frame
// z up, base at the origin:
//   turret: R0 = Rz(q1), swing axis z through the origin
//   boom:   R1 = Rz(q1) Ry(-q2), joint at o1 = Rz(q1) (r_foot, 0, h_foot), axis -y of the turret
//           (q2 = boom elevation from horizontal; positive raises the boom)
//   stick:  R2 = Rz(q1) Ry(-(q2 + q3)), joint at o2 = o1 + R1 (L_boom, 0, 0), same axis
//           (q3 = stick angle relative to the boom; negative folds down)
// Each link's x axis runs along the link. Used to build and read the ODE world.

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "model/params.hpp"

namespace hydroarm::model {

using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;

struct ArmFrames {
  Mat3 rot[kJoints];          // link frame rotations (turret, boom, stick)
  Vec3 joint_origin[kJoints]; // joint positions [m]
  Vec3 joint_axis[kJoints];   // unit axes, world frame (positive q by the right-hand rule)
  Vec3 com[kJoints];          // link COMs without tool and payload [m]
  Vec3 tip;                   // stick tip: tool and payload point masses [m]
};

ArmFrames forward_kinematics(const ArmParams& arm, const Vec3& q_rad);

}  // namespace hydroarm::model

namespace hydroarm::model {
// Static gravity torque G(q) = dV/dq [N*m] of links, tool and payload (V = g * sum m z_com),
// by central differences of V. Used to start the plant in static balance; the controller's
// model computes G analytically in control/nominal_model.hpp.
Vec3 gravity_torque_nm(const ArmParams& arm, const Vec3& q_rad, double payload_kg);
// The potential energy V = g * sum m z_com [J] of links, tool and payload (base at z = 0).
double potential_energy_j(const ArmParams& arm, const Vec3& q_rad, double payload_kg);
}  // namespace hydroarm::model
