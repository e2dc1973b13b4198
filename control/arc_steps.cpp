#include "control/arc_steps.hpp"

#include <algorithm>
#include <cmath>

#include <unsupported/Eigen/AutoDiff>

#include "control/arc.hpp"
#include "model/hydraulics.hpp"

namespace hydroarm::control {

TrackingErrors tracking_errors(const Vec3& q, const Vec3& qd, const Reference& ref, const Vec3& k1) {
  TrackingErrors e;
  e.z1 = q - ref.q;
  for (int i = 0; i < 3; ++i) e.z2[i] = qd[i] - (ref.qd[i] - k1[i] * e.z1[i]);
  return e;
}

ParamVec tracking_error_adaptation_function(const NominalArm& arm, int p, double vc, const Vec3& k1, const Vec3& q,
                                            const Vec3& qd, const Reference& ref, const TrackingErrors& e) {
  const JointTrig<double> tr = joint_trig(q);
  Vec3 gc, gl;
  gravity_split(arm, tr, gc, gl);
  return tracking_error_adaptation_function(inertia_split(arm, tr), gc, gl, cylinder_jacobian<double>(arm, q), p, vc,
                                            k1, qd, ref, e);
}

ParamVec tracking_error_adaptation_function(const InertiaSplit<double>& in, const Vec3& gc, const Vec3& gl,
                                            const Vec3& jd, int p, double vc, const Vec3& k1, const Vec3& qd,
                                            const Reference& ref, const TrackingErrors& e) {
  const Vec3& z1 = e.z1;
  const Vec3& z2 = e.z2;
  Vec3 qd_r, qdd_r;
  for (int i = 0; i < 3; ++i) {
    qd_r[i] = ref.qd[i] - k1[i] * z1[i];
    qdd_r[i] = ref.qdd[i] - k1[i] * (qd[i] - ref.qd[i]);
  }
  Vec3 tau_c, phi_m;
  inverse_dynamics_split<double>(in, gc, gl, qd, qd_r, qdd_r, tau_c, phi_m);
  ParamVec tau = ParamVec::Zero(p);
  tau[kPayload] = -phi_m.dot(z2);
  for (int i = 0; i < 3; ++i) tau[kDisturbance + i] = z2[i];
  if (p > kFriction)
    for (int i = 0; i < 3; ++i) tau[kFriction + i] = -jd[i] * jd[i] * qd[i] * z2[i];
  if (p > kCoulomb)
    for (int i = 0; i < 3; ++i) tau[kCoulomb + i] = -jd[i] * std::tanh(jd[i] * ref.qd[i] / vc) * z2[i];
  return tau;
}

Vec3 measured_load_force(const NominalArm& arm, const Vec3& p1_pa, const Vec3& p2_pa) {
  Vec3 p_l;
  for (int i = 0; i < 3; ++i) p_l[i] = arm.cylinders[i].area_cap_m2 * p1_pa[i] - arm.cylinders[i].area_rod_m2 * p2_pa[i];
  return p_l;
}

InertiaRates inertia_polynomial_rates(const NominalArm& arm, const Vec3& q, const Vec3& qd) {
  return inertia_polynomial_rates(arm, joint_trig(q), qd);
}

InertiaRates inertia_polynomial_rates(const NominalArm& arm, const JointTrig<double>& tr, const Vec3& qd) {
  // Forward AD in q along qd, seeded at the trigonometry: AD's cos(x) carries -sin(x) x', sin(x)
  // cos(x) x', with x' = qd2 for q2, qd2 + qd3 for q2 + q3 and qd3 for q3.
  using AD1 = Eigen::AutoDiffScalar<Eigen::Matrix<double, 1, 1>>;
  using D1 = Eigen::Matrix<double, 1, 1>;
  const double th1_rate = qd[1], th2_rate = qd[1] + qd[2], q3_rate = qd[2];
  const JointTrig<AD1> tr1{AD1(tr.c_1, D1(th1_rate * -tr.s_1)),   AD1(tr.s_1, D1(th1_rate * tr.c_1)),
                           AD1(tr.c_12, D1(th2_rate * -tr.s_12)), AD1(tr.s_12, D1(th2_rate * tr.c_12)),
                           AD1(tr.c3, D1(q3_rate * -tr.s3)),      AD1(tr.s3, D1(q3_rate * tr.c3))};
  const InertiaSplit<AD1> in1 = inertia_split<AD1>(arm, tr1);
  const InertiaPolynomials<AD1> poly1 = inertia_polynomials<AD1>(in1.mc, in1.ml);
  InertiaRates r;
  r.ic_dot = poly1.ic.derivatives()[0];
  r.is_dot = {poly1.is[0].derivatives()[0], poly1.is[1].derivatives()[0], poly1.is[2].derivatives()[0]};
  return r;
}

ModelPolynomials ct_gt_polynomials(const DynamicsSplit<double>& d, const InertiaPolynomials<double>& poly,
                                   const Vec3& qd) {
  ModelPolynomials mp;
  const Vec3 ccq = d.cc * qd, clq = d.cl * qd;
  mp.ctg[0] = poly.mbar_c * (ccq + d.gc);
  mp.ctg[1] = poly.mbar_c * (clq + d.gl) + poly.mbar[0] * (ccq + d.gc);
  mp.ctg[2] = poly.mbar[0] * (clq + d.gl) + poly.mbar[1] * (ccq + d.gc);
  mp.ctg[3] = poly.mbar[1] * (clq + d.gl);
  mp.mbar = {poly.mbar_c, poly.mbar[0], poly.mbar[1]};
  return mp;
}

BetaVec beta_from_theta(const ParamVec& th) {
  BetaVec b;
  const double m = th[kPayload];
  b[0] = m;
  b[1] = m * m;
  b[2] = m * m * m;
  for (int i = 0; i < 3; ++i) {
    const double t = th[kDisturbance + i];
    b[3 + i] = t;
    b[6 + i] = m * t;
    b[9 + i] = m * m * t;
  }
  return b;
}

BetaBounds beta_bounds(const ParameterBox& tb) {
  BetaBounds b;
  const double ml = tb.lo[kPayload], mh = tb.hi[kPayload], rm = tb.rate_max[kPayload];
  b.lo.head<3>() << ml, ml * ml, ml * ml * ml;
  b.hi.head<3>() << mh, mh * mh, mh * mh * mh;
  b.rate.head<3>() << rm, 2 * mh * rm, 3 * mh * mh * rm;
  for (int i = 0; i < 3; ++i) {
    const double tl = tb.lo[kDisturbance + i], th = tb.hi[kDisturbance + i], rt = tb.rate_max[kDisturbance + i];
    const double p1[4] = {ml * tl, ml * th, mh * tl, mh * th};
    const double p2[4] = {ml * ml * tl, ml * ml * th, mh * mh * tl, mh * mh * th};
    b.lo[3 + i] = tl;
    b.hi[3 + i] = th;
    b.lo[6 + i] = *std::min_element(p1, p1 + 4);
    b.hi[6 + i] = *std::max_element(p1, p1 + 4);
    b.lo[9 + i] = *std::min_element(p2, p2 + 4);
    b.hi[9 + i] = *std::max_element(p2, p2 + 4);
    const double tmax = std::max(std::abs(tl), std::abs(th));
    b.rate[3 + i] = rt;
    b.rate[6 + i] = mh * rt + tmax * rm;
    b.rate[9 + i] = mh * mh * rt + 2 * mh * tmax * rm;
  }
  return b;
}

BetaVec beta_hat(const BetaVec& beta_theta, const BetaVec& delta_beta, const BetaBounds& bb) {
  return (beta_theta + delta_beta).cwiseMax(bb.lo).cwiseMin(bb.hi);
}

InertiaEstimate inertia_estimate(const InertiaPolynomials<double>& poly, const InertiaRates& r, const BetaVec& beta,
                                 const BetaVec& beta_rate) {
  InertiaEstimate e;
  e.i_hat = poly.ic + poly.is[0] * beta[0] + poly.is[1] * beta[1] + poly.is[2] * beta[2];
  e.i_hat_dot = r.ic_dot + r.is_dot[0] * beta[0] + r.is_dot[1] * beta[1] + r.is_dot[2] * beta[2] +
                poly.is[0] * beta_rate[0] + poly.is[1] * beta_rate[1] + poly.is[2] * beta_rate[2];
  return e;
}

InertiaTimesQdd inertia_times_qdd(const ModelPolynomials& mp, const BetaVec& beta, const InertiaTimesQddInput& in) {
  const auto& ctg = mp.ctg;
  const auto& mbar = mp.mbar;
  const Vec3& jac = in.jac;
  const int p = static_cast<int>(in.theta.size());
  InertiaTimesQdd out;
  const Vec3 ctg_hat = ctg[0] + ctg[1] * beta[0] + ctg[2] * beta[1] + ctg[3] * beta[2];
  const Mat3 mbar_hat = mbar[0] + mbar[1] * beta[0] + mbar[2] * beta[1];
  out.tau_pl = jac.cwiseProduct(in.p_l);
  Vec3 dn_hat = mbar[0] * beta.segment<3>(3) + mbar[1] * beta.segment<3>(6) + mbar[2] * beta.segment<3>(9);
  if (p > kFriction) {  // estimated friction torque, known compensation in d_n (not re-parametrized)
    const Vec3 xd = jac.cwiseProduct(in.qd);
    Vec3 fr = jac.cwiseProduct(in.theta.segment<3>(kFriction).cwiseProduct(xd));
    if (p > kCoulomb)  // with the desired velocity, as in P_Ld
      fr += jac.cwiseProduct(in.theta.segment<3>(kCoulomb).cwiseProduct(
          (jac.cwiseProduct(in.qd_des) / in.coulomb_v_m_s).array().tanh().matrix()));
    dn_hat -= mbar_hat * fr;
  }
  out.iqdd_hat = -ctg_hat + mbar_hat * out.tau_pl + dn_hat;
  return out;
}

DesiredForceRate desired_force_rate(const DesiredForce& pd, const Vec3& qd, const ParamVec& theta_rate, double i_hat,
                                    const Vec3& iqdd_hat) {
  DesiredForceRate r;
  r.w0 = pd.d_dq * qd + pd.d_dtheta * theta_rate + pd.d_dt;
  r.ipld_hat = i_hat * r.w0 + pd.d_dqd * iqdd_hat;
  return r;
}

JointChamberVolumes joint_chamber_volumes(const NominalArm& arm, const model::ArmParams& params, const Vec3& q) {
  Vec3 x;
  for (int i = 0; i < 3; ++i) x[i] = model::cylinder_x(arm.cylinders[i], q[i]);
  return joint_chamber_volumes_at(arm, params, x);
}

JointChamberVolumes joint_chamber_volumes_at(const NominalArm& arm, const model::ArmParams& params, const Vec3& x) {
  const auto& hyd = params.hydraulics;
  JointChamberVolumes v;
  for (int i = 0; i < 3; ++i) {
    const auto& c = arm.cylinders[i];
    const auto& cyl = params.actuators[i].cylinder;
    // The plant's own volume function (model/hydraulics.hpp).
    const model::ChamberVolumes vol = model::chamber_volumes(c.area_cap_m2, c.area_rod_m2, c.stroke_m,
                                                             cyl.hose_volume_cap_m3, cyl.hose_volume_rod_m3, hyd.min_volume_m3, x[i]);
    v.v1_m3[i] = vol.v1_m3;
    v.v2_m3[i] = vol.v2_m3;
    v.cv[i] = c.area_cap_m2 * c.area_cap_m2 / v.v1_m3[i] + c.area_rod_m2 * c.area_rod_m2 / v.v2_m3[i];
  }
  return v;
}

Vec3 adaptive_load_flow(const AdaptiveFlowInput& in) {
  Vec3 q_lda;
  for (int i = 0; i < 3; ++i)
    q_lda[i] = in.cv[i] * in.jac[i] * in.qd[i] +
               (-in.jac[i] * in.z2[i] + in.ipld_hat[i] - 0.5 * in.i_hat_dot * in.z3[i] -
                in.i_hat * in.k3_1_s[i] * in.z3[i]) /
                   (in.i_hat * in.beta_e);
  return q_lda;
}

Phi3 phi3(const Phi3Input& in, const InertiaPolynomials<double>& poly, const InertiaRates& rates,
          const ModelPolynomials& mp) {
  const auto& ctg = mp.ctg;
  const auto& mbar = mp.mbar;
  const Eigen::Matrix3d& dp_dqd = in.dp_dqd;
  Phi3 phi;
  Vec3 w;
  for (int i = 0; i < 3; ++i)
    w[i] = in.beta_e * (in.q_lda[i] - in.cv[i] * in.jac[i] * in.qd[i]) + in.k3_1_s[i] * in.z3[i] - in.w0[i];
  for (int k = 0; k < 3; ++k) {
    Vec3 col = poly.is[k] * w + dp_dqd * ctg[k + 1] + 0.5 * rates.is_dot[k] * in.z3;
    if (k < 2) col -= dp_dqd * (mbar[k + 1] * in.tau_pl);
    phi.col(k) = col;
  }
  for (int k = 0; k < 3; ++k) phi.block<3, 3>(0, 3 + 3 * k) = -dp_dqd * mbar[k];
  return phi;
}

double robust_term_step2(double h3, double z3, double eps3, double beta_e) {
  return -h3 * std::tanh(kKappa * h3 * z3 / eps3) / beta_e;
}

Vec3 robust_load_flow(const ArcGains& g, const Vec3& z3, double beta_e) {
  Vec3 q_lds;
  for (int i = 0; i < 3; ++i) {
    const double h3 = g.h3_n_s[i];
    q_lds[i] = g.robust ? robust_term_step2(h3, z3[i], g.eps3_n2_s[i], beta_e) : 0.0;
  }
  return q_lds;
}

double valve_inversion(const ValveInversionInput& in) {
  // The plant's flow map (model/hydraulics.hpp) with the root sqrt(max(dp, dp_min)) in place of
  // the plant's regularized one: the edges a flow of this sign opens, at the measured pressures.
  const double dmin = in.min_pressure_drop_pa;
  const model::MeteringDrops dp = model::metering_drops(in.supply_pa, in.tank_pa, in.p1_pa, in.p2_pa, in.q_ld >= 0.0);
  const double g3 = std::sqrt(std::max(dp.dp1_pa, dmin));
  const double g4 = std::sqrt(std::max(dp.dp2_pa, dmin));
  const double gain = in.a1_m2 / in.v1_m3 * in.kq1 * g3 + in.a2_m2 / in.v2_m3 * in.kq2 * g4;
  return std::clamp(in.q_ld / gain, -1.0, 1.0);
}

DirectAdaptation direct_adaptation(const DirectAdaptationInput& in, const BetaBounds& bb) {
  const BetaVec range = bb.hi - bb.lo;
  const BetaVec tau_b = in.phi3.transpose() * in.z3;
  BetaVec rate;
  for (int j = 0; j < kBeta; ++j) {
    double r = in.gamma_beta * range[j] * range[j] * tau_b[j];
    const double tol = 1e-9 * (1.0 + range[j]);
    if ((in.beta[j] >= bb.hi[j] - tol && r > 0.0) || (in.beta[j] <= bb.lo[j] + tol && r < 0.0)) r = 0.0;
    rate[j] = r;
  }
  const double n = rate.cwiseQuotient(bb.rate).norm();
  if (n > 1.0) rate /= n;
  DirectAdaptation out;
  out.rate = rate;
  BetaVec db = in.delta_beta;
  db += in.ts_s * rate;
  out.delta_beta = (in.beta_theta + db).cwiseMax(bb.lo).cwiseMin(bb.hi) - in.beta_theta;
  return out;
}

}  // namespace hydroarm::control
