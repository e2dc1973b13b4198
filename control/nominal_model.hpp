#pragma once
// The controller's nominal model of the arm (paper Eq. 1-4; design reference section 4).
//
// Rigid-body dynamics  M(q) qdd + C(q, qd) qd + G(q) = (dx/dq)^T F + T   (Eq. 1, corrected)
// split linearly in the unknown payload m_L (Eq. 2):
//   M = Mc + ML m_L,   C = Cc + CL m_L,   G = Gc + GL m_L.
// Closed form for this topology (a swing joint carrying a planar two-link boom/stick): with
// r_b, z_b the radial distance from the swing axis and the height of a body's COM and th_b
// its elevation angle (boom q2, stick q2 + q3),
//   M11 = Izz_turret + sum_b [ m_b r_b^2 + I_ax,b sin^2 th_b + I_tr,b cos^2 th_b ],  M12 = M13 = 0,
//   the boom/stick block is the planar two-link inertia (hinge inertias I_tr),
// point masses (tool m_T, payload m_L) at the tip. C comes from the Christoffel symbols of M,
//   C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k,
// so that Mdot - 2C is skew and Mdot = C + C^T hold for the c- and L-parts separately.
// G = dV/dq with V = g sum m z.
// |M| and adj(M) are polynomials in m_L (Eq. 3-4):
//   |M| = Ic + Is1 m_L + Is2 m_L^2 + Is3 m_L^3,   adj(M) = Mbar_c + Mbar_1 m_L + Mbar_2 m_L^2.
// The cylinder Jacobian dx/dq = diag(dL_i/dq_i) is model::cylinder_dx_dq.
//
// Everything is a free function templated on the scalar so that control laws can be
// differentiated exactly (Eigen AutoDiffScalar). No ODE, no plant state: the model is built
// from model::ArmParams, which holds no payload.

#include <array>
#include <cmath>

#include <Eigen/Core>

#include "model/cylinder_geometry.hpp"
#include "model/params.hpp"

