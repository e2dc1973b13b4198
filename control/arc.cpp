#include "control/arc.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <unsupported/Eigen/AutoDiff>

namespace hydroarm::control {

namespace {

// AD directions: q (0-2), qd (3-5), theta (6 .. 6+p-1), t (16).
constexpr int kDirs = 17;
constexpr int kDirQ = 0, kDirQd = 3, kDirTheta = 6, kDirT = 16;
using Deriv = Eigen::Matrix<double, kDirs, 1>;
using AD = Eigen::AutoDiffScalar<Deriv>;

double value_of(double x) { return x; }
double value_of(const AD& x) { return x.value(); }

// Widths of the smooth |x| in the bound h of Eq. (20): far below any |phi_m| [N*m/kg] or
// cylinder moment arm [m] of the workspace, they only keep h differentiable at 0.
constexpr double kSmoothPhiNm = 1e-6, kSmoothFrictionM = 1e-9;

template <class T>
T smooth_abs(const T& x, double delta) {
  using std::sqrt;
  const T s = x * x + delta * delta;  // materialize: AutoDiff expressions do not convert back to T
  return T(sqrt(s));
}

AD seed(double value, int dir) { return AD(value, kDirs, dir); }
AD with_time_rate(double value, double rate) {  // a function of t alone: d/dt = rate
  Deriv d = Deriv::Zero();
  d[kDirT] = rate;
  return AD(value, d);
}

// Eq. (18) with the robust term of Eq. (20): the desired cylinder force P_Ld(q, qd, theta, t) [N].
template <class T, class ThetaVec>
Vec3T<T> desired_force(const NominalArm& a, const ArcGains& g, const ParameterBox& box, int p, double vc,
                       const Vec3T<T>& q,
                       const Vec3T<T>& qd, const ThetaVec& th, const Vec3T<T>& q_des, const Vec3T<T>& qd_des,
                       const Vec3T<T>& qdd_des, Vec3* tau_s_out = nullptr, Vec3* h_out = nullptr) {
  using std::tanh;
  const Vec3T<T> z1 = q - q_des;
  Vec3T<T> qd_r, qdd_r, z2;
  for (int i = 0; i < 3; ++i) {
    qd_r[i] = qd_des[i] - g.k1_1_s[i] * z1[i];
    qdd_r[i] = qdd_des[i] - g.k1_1_s[i] * (qd[i] - qd_des[i]);
  }
  z2 = qd - qd_r;
  Vec3T<T> tau_c, phi_m;  // phi_m = -phi_2's payload column
  inverse_dynamics_split<T>(a, q, qd, qd_r, qdd_r, tau_c, phi_m);
  const T m = th[kPayload];
  Vec3T<T> tau = tau_c + phi_m * m;
  const Vec3T<T> jac = cylinder_jacobian<T>(a, q);
  Vec3T<T> force;
  const double range_m = box.hi[kPayload] - box.lo[kPayload];
  for (int i = 0; i < 3; ++i) {
    tau[i] += -th[kDisturbance + i] - g.k2_nm_s_rad[i] * z2[i];
    T h = smooth_abs<T>(phi_m[i], kSmoothPhiNm) * range_m + (box.hi[kDisturbance + i] - box.lo[kDisturbance + i]) +
          g.delta_t_nm[i];
    if (p > kFriction) {  // cylinder friction, see parameters.hpp
      const T xd = jac[i] * qd[i];
      tau[i] += th[kFriction + i] * jac[i] * xd;
      h += smooth_abs<T>(T(jac[i] * xd), kSmoothFrictionM) * (box.hi[kFriction + i] - box.lo[kFriction + i]);
      if (p > kCoulomb) {
        // Coulomb compensation with the desired velocity: the sign of a measured velocity
        // flips with every encoder count at standstill and makes the valves chatter.
        const T xv = jac[i] * qd_des[i] / vc;
        tau[i] += th[kCoulomb + i] * jac[i] * T(tanh(xv));
        h += smooth_abs<T>(jac[i], kSmoothFrictionM) * (box.hi[kCoulomb + i] - box.lo[kCoulomb + i]);
      }
    }
    T tau_s = g.robust ? robust_term_step1<T>(h, z2[i], g.eps2_nm_rad_s[i]) : T(0.0 * h);  // Eq. (20)
    if (tau_s_out) (*tau_s_out)[i] = value_of(tau_s);
    if (h_out) (*h_out)[i] = value_of(h);
    force[i] = (tau[i] + tau_s) / jac[i];
  }
  return force;
}

}  // namespace

DesiredForce desired_force_ad(const NominalArm& arm, const ArcGains& g, const ParameterBox& box, double vc,
                              const Vec3& q, const Vec3& qd, const ParamVec& theta, const Reference& ref) {
  const int p = box.size();
  Vec3T<AD> q_ad, qd_ad, qdes, qddes, qdddes;
  for (int i = 0; i < 3; ++i) {
    q_ad[i] = seed(q[i], kDirQ + i);
    qd_ad[i] = seed(qd[i], kDirQd + i);
    // The reference is a function of t alone: its t-derivative is the next derivative.
    qdes[i] = with_time_rate(ref.q[i], ref.qd[i]);
    qddes[i] = with_time_rate(ref.qd[i], ref.qdd[i]);
    qdddes[i] = with_time_rate(ref.qdd[i], ref.qddd[i]);
  }
  Eigen::Matrix<AD, Eigen::Dynamic, 1, 0, kMaxParams, 1> th_ad(p);
  for (int j = 0; j < p; ++j) th_ad[j] = seed(theta[j], kDirTheta + j);
  DesiredForce out;
  const Vec3T<AD> pld =
      desired_force<AD>(arm, g, box, p, vc, q_ad, qd_ad, th_ad, qdes, qddes, qdddes, &out.tau_s_nm, &out.h_nm);
  out.d_dtheta.resize(3, p);
  for (int i = 0; i < 3; ++i) {
    out.value_n[i] = pld[i].value();
    const Deriv& dv = pld[i].derivatives();
    out.d_dq.row(i) = dv.segment<3>(kDirQ).transpose();
    out.d_dqd.row(i) = dv.segment<3>(kDirQd).transpose();
    out.d_dtheta.row(i) = dv.segment(kDirTheta, p).transpose();
    out.d_dt[i] = dv[kDirT];
  }
  return out;
}

namespace {

// Eq. (18)'s model part in the summation order of desired_force_ad: Eigen's products of AD
// scalars (not vectorized) reduce three terms as x0 + (x1 + x2), its vectorized double products
// as (x0 + x1) + x2, and the law's P_Ld is compared with desired_force_ad's exactly
// (test_pld_derivatives, test_control_units). The same operations as inverse_dynamics_split and
// christoffel_times of nominal_model.hpp otherwise.
double sum3_unvectorized(double x0, double x1, double x2) { return x0 + (x1 + x2); }

Vec3 times_unvectorized(const Mat3& m, const Vec3& w) {
  Vec3 r;
  for (int i = 0; i < 3; ++i) r[i] = sum3_unvectorized(m(i, 0) * w[0], m(i, 1) * w[1], m(i, 2) * w[2]);
  return r;
}

Vec3 christoffel_times_unvectorized(const std::array<Mat3, 3>& dm_dq, const Vec3& qd, const Vec3& w) {
  const Vec3 v1 = times_unvectorized(dm_dq[1], qd), v2 = times_unvectorized(dm_dq[2], qd);  // dM/dq_1 = 0
  const Vec3 m1w = times_unvectorized(dm_dq[1], w), m2w = times_unvectorized(dm_dq[2], w);
  Vec3 r;
  for (int i = 0; i < 3; ++i) r[i] = 0.5 * (m1w[i] * qd[1] + m2w[i] * qd[2] + v1[i] * w[1] + v2[i] * w[2]);
  r[1] -= 0.5 * sum3_unvectorized(v1[0] * w[0], v1[1] * w[1], v1[2] * w[2]);
  r[2] -= 0.5 * sum3_unvectorized(v2[0] * w[0], v2[1] * w[1], v2[2] * w[2]);
  return r;
}

// The model at q an update builds once: the kinematics, M (with dM/dq) and G split in m_L.
struct ModelAtQ {
  JointKinematics kin;
  InertiaSplit<double> in;
  Vec3 gc, gl;
};

ModelAtQ model_at(const NominalArm& a, const Vec3& q) {
  ModelAtQ m;
  m.kin = joint_kinematics(a, q);
  m.in = inertia_split(a, m.kin.trig);
  gravity_split(a, m.kin.trig, m.gc, m.gl);
  return m;
}

// desired_force_analytic from the model at q, which also hands step 2 the model at (q, qd) it
// builds on the way (dynamics_split's M, C(q, qd), G split in m_L: the same functions, so the
// same values).
DesiredForce desired_force_and_dynamics(const NominalArm& a, const ArcGains& g, const ParameterBox& box, double vc,
                                        const Vec3& q, const Vec3& qd, const ParamVec& th, const Reference& ref,
                                        const ModelAtQ& model, DynamicsSplit<double>* dyn) {
  // Derivatives are carried as rows: d/dq, d/dqd (1x3), d/dtheta (1xp), d/dt (the reference's
  // next derivative). Every value is computed with desired_force's operations in its order.
  using Row3 = Eigen::Matrix<double, 1, 3>;
  using RowP = Eigen::Matrix<double, 1, Eigen::Dynamic, Eigen::RowMajor, 1, kMaxParams>;
  const int p = box.size();
  const Vec3& k1 = g.k1_1_s;
  // Eq. (17): z1 = q - q_d, qd_r = qd_d - k1 z1, qdd_r = qdd_d - k1 (qd - qd_d), z2 = qd - qd_r;
  // their t-rates at fixed q, qd: qd_r_t = qdd_d + k1 qd_d, qdd_r_t = qddd_d + k1 qdd_d, z2_t = -qd_r_t.
  const Vec3 z1 = q - ref.q;
  Vec3 qd_r, qdd_r, qd_r_t, qdd_r_t;
  for (int i = 0; i < 3; ++i) {
    qd_r[i] = ref.qd[i] - k1[i] * z1[i];
    qdd_r[i] = ref.qdd[i] - k1[i] * (qd[i] - ref.qd[i]);
    qd_r_t[i] = ref.qdd[i] + k1[i] * ref.qd[i];
    qdd_r_t[i] = ref.qddd[i] + k1[i] * ref.qdd[i];
  }
  const Vec3 z2 = qd - qd_r;
  // Eq. (18)'s model part Y = M qdd_r + C(q, qd) qd_r + G, split in m_L (inverse_dynamics_split).
  const InertiaSplit<double>& in = model.in;
  // Its value with desired_force_ad's summation order (see times_unvectorized).
  const Vec3 tau_c = times_unvectorized(in.mc, qdd_r) + christoffel_times_unvectorized(in.dmc_dq, qd, qd_r) + model.gc;
  const Vec3 phi_m = times_unvectorized(in.ml, qdd_r) + christoffel_times_unvectorized(in.dml_dq, qd, qd_r) + model.gl;
  // dY/dq = dY/dq|_(qd, v, a) - C(q, qd) k1; dY/dqd = C(q, qd_r) - M k1 (C(q, qd) v = C(q, v) qd:
  // the Christoffel symbols are symmetric); dY/dt = C(q, qd) qd_r_t + M qdd_r_t.
  const InverseDynamicsDq ydq = inverse_dynamics_dq(a, model.kin.trig, in, qd, qd_r, qdd_r);
  const Mat3 cc_qd = christoffel_c(in.dmc_dq, qd), cl_qd = christoffel_c(in.dml_dq, qd);
  const Mat3 cc_v = christoffel_c(in.dmc_dq, qd_r), cl_v = christoffel_c(in.dml_dq, qd_r);
  const auto k1d = k1.asDiagonal();
  const Mat3 tc_q = ydq.dtau_c_dq - cc_qd * k1d, tl_q = ydq.dtau_l_dq - cl_qd * k1d;
  const Mat3 tc_qd = cc_v - in.mc * k1d, tl_qd = cl_v - in.ml * k1d;
  const Vec3 tc_t = cc_qd * qd_r_t + in.mc * qdd_r_t, tl_t = cl_qd * qd_r_t + in.ml * qdd_r_t;

  const double m = th[kPayload];
  const Vec3 tau0 = tau_c + phi_m * m;
  const double range_m = box.hi[kPayload] - box.lo[kPayload];
  DesiredForce out;
  out.d_dtheta.resize(3, p);
  for (int i = 0; i < 3; ++i) {
    const double jac = model.kin.jac[i];
    const double djac = model.kin.djac[i];  // d(dx/dq)/dq [m/rad^2]
    // tau_i and its partials (T*), the bound h_i and its partials (H*).
    double tau = tau0[i];
    Row3 tq = tc_q.row(i) + m * tl_q.row(i), tqd = tc_qd.row(i) + m * tl_qd.row(i);
    double tt = tc_t[i] + m * tl_t[i];
    RowP tth = RowP::Zero(p);
    tth[kPayload] = phi_m[i];
    // -T_n - K2 z2 (dz2/dq = k1, dz2/dqd = 1, dz2/dt = -qd_r_t).
    tau += -th[kDisturbance + i] - g.k2_nm_s_rad[i] * z2[i];
    tth[kDisturbance + i] -= 1.0;
    tq[i] -= g.k2_nm_s_rad[i] * k1[i];
    tqd[i] -= g.k2_nm_s_rad[i];
    tt += g.k2_nm_s_rad[i] * qd_r_t[i];
    // h_i = |phi_m,i| range_m + Delta T_n + delta_T (smooth |x| = sqrt(x^2 + delta^2), as desired_force).
    const double sa_phi = smooth_abs(phi_m[i], kSmoothPhiNm);
    double h = sa_phi * range_m + (box.hi[kDisturbance + i] - box.lo[kDisturbance + i]) + g.delta_t_nm[i];
    const double dh_dphi = phi_m[i] / sa_phi * range_m;
    Row3 hq = dh_dphi * tl_q.row(i), hqd = dh_dphi * tl_qd.row(i);
    double ht = dh_dphi * tl_t[i];
    if (p > kFriction) {  // b_i J xd, xd = J qd_i: d/dq_i = 2 b_i J J' qd_i
      const double xd = jac * qd[i];
      const double b = th[kFriction + i];
      tau += b * jac * xd;
      tth[kFriction + i] += jac * xd;
      tq[i] += b * 2.0 * jac * djac * qd[i];
      tqd[i] += b * jac * jac;
      const double y = jac * xd, sa_y = smooth_abs(y, kSmoothFrictionM);
      const double db_range = box.hi[kFriction + i] - box.lo[kFriction + i];
      h += sa_y * db_range;
      hq[i] += y / sa_y * 2.0 * jac * djac * qd[i] * db_range;
      hqd[i] += y / sa_y * jac * jac * db_range;
      if (p > kCoulomb) {  // f_i J tanh(J qd_d,i / v_c), with the desired velocity (see desired_force)
        const double f = th[kCoulomb + i];
        const double xv = jac * ref.qd[i] / vc;
        const double tv = std::tanh(xv), sech2 = 1.0 - tv * tv;
        tau += f * jac * tv;
        tth[kCoulomb + i] += jac * tv;
        tq[i] += f * (djac * tv + jac * sech2 * djac * ref.qd[i] / vc);
        tt += f * jac * sech2 * jac * ref.qdd[i] / vc;
        const double sa_j = smooth_abs(jac, kSmoothFrictionM);
        const double df_range = box.hi[kCoulomb + i] - box.lo[kCoulomb + i];
        h += sa_j * df_range;
        hq[i] += jac / sa_j * djac * df_range;
      }
    }
    // Eq. (20): tau_s = -h tanh(s), s = kappa h z2 / eps2;
    // d tau_s = -tanh(s) dh - h sech^2(s) kappa / eps2 (z2 dh + h dz2).
    double tau_s = 0.0;
    Row3 sq = Row3::Zero(), sqd = Row3::Zero();  // tau_s does not depend on theta
    double st = 0.0;
    if (g.robust) {
      // tau_s = -h ts is robust_term_step1(h, z2, eps2): the same operations on the same doubles.
      const double ts = std::tanh(kKappa * h * z2[i] / g.eps2_nm_rad_s[i]);
      tau_s = -h * ts;
      const double ks = h * (1.0 - ts * ts) * kKappa / g.eps2_nm_rad_s[i];
      sq = -ts * hq - ks * z2[i] * hq;
      sq[i] -= ks * h * k1[i];
      sqd = -ts * hqd - ks * z2[i] * hqd;
      sqd[i] -= ks * h;
      st = -ts * ht - ks * z2[i] * ht + ks * h * qd_r_t[i];
    }
    out.tau_s_nm[i] = tau_s;
    out.h_nm[i] = h;
    // P_Ld,i = (tau_i + tau_s,i) / J_i: d/dq_i picks up -P_Ld,i J'_i / J_i.
    const double force = (tau + tau_s) / jac;
    out.value_n[i] = force;
    out.d_dq.row(i) = (tq + sq) / jac;
    out.d_dq(i, i) -= force * djac / jac;
    out.d_dqd.row(i) = (tqd + sqd) / jac;
    out.d_dtheta.row(i) = tth / jac;
    out.d_dt[i] = (tt + st) / jac;
  }
  if (dyn) {
    dyn->mc = in.mc;
    dyn->ml = in.ml;
    dyn->cc = cc_qd;
    dyn->cl = cl_qd;
    dyn->gc = model.gc;
    dyn->gl = model.gl;
  }
  return out;
}

}  // namespace

DesiredForce desired_force_analytic(const NominalArm& a, const ArcGains& g, const ParameterBox& box, double vc,
                                    const Vec3& q, const Vec3& qd, const ParamVec& th, const Reference& ref) {
  return desired_force_and_dynamics(a, g, box, vc, q, qd, th, ref, model_at(a, q), nullptr);
}

Vec3 desired_force_value(const NominalArm& arm, const ArcGains& g, const ParameterBox& box, double vc, const Vec3& q,
                         const Vec3& qd, const ParamVec& theta, const Reference& ref) {
  return desired_force<double>(arm, g, box, box.size(), vc, q, qd, theta, ref.q, ref.qd, ref.qdd);
}

void check_gains(const ArcGains& g) {
  for (int i = 0; i < 3; ++i) {
    const auto positive = [&](double v, const char* name) {
      if (!(v > 0.0) || !std::isfinite(v))
        throw std::invalid_argument(std::string("gains.") + name + "[" + std::to_string(i) + "] = " +
                                    std::to_string(v) + " must be positive");
    };
    positive(g.k1_1_s[i], "k1_1_s");
    positive(g.k2_nm_s_rad[i], "k2_nm_s_rad");
    positive(g.k3_1_s[i], "k3_1_s");
    positive(g.eps2_nm_rad_s[i], "eps2_nm_rad_s");
    positive(g.eps3_n2_s[i], "eps3_n2_s");
    positive(g.h3_n_s[i], "h3_n_s");
    if (!(g.delta_t_nm[i] >= 0.0)) throw std::invalid_argument("gains.delta_t_nm must be >= 0");
  }
}

ArcController::ArcController(const model::ArmParams& arm, const ArcConfig& cfg, double ts_s)
    : params_(arm),
      arm_(make_nominal_arm(arm)),
      cfg_(cfg),
      ts_(ts_s),
      regression_(arm_, cfg.box.size(), cfg.filter_hz, cfg.filter_zeta, ts_s, cfg.coulomb_velocity_m_s) {
  const int p = cfg.box.size();
  if (p != 4 && p != 7 && p != 10)
    throw std::invalid_argument("parameters: 4 (m_L, T_n), 7 (+ viscous) or 10 (+ Coulomb friction) are supported");
  if (cfg.box.lo[kPayload] < 0.0) throw std::invalid_argument("bounds: payload lower bound must be >= 0 kg");
  if (cfg.variant != "diarc" && cfg.variant != "iarc" && cfg.variant != "darc")
    throw std::invalid_argument("controller = \"" + cfg.variant + "\" is not an ARC variant (diarc, iarc, darc)");
  check_gains(cfg.gains);
  if (cfg.variant == "darc") {
    if (cfg.estimator.gamma0.size() != p) throw std::invalid_argument("estimator.gamma0: one entry per parameter");
    auto darc = std::make_unique<TrackingErrorEstimator>(cfg.box, cfg.estimator, cfg.theta0, ts_s);
    darc_ = darc.get();
    estimator_ = std::move(darc);
  } else {
    estimator_ = make_estimator(cfg.box, cfg.estimator, cfg.theta0, ts_s);
  }
  beta_ = beta_from_theta(cfg.theta0);
  dbeta_.setZero();
  beta_bounds_ = beta_bounds(cfg.box);
}

void ArcController::set_gains(const ArcGains& g) {
  check_gains(g);
  cfg_.gains = g;  // read afresh by every update: takes effect at the next tick
}

void ArcController::set_estimator(const EstimatorGains& g) {
  if (darc_) throw std::invalid_argument("the estimator of a darc controller cannot be changed");
  const ParamVec th = estimator_->theta();
  estimator_ = make_estimator(cfg_.box, g, th, ts_);
  cfg_.estimator = g;
}

ParamVec ArcController::estimates() const { return estimator_->theta(); }

Vec3 ArcController::update(const model::Measurement& meas, const Reference& ref) {
  if (check_safety(meas, ref, cfg_.safety)) return Vec3::Zero();
  const ArcGains& g = cfg_.gains;
  const int p = cfg_.box.size();
  const auto& hyd = params_.hydraulics;
  const double beta_e = hyd.bulk_modulus_pa;
  const double vc = cfg_.coulomb_velocity_m_s;
  const Vec3& q = meas.q_rad;
  const Vec3& qd = meas.qd_rad_s;

  const Vec3 p_l = measured_load_force(arm_, meas.p1_pa, meas.p2_pa);  // Eq. (21)

  const ParamVec theta_now = estimator_->theta();  // P_Ld uses the estimate before this sample
  // The model at q (kinematics, M with dM/dq, G), built once: P_Ld and its partials, the
  // regression and step 2 all evaluate it at the measured q.
  const ModelAtQ model = model_at(arm_, q);
  const Vec3& jac = model.kin.jac;
  // Step 1 with exact partial derivatives in q, qd, theta, t: Eq. (18)-(20), (23). The closed
  // form also yields the model at (q, qd) that the regression and step 2 need (Eq. 12, 22).
  DynamicsSplit<double> d;
  DesiredForce pd;
  if (cfg_.derivatives == PldDerivatives::analytic) {
    pd = desired_force_and_dynamics(arm_, g, cfg_.box, vc, q, qd, theta_now, ref, model, &d);
  } else {
    pd = desired_force_ad(arm_, g, cfg_.box, vc, q, qd, theta_now, ref);
    d = dynamics_split<double>(model.in, model.gc, model.gl, qd);
  }
  // Indirect estimation (Eq. 12-16) from the physical model; dP_Ld/dtheta multiplies the rate of
  // this sample (DARC: of the previous tick).
  if (!darc_) estimator_->update(regression_.update(d, jac, qd, p_l));
  const ParamVec theta_rate = estimator_->theta_rate();

  const TrackingErrors e = tracking_errors(q, qd, ref, g.k1_1_s);  // Eq. (17)
  // DARC: theta_hat from the tracking error, tau = phi_2^T z2 with projection (Eq. 14-16).
  if (darc_)
    darc_->update_tracking(
        tracking_error_adaptation_function(model.in, model.gc, model.gl, jac, p, vc, g.k1_1_s, qd, ref, e));

  // Step 2 (Eq. 21-32).
  const Vec3 z3 = p_l - pd.value_n;
  const InertiaPolynomials<double> poly = inertia_polynomials<double>(d.mc, d.ml);
  const InertiaRates rates = inertia_polynomial_rates(arm_, model.kin.trig, qd);
  const ModelPolynomials mp = ct_gt_polynomials(d, poly, qd);  // Eq. (22)
  const BetaVec beta_theta = beta_from_theta(theta_now);
  const BetaBounds& bb = beta_bounds_;
  beta_ = beta_hat(beta_theta, dbeta_, bb);
  const InertiaEstimate ie = inertia_estimate(poly, rates, beta_, beta_rate_);  // Eq. (26), (27)
  const InertiaTimesQdd iq = inertia_times_qdd(mp, beta_, {jac, p_l, qd, ref.qd, theta_now, vc});  // Eq. (22)
  const DesiredForceRate dr = desired_force_rate(pd, qd, theta_rate, ie.i_hat, iq.iqdd_hat);      // Eq. (26)
  const JointChamberVolumes vol = joint_chamber_volumes_at(arm_, params_, model.kin.x_m);
  const Vec3 q_lda = adaptive_load_flow(
      {vol.cv, jac, qd, e.z2, z3, dr.ipld_hat, g.k3_1_s, ie.i_hat, ie.i_hat_dot, beta_e});  // Eq. (27)
  const Phi3 phi = phi3({q_lda, vol.cv, jac, qd, z3, dr.w0, g.k3_1_s, iq.tau_pl, pd.d_dqd, beta_e}, poly, rates,
                        mp);                                   // Eq. (29)
  const Vec3 q_lds = robust_load_flow(g, z3, beta_e);          // Eq. (30)
  const Vec3 q_ld = q_lda + q_lds;

  // Eq. (31): invert the load-flow map with the measured pressures, then the spool limit.
  Vec3 u;
  for (int i = 0; i < 3; ++i) {
    const auto& c = arm_.cylinders[i];
    const auto& vp = params_.actuators[i].valve;
    u[i] = valve_inversion({q_ld[i], meas.p1_pa[i], meas.p2_pa[i], hyd.supply_pressure_pa, hyd.tank_pressure_pa,
                            c.area_cap_m2, c.area_rod_m2, vol.v1_m3[i], vol.v2_m3[i], vp.flow_gain_cap_m3_s_sqrtpa,
                            vp.flow_gain_rod_m3_s_sqrtpa, g.min_pressure_drop_pa});
  }

  // Eq. (32): the direct correction of beta_hat (DIARC, DARC; IARC has none).
  if (cfg_.variant != "iarc" && g.gamma_beta > 0.0) {
    const DirectAdaptation da = direct_adaptation({phi, z3, beta_, beta_theta, dbeta_, g.gamma_beta, ts_}, bb);
    beta_rate_ = da.rate;
    dbeta_ = da.delta_beta;
  } else {
    beta_rate_.setZero();
  }

  sig_.z1 = e.z1;
  sig_.z2 = e.z2;
  sig_.z3 = z3;
  sig_.p_ld_n = pd.value_n;
  sig_.tau_s_nm = pd.tau_s_nm;
  sig_.h_nm = pd.h_nm;
  sig_.q_lda = q_lda;
  sig_.q_lds = q_lds;
  sig_.q_ld = q_ld;
  sig_.dp_dq = pd.d_dq;
  sig_.dp_dqd = pd.d_dqd;
  sig_.dp_dt = pd.d_dt;
  sig_.w0 = dr.w0;
  sig_.i_hat = ie.i_hat;
  sig_.iqdd_hat = iq.iqdd_hat;
  sig_.ipld_hat = dr.ipld_hat;
  if (!u.allFinite()) {
    diverged_ = true;
    reason_ = "non-finite valve command";
    return Vec3::Zero();
  }
  return u;
}

}  // namespace hydroarm::control
