#include "control/arc.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <unsupported/Eigen/AutoDiff>

namespace hydroarm::control {

namespace {

constexpr double kKappa = 0.2785;  // |x| - x tanh(x / e) <= kappa e
// AD directions: q (0-2), qd (3-5), theta (6 .. 6+p-1), t (16).
constexpr int kDirs = 17;
constexpr int kDirQ = 0, kDirQd = 3, kDirTheta = 6, kDirT = 16;
using Deriv = Eigen::Matrix<double, kDirs, 1>;
using AD = Eigen::AutoDiffScalar<Deriv>;

double value_of(double x) { return x; }
double value_of(const AD& x) { return x.value(); }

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
    T h = smooth_abs<T>(phi_m[i], 1e-6) * range_m + (box.hi[kDisturbance + i] - box.lo[kDisturbance + i]) +
          g.delta_t_nm[i];
    if (p > kFriction) {  // cylinder friction, see parameters.hpp
      const T xd = jac[i] * qd[i];
      tau[i] += th[kFriction + i] * jac[i] * xd;
      h += smooth_abs<T>(T(jac[i] * xd), 1e-9) * (box.hi[kFriction + i] - box.lo[kFriction + i]);
      if (p > kCoulomb) {
        // Coulomb compensation with the desired velocity: the sign of a measured velocity
        // flips with every encoder count at standstill and makes the valves chatter.
        const T xv = jac[i] * qd_des[i] / vc;
        tau[i] += th[kCoulomb + i] * jac[i] * T(tanh(xv));
        h += smooth_abs<T>(jac[i], 1e-9) * (box.hi[kCoulomb + i] - box.lo[kCoulomb + i]);
      }
    }
    T tau_s = g.robust ? T(-h * tanh(kKappa * h * z2[i] / g.eps2_nm_rad_s[i])) : T(0.0 * h);
    if (tau_s_out) (*tau_s_out)[i] = value_of(tau_s);
    if (h_out) (*h_out)[i] = value_of(h);
    force[i] = (tau[i] + tau_s) / jac[i];
  }
  return force;
}

}  // namespace

double robust_term_step1(double h, double z2, double eps2) { return -h * std::tanh(kKappa * h * z2 / eps2); }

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

namespace {
// Box and rate limits of beta from theta's (m >= 0 is required by the loader).
struct BetaBounds {
  BetaVec lo, hi, rate;
};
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
    theta_darc_ = cfg.theta0;
    theta_rate_darc_ = ParamVec::Zero(p);
    gamma_darc_ = cfg.estimator.gamma0.asDiagonal();
    if (cfg.estimator.gamma0.size() != p) throw std::invalid_argument("estimator.gamma0: one entry per parameter");
  } else {
    estimator_ = make_estimator(cfg.box, cfg.estimator, cfg.theta0, ts_s);
  }
  beta_ = beta_from_theta(cfg.theta0);
  dbeta_.setZero();
}

void ArcController::set_gains(const ArcGains& g) {
  check_gains(g);
  cfg_.gains = g;  // read afresh by every update: takes effect at the next tick
}

void ArcController::set_estimator(const EstimatorGains& g) {
  if (!estimator_) throw std::invalid_argument("the estimator of a darc controller cannot be changed");
  const ParamVec th = estimator_->theta();
  estimator_ = make_estimator(cfg_.box, g, th, ts_);
  cfg_.estimator = g;
}

ParamVec ArcController::estimates() const { return estimator_ ? estimator_->theta() : theta_darc_; }