namespace hydroarm::control {

template <class T> using Vec3T = Eigen::Matrix<T, 3, 1>;
template <class T> using Mat3T = Eigen::Matrix<T, 3, 3>;
using Vec3 = Vec3T<double>;
using Mat3 = Mat3T<double>;

// The constants of the nominal model (known to the controller).
struct NominalArm {
  double g_m_s2;
  double r0_m, h0_m;                 // boom joint: radial offset and height
  double izz_turret_kgm2;
  double l1_m, c1_m, m1_kg, i1_ax_kgm2, i1_tr_kgm2;  // boom
  double l2_m, c2_m, m2_kg, i2_ax_kgm2, i2_tr_kgm2;  // stick
  double m_tool_kg;
  std::array<model::CylinderGeometry, model::kJoints> cylinders;
};

NominalArm make_nominal_arm(const model::ArmParams& arm);

// M = Mc + ML m_L and its partial derivatives dM/dq_k (M depends on q2, q3 only).
template <class T>
struct InertiaSplit {
  Mat3T<T> mc, ml;
  std::array<Mat3T<T>, 3> dmc_dq, dml_dq;
};

template <class T>
struct DynamicsSplit {
  Mat3T<T> mc, ml;  // Eq. (2)
  Mat3T<T> cc, cl;
  Vec3T<T> gc, gl;
};

// The sines and cosines of the joint angles the model uses (M and G depend on q2 and q3 only).
// An update evaluates the model, its q-derivatives and the rates of |M| at one q: the functions
// below take them precomputed, so that each is evaluated once per update.
template <class T>
struct JointTrig {
  T c_1, s_1;    // of the boom's elevation q2
  T c_12, s_12;  // of the stick's elevation q2 + q3
  T c3, s3;      // of the stick joint q3
};

template <class T>
JointTrig<T> joint_trig(const Vec3T<T>& q) {
  using std::cos;
  using std::sin;
  const T th1 = q[1];
  const T th2 = q[1] + q[2];
  return {cos(th1), sin(th1), cos(th2), sin(th2), cos(q[2]), sin(q[2])};
}

template <class T>
InertiaSplit<T> inertia_split(const NominalArm& a, const JointTrig<T>& tr) {
  const T &c_1 = tr.c_1, &s_1 = tr.s_1, &c_12 = tr.c_12, &s_12 = tr.s_12, &c3 = tr.c3, &s3 = tr.s3;
  // Radial distances from the swing axis, and their derivatives.
  const T rb = a.r0_m + a.c1_m * c_1;
  const T rs = a.r0_m + a.l1_m * c_1 + a.c2_m * c_12;
  const T rt = a.r0_m + a.l1_m * c_1 + a.l2_m * c_12;
  const T drb2 = -a.c1_m * s_1;                      // d rb / d q2
  const T drs2 = -a.l1_m * s_1 - a.c2_m * s_12, drs3 = -a.c2_m * s_12;
  const T drt2 = -a.l1_m * s_1 - a.l2_m * s_12, drt3 = -a.l2_m * s_12;
  // Swing-axis inertia of a slender link at elevation th: I_ax sin^2 + I_tr cos^2.
  const T izb = a.i1_ax_kgm2 * s_1 * s_1 + a.i1_tr_kgm2 * c_1 * c_1;
  const T izs = a.i2_ax_kgm2 * s_12 * s_12 + a.i2_tr_kgm2 * c_12 * c_12;
  const T dizb = 2.0 * (a.i1_ax_kgm2 - a.i1_tr_kgm2) * s_1 * c_1;
  const T dizs = 2.0 * (a.i2_ax_kgm2 - a.i2_tr_kgm2) * s_12 * c_12;

  const double mt = a.m_tool_kg;
  const double l1 = a.l1_m, l2 = a.l2_m, c1 = a.c1_m, c2 = a.c2_m;
  InertiaSplit<T> s;
  for (auto* m : {&s.mc, &s.ml}) m->setZero();
  for (auto& d : s.dmc_dq) d.setZero();
  for (auto& d : s.dml_dq) d.setZero();

  // Known part: turret, boom, stick, tool.
  s.mc(0, 0) = a.izz_turret_kgm2 + a.m1_kg * rb * rb + izb + a.m2_kg * rs * rs + izs + mt * rt * rt;
  const T m22_stick = a.i2_tr_kgm2 + a.m2_kg * (l1 * l1 + c2 * c2 + 2.0 * l1 * c2 * c3);
  const T m23_stick = a.i2_tr_kgm2 + a.m2_kg * (c2 * c2 + l1 * c2 * c3);
  const T m22_tip = l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * c3;  // per kg at the tip
  const T m23_tip = l2 * l2 + l1 * l2 * c3;
  s.mc(1, 1) = a.i1_tr_kgm2 + a.m1_kg * c1 * c1 + m22_stick + mt * m22_tip;
  s.mc(1, 2) = s.mc(2, 1) = m23_stick + mt * m23_tip;
  s.mc(2, 2) = T(a.i2_tr_kgm2 + a.m2_kg * c2 * c2 + mt * l2 * l2);
  // Payload part (per kg): a point mass at the tip.
  s.ml(0, 0) = rt * rt;
  s.ml(1, 1) = m22_tip;
  s.ml(1, 2) = s.ml(2, 1) = m23_tip;
  s.ml(2, 2) = T(l2 * l2);

  // dM/dq2
  s.dmc_dq[1](0, 0) = 2.0 * a.m1_kg * rb * drb2 + dizb + 2.0 * a.m2_kg * rs * drs2 + dizs + 2.0 * mt * rt * drt2;
  s.dml_dq[1](0, 0) = 2.0 * rt * drt2;
  // dM/dq3
  s.dmc_dq[2](0, 0) = 2.0 * a.m2_kg * rs * drs3 + dizs + 2.0 * mt * rt * drt3;
  s.dml_dq[2](0, 0) = 2.0 * rt * drt3;
  const T dm22_tip = -2.0 * l1 * l2 * s3, dm23_tip = -l1 * l2 * s3;
  s.dmc_dq[2](1, 1) = -2.0 * a.m2_kg * l1 * c2 * s3 + mt * dm22_tip;
  s.dmc_dq[2](1, 2) = s.dmc_dq[2](2, 1) = -a.m2_kg * l1 * c2 * s3 + mt * dm23_tip;
  s.dml_dq[2](1, 1) = dm22_tip;
  s.dml_dq[2](1, 2) = s.dml_dq[2](2, 1) = dm23_tip;
  return s;
}

template <class T>
InertiaSplit<T> inertia_split(const NominalArm& a, const Vec3T<T>& q) {
  return inertia_split(a, joint_trig(q));
}

// Coriolis/centrifugal matrix from the Christoffel symbols of M with derivatives dM/dq_k:
//   C_ij = 1/2 sum_k (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k.
template <class T>
Mat3T<T> christoffel_c(const std::array<Mat3T<T>, 3>& dm_dq, const Vec3T<T>& qd) {
  Mat3T<T> c = Mat3T<T>::Zero();
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k)
        c(i, j) += 0.5 * (dm_dq[k](i, j) + dm_dq[j](i, k) - dm_dq[i](j, k)) * qd[k];
  return c;
}

