#include "control/nominal_model.hpp"

namespace hydroarm::control {

NominalArm make_nominal_arm(const model::ArmParams& arm) {
  NominalArm a{};
  a.g_m_s2 = arm.gravity_m_s2;
  a.r0_m = arm.boom_foot_radial_m;
  a.h0_m = arm.boom_foot_height_m;
  a.izz_turret_kgm2 = arm.turret.inertia_zz_kgm2;
  a.l1_m = arm.boom.length_m;
  a.c1_m = arm.boom.com_from_joint_m;
  a.m1_kg = arm.boom.mass_kg;
  a.i1_ax_kgm2 = arm.boom.inertia_axial_kgm2;
  a.i1_tr_kgm2 = arm.boom.inertia_transverse_kgm2;
  a.l2_m = arm.stick.length_m;
  a.c2_m = arm.stick.com_from_joint_m;
  a.m2_kg = arm.stick.mass_kg;
  a.i2_ax_kgm2 = arm.stick.inertia_axial_kgm2;
  a.i2_tr_kgm2 = arm.stick.inertia_transverse_kgm2;
  a.m_tool_kg = arm.tool_mass_kg;
  for (int i = 0; i < model::kJoints; ++i) a.cylinders[i] = model::make_cylinder_geometry(arm.actuators[i].cylinder);
  return a;
}

}  // namespace hydroarm::control
