#include "model/arm_kinematics.hpp"

namespace hydroarm::model {

ArmFrames forward_kinematics(const ArmParams& arm, const Vec3& q) {
  using Eigen::AngleAxisd;
  const Mat3 r0 = AngleAxisd(q[0], Vec3::UnitZ()).toRotationMatrix();
  const Mat3 r1 = r0 * AngleAxisd(-q[1], Vec3::UnitY()).toRotationMatrix();
  const Mat3 r2 = r0 * AngleAxisd(-(q[1] + q[2]), Vec3::UnitY()).toRotationMatrix();
  ArmFrames f;
  f.rot[0] = r0;
  f.rot[1] = r1;
  f.rot[2] = r2;
  f.joint_origin[0] = Vec3::Zero();
  f.joint_origin[1] = r0 * Vec3(arm.boom_foot_radial_m, 0.0, arm.boom_foot_height_m);
  f.joint_origin[2] = f.joint_origin[1] + r1 * Vec3(arm.boom.length_m, 0.0, 0.0);
  f.joint_axis[0] = Vec3::UnitZ();
  f.joint_axis[1] = r0 * Vec3(0.0, -1.0, 0.0);
  f.joint_axis[2] = f.joint_axis[1];
  f.com[0] = Vec3(0.0, 0.0, arm.turret.com_height_m);
  f.com[1] = f.joint_origin[1] + r1 * Vec3(arm.boom.com_from_joint_m, 0.0, 0.0);
  f.com[2] = f.joint_origin[2] + r2 * Vec3(arm.stick.com_from_joint_m, 0.0, 0.0);
  f.tip = f.joint_origin[2] + r2 * Vec3(arm.stick.length_m, 0.0, 0.0);
  return f;
}

}  // namespace hydroarm::model

namespace hydroarm::model {
double potential_energy_j(const ArmParams& arm, const Vec3& q, double payload_kg) {
  const ArmFrames f = forward_kinematics(arm, q);
  return arm.gravity_m_s2 * (arm.turret.mass_kg * f.com[0].z() + arm.boom.mass_kg * f.com[1].z() +
                             arm.stick.mass_kg * f.com[2].z() + (arm.tool_mass_kg + payload_kg) * f.tip.z());
}

Vec3 gravity_torque_nm(const ArmParams& arm, const Vec3& q, double payload_kg) {
  constexpr double kStep = 1e-6;  // rad; V is smooth, so the O(h^2) error is ~1e-12 relative
  Vec3 g;
  for (int i = 0; i < kJoints; ++i) {
    Vec3 qp = q, qm = q;
    qp[i] += kStep;
    qm[i] -= kStep;
    g[i] = (potential_energy_j(arm, qp, payload_kg) - potential_energy_j(arm, qm, payload_kg)) / (2.0 * kStep);
  }
  return g;
}
}  // namespace hydroarm::model