// Gravity torques G = Gc + GL m_L (dV/dq).
template <class T>
void gravity_split(const NominalArm& a, const JointTrig<T>& tr, Vec3T<T>& gc, Vec3T<T>& gl) {
  const T &c_1 = tr.c_1, &c_12 = tr.c_12;
  const T tip3 = a.g_m_s2 * a.l2_m * c_12;                 // per kg at the tip, d z_tip/dq3 * g
  const T tip2 = a.g_m_s2 * a.l1_m * c_1 + tip3;
  gc[0] = T(0.0);
  gc[1] = a.g_m_s2 * (a.m1_kg * a.c1_m * c_1 + a.m2_kg * (a.l1_m * c_1 + a.c2_m * c_12)) + a.m_tool_kg * tip2;
  gc[2] = a.g_m_s2 * a.m2_kg * a.c2_m * c_12 + a.m_tool_kg * tip3;
  gl << T(0.0), tip2, tip3;
}

template <class T>
void gravity_split(const NominalArm& a, const Vec3T<T>& q, Vec3T<T>& gc, Vec3T<T>& gl) {
  gravity_split(a, joint_trig(q), gc, gl);
}

// C(q, qd) w without forming C (same Christoffel symbols as christoffel_c):
//   (C w)_i = 1/2 (Mdot w)_i + 1/2 sum_j ((dM/dq_j) qd)_i w_j - 1/2 ((dM/dq_i) qd) . w
// M does not depend on q1 (the swing): dM/dq_1 = 0 drops the j = 1 and i = 1 terms.
template <class T>
Vec3T<T> christoffel_times(const std::array<Mat3T<T>, 3>& dm_dq, const Vec3T<T>& qd, const Vec3T<T>& w) {
  const Vec3T<T> v1 = dm_dq[1] * qd, v2 = dm_dq[2] * qd;  // dM/dq_1 = 0
  Vec3T<T> r = 0.5 * (dm_dq[1] * w * qd[1] + dm_dq[2] * w * qd[2] + v1 * w[1] + v2 * w[2]);
  r[1] -= 0.5 * v1.dot(w);
  r[2] -= 0.5 * v2.dot(w);
  return r;
}

// Slotine-Li form of the inverse dynamics, split in m_L (Eq. 2, 18):
//   tau_c = Mc a + Cc(q, qd) v + Gc,   tau_l = ML a + CL(q, qd) v + GL   (tau = tau_c + m_L tau_l),
// from M and G at q already built (an update builds them once and shares them).
template <class T>
void inverse_dynamics_split(const InertiaSplit<T>& in, const Vec3T<T>& gc, const Vec3T<T>& gl, const Vec3T<T>& qd,
                            const Vec3T<T>& v, const Vec3T<T>& acc, Vec3T<T>& tau_c, Vec3T<T>& tau_l) {
  tau_c = in.mc * acc + christoffel_times(in.dmc_dq, qd, v) + gc;
  tau_l = in.ml * acc + christoffel_times(in.dml_dq, qd, v) + gl;
}

template <class T>
void inverse_dynamics_split(const NominalArm& a, const Vec3T<T>& q, const Vec3T<T>& qd, const Vec3T<T>& v,
                            const Vec3T<T>& acc, Vec3T<T>& tau_c, Vec3T<T>& tau_l) {
  const JointTrig<T> tr = joint_trig(q);
  Vec3T<T> gc, gl;
  gravity_split(a, tr, gc, gl);
  inverse_dynamics_split(inertia_split(a, tr), gc, gl, qd, v, acc, tau_c, tau_l);
}

// M, C(q, qd), G split in m_L from M and G at q already built.
template <class T>
DynamicsSplit<T> dynamics_split(const InertiaSplit<T>& in, const Vec3T<T>& gc, const Vec3T<T>& gl,
                                const Vec3T<T>& qd) {
  DynamicsSplit<T> d;
  d.mc = in.mc;
  d.ml = in.ml;
  d.cc = christoffel_c(in.dmc_dq, qd);
  d.cl = christoffel_c(in.dml_dq, qd);
  d.gc = gc;
  d.gl = gl;
  return d;
}

template <class T>
DynamicsSplit<T> dynamics_split(const NominalArm& a, const Vec3T<T>& q, const Vec3T<T>& qd) {
  const JointTrig<T> tr = joint_trig(q);
  Vec3T<T> gc, gl;
  gravity_split(a, tr, gc, gl);
  return dynamics_split(inertia_split(a, tr), gc, gl, qd);
}

