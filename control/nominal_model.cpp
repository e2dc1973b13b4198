#include "control/nominal_model.hpp"

#include <cmath>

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

JointKinematics joint_kinematics(const NominalArm& a, const Vec3& q) {
  JointKinematics k;
  k.trig = joint_trig(q);
  for (int i = 0; i < 3; ++i) {
    const model::CylinderKinematics c = model::cylinder_kinematics(a.cylinders[i], q[i]);
    k.x_m[i] = c.x_m;
    k.jac[i] = c.dx_dq_m;
    k.djac[i] = c.d2x_dq2_m;
  }
  return k;
}

namespace {

// d2M/dq_k dq_l for k, l in {q2, q3} (indices 1, 2), split in m_L: the derivatives of
// inertia_split's dM/dq expressions (r_b, r_s, r_t the radial distances, I_ax sin^2 + I_tr cos^2
// the slender links' swing inertia).
struct InertiaSecondDerivatives {
  std::array<std::array<Mat3, 3>, 3> c, l;  // [k][l]; zero where k or l is 0
};

InertiaSecondDerivatives inertia_second_derivatives(const NominalArm& a, const JointTrig<double>& tr) {
  const double c_1 = tr.c_1, s_1 = tr.s_1, c_12 = tr.c_12, s_12 = tr.s_12, c3 = tr.c3;
  const double l1 = a.l1_m, l2 = a.l2_m, c1 = a.c1_m, c2 = a.c2_m, mt = a.m_tool_kg;
  const double rb = a.r0_m + c1 * c_1;
  const double rs = a.r0_m + l1 * c_1 + c2 * c_12;
  const double rt = a.r0_m + l1 * c_1 + l2 * c_12;
  const double drb2 = -c1 * s_1;
  const double drs2 = -l1 * s_1 - c2 * s_12, drs3 = -c2 * s_12;
  const double drt2 = -l1 * s_1 - l2 * s_12, drt3 = -l2 * s_12;
  // Second derivatives of the radii: d2r/dq2^2, d2r/dq2dq3 (= d2r/dq3^2 for r_s, r_t).
  const double ddrb22 = -c1 * c_1;
  const double ddrs22 = -l1 * c_1 - c2 * c_12, ddrs23 = -c2 * c_12;
  const double ddrt22 = -l1 * c_1 - l2 * c_12, ddrt23 = -l2 * c_12;
  // d2/dth2 of I_ax sin^2 th + I_tr cos^2 th = 2 (I_ax - I_tr) cos 2th.
  const double ddizb = 2.0 * (a.i1_ax_kgm2 - a.i1_tr_kgm2) * (c_1 * c_1 - s_1 * s_1);
  const double ddizs = 2.0 * (a.i2_ax_kgm2 - a.i2_tr_kgm2) * (c_12 * c_12 - s_12 * s_12);
  // d/dr (r dr) = dr dr' + r ddr for the m r^2 / 2 terms.
  const auto rr = [](double r, double dra, double drb, double ddr) { return 2.0 * (dra * drb + r * ddr); };

  InertiaSecondDerivatives d;
  for (auto* part : {&d.c, &d.l})
    for (auto& row : *part)
      for (auto& m : row) m.setZero();
  d.c[1][1](0, 0) = a.m1_kg * rr(rb, drb2, drb2, ddrb22) + ddizb + a.m2_kg * rr(rs, drs2, drs2, ddrs22) + ddizs +
                    mt * rr(rt, drt2, drt2, ddrt22);
  d.c[1][2](0, 0) = d.c[2][1](0, 0) = a.m2_kg * rr(rs, drs2, drs3, ddrs23) + ddizs + mt * rr(rt, drt2, drt3, ddrt23);
  d.c[2][2](0, 0) = a.m2_kg * rr(rs, drs3, drs3, ddrs23) + ddizs + mt * rr(rt, drt3, drt3, ddrt23);
  d.l[1][1](0, 0) = rr(rt, drt2, drt2, ddrt22);
  d.l[1][2](0, 0) = d.l[2][1](0, 0) = rr(rt, drt2, drt3, ddrt23);
  d.l[2][2](0, 0) = rr(rt, drt3, drt3, ddrt23);
  // The boom/stick block depends on q3 through cos q3 alone.
  const double ddm22_tip = -2.0 * l1 * l2 * c3, ddm23_tip = -l1 * l2 * c3;
  d.c[2][2](1, 1) = -2.0 * a.m2_kg * l1 * c2 * c3 + mt * ddm22_tip;
  d.c[2][2](1, 2) = d.c[2][2](2, 1) = -a.m2_kg * l1 * c2 * c3 + mt * ddm23_tip;
  d.l[2][2](1, 1) = ddm22_tip;
  d.l[2][2](1, 2) = d.l[2][2](2, 1) = ddm23_tip;
  return d;
}

}  // namespace

InverseDynamicsDq inverse_dynamics_dq(const NominalArm& a, const JointTrig<double>& tr, const InertiaSplit<double>& in,
                                      const Vec3& qd, const Vec3& v, const Vec3& acc) {
  const InertiaSecondDerivatives dd = inertia_second_derivatives(a, tr);
  // dG/dq (gravity_split differentiated): G depends on q2, q3 through cos q2, cos(q2 + q3).
  const double s_1 = tr.s_1, s_12 = tr.s_12;
  const double dtip3 = -a.g_m_s2 * a.l2_m * s_12;  // d tip3 / dq2 = d tip3 / dq3
  const double dtip2_2 = -a.g_m_s2 * a.l1_m * s_1 + dtip3;
  const double dgc2_3 = -a.g_m_s2 * a.m2_kg * a.c2_m * s_12 + a.m_tool_kg * dtip3;
  Mat3 dgc = Mat3::Zero(), dgl = Mat3::Zero();
  dgc(1, 1) = -a.g_m_s2 * (a.m1_kg * a.c1_m * s_1 + a.m2_kg * (a.l1_m * s_1 + a.c2_m * s_12)) +
              a.m_tool_kg * dtip2_2;
  dgc(1, 2) = dgc(2, 1) = dgc(2, 2) = dgc2_3;
  dgl(1, 1) = dtip2_2;
  dgl(1, 2) = dgl(2, 1) = dgl(2, 2) = dtip3;
  InverseDynamicsDq out;
  out.dtau_c_dq.col(0).setZero();
  out.dtau_l_dq.col(0).setZero();
  for (int l = 1; l < 3; ++l) {
    // christoffel_times assumes its k = 0 entry zero: d(dM/dq1)/dq_l = 0.
    const std::array<Mat3, 3> ddc{Mat3::Zero(), dd.c[1][l], dd.c[2][l]};
    const std::array<Mat3, 3> ddl{Mat3::Zero(), dd.l[1][l], dd.l[2][l]};
    out.dtau_c_dq.col(l) = in.dmc_dq[l] * acc + christoffel_times(ddc, qd, v) + dgc.col(l);
    out.dtau_l_dq.col(l) = in.dml_dq[l] * acc + christoffel_times(ddl, qd, v) + dgl.col(l);
  }
  return out;
}

}  // namespace hydroarm::control