Vec3 ArcController::update(const model::Measurement& meas, const Reference& ref) {
  if (check_safety(meas, ref, cfg_.safety)) return Vec3::Zero();
  const ArcGains& g = cfg_.gains;
  const int p = cfg_.box.size();
  const auto& hyd = params_.hydraulics;
  const double beta_e = hyd.bulk_modulus_pa;
  const Vec3& q = meas.q_rad;
  const Vec3& qd = meas.qd_rad_s;

  // Measured load force P_L = A1 P1 - A2 P2 per cylinder.
  Vec3 p_l;
  for (int i = 0; i < 3; ++i)
    p_l[i] = arm_.cylinders[i].area_cap_m2 * meas.p1_pa[i] - arm_.cylinders[i].area_rod_m2 * meas.p2_pa[i];

  // Indirect estimation (Eq. 12-16) from the physical model.
  const ParamVec& theta = estimator_ ? estimator_->theta() : theta_darc_;
  const ParamVec theta_now = theta;
  if (estimator_) estimator_->update(regression_.update(q, qd, p_l));
  const ParamVec theta_rate = estimator_ ? estimator_->theta_rate() : theta_rate_darc_;

  // Step 1 with exact partial derivatives (forward AD in q, qd, theta, t).
  const DesiredForce pd = desired_force_ad(arm_, g, cfg_.box, cfg_.coulomb_velocity_m_s, q, qd, theta_now, ref);
  const Vec3& p_ld = pd.value_n;
  const Eigen::Matrix3d& dp_dq = pd.d_dq;
  const Eigen::Matrix3d& dp_dqd = pd.d_dqd;
  const auto& dp_dth = pd.d_dtheta;
  const Vec3& dp_dt = pd.d_dt;
  sig_.tau_s_nm = pd.tau_s_nm;
  sig_.h_nm = pd.h_nm;

  // DARC: theta_hat from the tracking error, tau = phi_2^T z2 with projection (Eq. 14-16).
  Vec3 z1 = q - ref.q, z2;
  for (int i = 0; i < 3; ++i) z2[i] = qd[i] - (ref.qd[i] - g.k1_1_s[i] * z1[i]);
  if (!estimator_) {
    Vec3 qd_r, qdd_r;
    for (int i = 0; i < 3; ++i) {
      qd_r[i] = ref.qd[i] - g.k1_1_s[i] * z1[i];
      qdd_r[i] = ref.qdd[i] - g.k1_1_s[i] * (qd[i] - ref.qd[i]);
    }
    Vec3 tau_c, phi_m;
    inverse_dynamics_split<double>(arm_, q, qd, qd_r, qdd_r, tau_c, phi_m);
    ParamVec tau = ParamVec::Zero(p);
    tau[kPayload] = -phi_m.dot(z2);
    for (int i = 0; i < 3; ++i) tau[kDisturbance + i] = z2[i];
    const Vec3 jd = cylinder_jacobian<double>(arm_, q);
    if (p > kFriction)
      for (int i = 0; i < 3; ++i) tau[kFriction + i] = -jd[i] * jd[i] * qd[i] * z2[i];
    if (p > kCoulomb)
      for (int i = 0; i < 3; ++i)
        tau[kCoulomb + i] = -jd[i] * std::tanh(jd[i] * ref.qd[i] / cfg_.coulomb_velocity_m_s) * z2[i];
    theta_rate_darc_ = rate_limit(project(cfg_.box, theta_darc_, gamma_darc_, gamma_darc_ * tau), cfg_.box.rate_max);
    theta_darc_ = (theta_darc_ + ts_ * theta_rate_darc_).cwiseMax(cfg_.box.lo).cwiseMin(cfg_.box.hi);
  }

  // Step 2 (Eq. 21-31).
  const Vec3 z3 = p_l - p_ld;
  const DynamicsSplit<double> d = dynamics_split<double>(arm_, q, qd);
  const InertiaPolynomials<double> poly = inertia_polynomials<double>(d.mc, d.ml);
  // dI/dt along the motion: directional derivative of the polynomial coefficients in q.
  using AD1 = Eigen::AutoDiffScalar<Eigen::Matrix<double, 1, 1>>;
  Vec3T<AD1> q1;
  for (int i = 0; i < 3; ++i) q1[i] = AD1(q[i], Eigen::Matrix<double, 1, 1>(qd[i]));
  const InertiaSplit<AD1> in1 = inertia_split<AD1>(arm_, q1);
  const InertiaPolynomials<AD1> poly1 = inertia_polynomials<AD1>(in1.mc, in1.ml);
  const double ic_dot = poly1.ic.derivatives()[0];
  const double is_dot[3] = {poly1.is[0].derivatives()[0], poly1.is[1].derivatives()[0], poly1.is[2].derivatives()[0]};

  // C_t = Mbar C and G_t = Mbar G as polynomials in m (coefficients 0..3).
  const Vec3 ccq = d.cc * qd, clq = d.cl * qd;
  Vec3 ctg[4];
  ctg[0] = poly.mbar_c * (ccq + d.gc);
  ctg[1] = poly.mbar_c * (clq + d.gl) + poly.mbar[0] * (ccq + d.gc);
  ctg[2] = poly.mbar[0] * (clq + d.gl) + poly.mbar[1] * (ccq + d.gc);
  ctg[3] = poly.mbar[1] * (clq + d.gl);
  const Mat3 mbar[3] = {poly.mbar_c, poly.mbar[0], poly.mbar[1]};

  // beta_hat = beta(theta_hat) + delta_beta_hat: the physical-model (or, for DARC, tracking-error)
  // estimate of step 1 plus the direct correction of Eq. (32); IARC has no correction.
  const BetaVec beta_theta = beta_from_theta(theta_now);
  const BetaBounds bb = beta_bounds(cfg_.box);
  beta_ = (beta_theta + dbeta_).cwiseMax(bb.lo).cwiseMin(bb.hi);
  const double i_hat = poly.ic + poly.is[0] * beta_[0] + poly.is[1] * beta_[1] + poly.is[2] * beta_[2];
  const double i_hat_dot = ic_dot + is_dot[0] * beta_[0] + is_dot[1] * beta_[1] + is_dot[2] * beta_[2] +
                           poly.is[0] * beta_rate_[0] + poly.is[1] * beta_rate_[1] + poly.is[2] * beta_rate_[2];
  const Vec3 ctg_hat = ctg[0] + ctg[1] * beta_[0] + ctg[2] * beta_[1] + ctg[3] * beta_[2];
  const Mat3 mbar_hat = mbar[0] + mbar[1] * beta_[0] + mbar[2] * beta_[1];
  const Vec3 jac = cylinder_jacobian<double>(arm_, q);
  const Vec3 tau_pl = jac.cwiseProduct(p_l);
  Vec3 dn_hat = mbar[0] * beta_.segment<3>(3) + mbar[1] * beta_.segment<3>(6) + mbar[2] * beta_.segment<3>(9);
  if (p > kFriction) {  // estimated friction torque, known compensation in d_n (not re-parametrized)
    const Vec3 xd = jac.cwiseProduct(qd);
    Vec3 fr = jac.cwiseProduct(theta_now.segment<3>(kFriction).cwiseProduct(xd));
    if (p > kCoulomb)  // with the desired velocity, as in P_Ld
      fr += jac.cwiseProduct(theta_now.segment<3>(kCoulomb).cwiseProduct(
          (jac.cwiseProduct(ref.qd) / cfg_.coulomb_velocity_m_s).array().tanh().matrix()));
    dn_hat -= mbar_hat * fr;
  }
  const Vec3 iqdd_hat = -ctg_hat + mbar_hat * tau_pl + dn_hat;  // I_hat qdd (Eq. 22)
  const Vec3 w0 = dp_dq * qd + dp_dth * theta_rate + dp_dt;
  const Vec3 ipld_hat = i_hat * w0 + dp_dqd * iqdd_hat;  // Eq. (26), calculable part

  Vec3 q_lda, q_lds, q_ld, u, cv, v1, v2;
  for (int i = 0; i < 3; ++i) {
    const auto& c = arm_.cylinders[i];
    const auto& cyl = params_.actuators[i].cylinder;
    const double x = model::cylinder_x(c, q[i]);
    v1[i] = std::max(cyl.hose_volume_cap_m3 + c.area_cap_m2 * x, hyd.min_volume_m3);
    v2[i] = std::max(cyl.hose_volume_rod_m3 + c.area_rod_m2 * (c.stroke_m - x), hyd.min_volume_m3);
    cv[i] = c.area_cap_m2 * c.area_cap_m2 / v1[i] + c.area_rod_m2 * c.area_rod_m2 / v2[i];
    q_lda[i] = cv[i] * jac[i] * qd[i] +
               (-jac[i] * z2[i] + ipld_hat[i] - 0.5 * i_hat_dot * z3[i] - i_hat * g.k3_1_s[i] * z3[i]) /
                   (i_hat * beta_e);
  }

  // phi_3 (Eq. 29): the beta-linear part of the z3 dynamics, derived column by column.
  Eigen::Matrix<double, 3, kBeta> phi3;
  Vec3 w;
  // w = beta_e (Q_Lda - Cv xd) - w0 without Q_Lda's feedback part -K3 z3: that part gives
  // phi_3 a term -I_si K3 z3 and tau_beta a term -I_si K3 z3^2 of one sign, which sensor noise
  // in z3 turns into a steady drift of beta_hat.
  for (int i = 0; i < 3; ++i) w[i] = beta_e * (q_lda[i] - cv[i] * jac[i] * qd[i]) + g.k3_1_s[i] * z3[i] - w0[i];
  for (int k = 0; k < 3; ++k) {
    Vec3 col = poly.is[k] * w + dp_dqd * ctg[k + 1] + 0.5 * is_dot[k] * z3;
    if (k < 2) col -= dp_dqd * (mbar[k + 1] * tau_pl);
    phi3.col(k) = col;
  }
  for (int k = 0; k < 3; ++k) phi3.block<3, 3>(0, 3 + 3 * k) = -dp_dqd * mbar[k];

  // Step-2 robust term (Eq. 30) with the stated bound h3 (per unit I_c).
  for (int i = 0; i < 3; ++i) {
    const double h3 = g.h3_n_s[i];
    q_lds[i] = g.robust ? -h3 * std::tanh(kKappa * h3 * z3[i] / g.eps3_n2_s[i]) / beta_e : 0.0;
    q_ld[i] = q_lda[i] + q_lds[i];
  }

  // Eq. (31): invert the load-flow map with the measured pressures, then the spool limit.
  for (int i = 0; i < 3; ++i) {
    const auto& c = arm_.cylinders[i];
    const auto& vp = params_.actuators[i].valve;
    const double ps = hyd.supply_pressure_pa, pr = hyd.tank_pressure_pa;
    const double p1 = meas.p1_pa[i], p2 = meas.p2_pa[i];
    const double dmin = g.min_pressure_drop_pa;
    const bool fwd = q_ld[i] >= 0.0;
    const double g3 = std::sqrt(std::max(fwd ? ps - p1 : p1 - pr, dmin));
    const double g4 = std::sqrt(std::max(fwd ? p2 - pr : ps - p2, dmin));
    const double gain = c.area_cap_m2 / v1[i] * vp.flow_gain_cap_m3_s_sqrtpa * g3 +
                        c.area_rod_m2 / v2[i] * vp.flow_gain_rod_m3_s_sqrtpa * g4;
    u[i] = std::clamp(q_ld[i] / gain, -1.0, 1.0);
  }

  // Eq. (32): the direct correction delta_beta' = Proj(Gamma_beta phi_3^T z3) (DIARC, DARC),
  // Gamma_beta = gamma_beta diag(range^2) (normalized), with the total beta_hat kept in its box
  // (Gamma_beta is diagonal, so Eq. 14 reduces to dropping outward components at active faces)
  // and the rate limit of Eq. (15).
  if (cfg_.variant != "iarc" && g.gamma_beta > 0.0) {
    const BetaVec range = bb.hi - bb.lo;
    const BetaVec tau_b = phi3.transpose() * z3;
    BetaVec rate;
    for (int j = 0; j < kBeta; ++j) {
      double r = g.gamma_beta * range[j] * range[j] * tau_b[j];
      const double tol = 1e-9 * (1.0 + range[j]);
      if ((beta_[j] >= bb.hi[j] - tol && r > 0.0) || (beta_[j] <= bb.lo[j] + tol && r < 0.0)) r = 0.0;
      rate[j] = r;
    }
    const double n = rate.cwiseQuotient(bb.rate).norm();
    if (n > 1.0) rate /= n;
    beta_rate_ = rate;
    dbeta_ += ts_ * rate;
    dbeta_ = (beta_theta + dbeta_).cwiseMax(bb.lo).cwiseMin(bb.hi) - beta_theta;
  } else {
    beta_rate_.setZero();
  }

  sig_.z1 = z1;
  sig_.z2 = z2;
  sig_.z3 = z3;
  sig_.p_ld_n = p_ld;
  sig_.q_lda = q_lda;
  sig_.q_lds = q_lds;
  sig_.q_ld = q_ld;
  sig_.dp_dq = dp_dq;
  sig_.dp_dqd = dp_dqd;
  sig_.dp_dt = dp_dt;
  if (!u.allFinite()) {
    diverged_ = true;
    reason_ = "non-finite valve command";
    return Vec3::Zero();
  }
  return u;
}

}  // namespace hydroarm::control