// The q-partials of the Slotine-Li inverse dynamics at fixed qd, v, a (analytic, for the
// derivatives of P_Ld in control/arc.cpp; control/arc.hpp's desired_force_ad is the AD check):
//   d(M a + C(q, qd) v + G)/dq_l = (dM/dq_l) a + C_l(q, qd) v + dG/dq_l,
// C_l the Christoffel form (christoffel_times) of the second derivatives d2M/dq_k dq_l.
// Column l of each 3x3 matrix is the partial in q_l (column 0 is zero: M and G do not depend on
// the swing angle q1).
struct InverseDynamicsDq {
  Mat3 dtau_c_dq, dtau_l_dq;
};
InverseDynamicsDq inverse_dynamics_dq(const NominalArm& a, const JointTrig<double>& tr, const InertiaSplit<double>& in,
                                      const Vec3& qd, const Vec3& v, const Vec3& acc);

// Cylinder Jacobian dx/dq (diagonal, one cylinder per joint) [m/rad].
template <class T>
Vec3T<T> cylinder_jacobian(const NominalArm& a, const Vec3T<T>& q) {
  Vec3T<T> j;
  for (int i = 0; i < 3; ++i) j[i] = model::cylinder_dx_dq(a.cylinders[i], q[i]);
  return j;
}

// What an update needs of q, evaluated once: the joint trigonometry of M and G, and per cylinder
// x, dx/dq and d2x/dq2 (model::cylinder_kinematics: the values of cylinder_x, cylinder_jacobian,
// model::cylinder_d2x_dq2).
struct JointKinematics {
  JointTrig<double> trig;
  Vec3 x_m;      // cylinder displacements [m]
  Vec3 jac;      // dx/dq [m/rad]
  Vec3 djac;     // d2x/dq2 [m/rad^2]
};
JointKinematics joint_kinematics(const NominalArm& a, const Vec3& q);

// Eq. (3)-(4): |M| and adj(M) as polynomials in m_L for M = Mc + ML m_L (3x3).
template <class T>
struct InertiaPolynomials {
  T ic;                         // |Mc|
  std::array<T, 3> is;          // Is1..Is3
  Mat3T<T> mbar_c;              // adj(Mc)
  std::array<Mat3T<T>, 2> mbar; // Mbar_1, Mbar_2
  T det(const T& m) const { return ic + m * (is[0] + m * (is[1] + m * is[2])); }
  Mat3T<T> adj(const T& m) const { return mbar_c + m * (mbar[0] + m * mbar[1]); }
};

template <class T>
Mat3T<T> adjugate3(const Mat3T<T>& a) {
  Mat3T<T> r;
  r(0, 0) = a(1, 1) * a(2, 2) - a(1, 2) * a(2, 1);
  r(0, 1) = a(0, 2) * a(2, 1) - a(0, 1) * a(2, 2);
  r(0, 2) = a(0, 1) * a(1, 2) - a(0, 2) * a(1, 1);
  r(1, 0) = a(1, 2) * a(2, 0) - a(1, 0) * a(2, 2);
  r(1, 1) = a(0, 0) * a(2, 2) - a(0, 2) * a(2, 0);
  r(1, 2) = a(0, 2) * a(1, 0) - a(0, 0) * a(1, 2);
  r(2, 0) = a(1, 0) * a(2, 1) - a(1, 1) * a(2, 0);
  r(2, 1) = a(0, 1) * a(2, 0) - a(0, 0) * a(2, 1);
  r(2, 2) = a(0, 0) * a(1, 1) - a(0, 1) * a(1, 0);
  return r;
}

template <class T>
T det3(const Mat3T<T>& a) {
  return a(0, 0) * (a(1, 1) * a(2, 2) - a(1, 2) * a(2, 1)) - a(0, 1) * (a(1, 0) * a(2, 2) - a(1, 2) * a(2, 0)) +
         a(0, 2) * (a(1, 0) * a(2, 1) - a(1, 1) * a(2, 0));
}

// Every entry of adj(A + mB) is a 2x2 minor, quadratic in m:
//   adj(A + mB) = adj(A) + m [adj(A + B) - adj(A - B)] / 2 + m^2 adj(B)
// and det(A + mB) = |A| + m tr(adj(A) B) + m^2 tr(A adj(B)) + m^3 |B|  (exact for 3x3).
template <class T>
InertiaPolynomials<T> inertia_polynomials(const Mat3T<T>& mc, const Mat3T<T>& ml) {
  InertiaPolynomials<T> p;
  p.mbar_c = adjugate3(mc);
  p.mbar[1] = adjugate3(ml);
  p.mbar[0] = 0.5 * (adjugate3<T>(mc + ml) - adjugate3<T>(mc - ml));
  p.ic = det3(mc);
  p.is[0] = (p.mbar_c * ml).trace();
  p.is[1] = (mc * p.mbar[1]).trace();
  p.is[2] = det3(ml);
  return p;
}

}  // namespace hydroarm::control
