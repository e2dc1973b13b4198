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

  // Indirect estimation (Eq. 12-16) from the physical model; P_Ld uses the estimate before this
  // sample, dP_Ld/dtheta multiplies the rate of this sample (DARC: of the previous tick).
  const ParamVec theta_now = estimator_->theta();
  if (!darc_) estimator_->update(regression_.update(q, qd, p_l));
  const ParamVec theta_rate = estimator_->theta_rate();

  // Step 1 with exact partial derivatives (forward AD in q, qd, theta, t): Eq. (18)-(20), (23).
  const DesiredForce pd = desired_force_ad(arm_, g, cfg_.box, vc, q, qd, theta_now, ref);
  const TrackingErrors e = tracking_errors(q, qd, ref, g.k1_1_s);  // Eq. (17)
  // DARC: theta_hat from the tracking error, tau = phi_2^T z2 with projection (Eq. 14-16).
  if (darc_) darc_->update_tracking(tracking_error_adaptation_function(arm_, p, vc, g.k1_1_s, q, qd, ref, e));

  // Step 2 (Eq. 21-32).
  const Vec3 z3 = p_l - pd.value_n;
  const DynamicsSplit<double> d = dynamics_split<double>(arm_, q, qd);
  const InertiaPolynomials<double> poly = inertia_polynomials<double>(d.mc, d.ml);
  const InertiaRates rates = inertia_polynomial_rates(arm_, q, qd);
  const ModelPolynomials mp = ct_gt_polynomials(d, poly, qd);  // Eq. (22)
  const BetaVec beta_theta = beta_from_theta(theta_now);
  const BetaBounds bb = beta_bounds(cfg_.box);
  beta_ = beta_hat(beta_theta, dbeta_, bb);
  const InertiaEstimate ie = inertia_estimate(poly, rates, beta_, beta_rate_);  // Eq. (26), (27)
  const Vec3 jac = cylinder_jacobian<double>(arm_, q);
  const InertiaTimesQdd iq = inertia_times_qdd(mp, beta_, {jac, p_l, qd, ref.qd, theta_now, vc});  // Eq. (22)
  const DesiredForceRate dr = desired_force_rate(pd, qd, theta_rate, ie.i_hat, iq.iqdd_hat);      // Eq. (26)
  const JointChamberVolumes vol = joint_chamber_volumes(arm_, params_, q);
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
