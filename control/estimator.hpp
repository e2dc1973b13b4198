#pragma once
// Indirect parameter estimation from the physical model (paper Eq. 12-16; design reference
// section 5). No measured acceleration and no numerical differentiation of measured signals.
//
// Regression (Eq. 12 in the form of the design reference): the cylinder torques from measured
// pressures, tau = (dx/dq)^T (A1 P1 - A2 P2), equal M qdd + C qd + G + b qd - T_n. With
// Mdot = C + C^T, M qdd + C qd = d/dt(M qd) - C^T qd; every term passes the same stable filter
// H_f = wf^2 / (s^2 + 2 zeta wf s + wf^2), and s H_f[.] is read from the filter's state:
//   y_f  = H[tau] - s H[Mc qd] + H[Cc^T qd] - H[Gc]                  (known, 3 outputs)
//   phi_f^T theta with columns  m_L: s H[ML qd] - H[CL^T qd] + H[GL]
//                               T_n,i: -H[1] e_i,   b_i: H[J_i^2 qd_i] e_i,   f_i: H[J_i tanh(J_i qd_i / v_c)] e_i
//                               (J = dx/dq; friction per cylinder, see parameters.hpp)
// The filters are discretized exactly for a zero-order-held input (sample period Ts).
//
// Estimators (one interface): prediction error eps = y_f - phi_f^T theta_hat,
//   tau_a = phi_f (I + nu phi_f^T Gamma phi_f)^-1 eps                        (Eq. 13)
//   least squares:  dGamma/dt = alpha Gamma - Gamma phi_f (I + nu phi_f^T Gamma phi_f)^-1 phi_f^T Gamma
//                   in the information form d(Gamma^-1)/dt = -alpha (Gamma^-1 - Gamma_0^-1) + phi S phi^T:
//                   forgetting toward the prior Gamma_0^-1, so Gamma <= Gamma_0 in every direction (a
//                   bounded covariance that keeps learning, which is what the design reference's
//                   "alpha off while lambda_max(Gamma) > rho_M" is for; plain forgetting lets the
//                   unexcited directions, e.g. the friction of a held joint, grow until noise drives
//                   them to their bounds: measured in the swing experiment).
//   gradient:       Gamma constant
//   theta_hat' = sat(Proj(Gamma tau_a))  (Eq. 14-16), then a clamp into Omega as a numerical guard.
// LS integrates the information matrix Gamma^-1 (Euler), which stays symmetric positive definite.

#include <array>
#include <memory>
#include <string>

#include "control/nominal_model.hpp"
#include "control/parameters.hpp"

namespace hydroarm::control {

// Exact ZOH discretization of wf^2 / (s^2 + 2 zeta wf s + wf^2): state [H[u], s H[u]].
class SecondOrderFilter {
 public:
  SecondOrderFilter(double wf_rad_s, double zeta, double ts_s);
  void step(double& y, double& ydot, double u) const {
    const double y1 = a_[0] * y + a_[1] * ydot + b_[0] * u;
    ydot = a_[2] * y + a_[3] * ydot + b_[1] * u;
    y = y1;
  }

 private:
  double a_[4];
  double b_[2];
};

struct RegressionSample {
  Regressor phi_f;  // p x 3
  Vec3 y_f;
};

class PhysicalRegression {
 public:
  PhysicalRegression(const NominalArm& arm, int n_params, double filter_hz, double filter_zeta, double ts_s,
                     double coulomb_velocity_m_s = 1e-3);
  // One measurement: joint angles, rates (sensed) and the cylinder forces A1 P1 - A2 P2 [N].
  const RegressionSample& update(const Vec3& q, const Vec3& qd, const Vec3& cylinder_force_n);
  // The same with the model at (q, qd) and dx/dq already built (ArcController shares P_Ld's).
  const RegressionSample& update(const DynamicsSplit<double>& d, const Vec3& jac, const Vec3& qd,
                                 const Vec3& cylinder_force_n);
  const RegressionSample& sample() const { return out_; }

 private:
  enum Channel { kTau, kMcQd, kMlQd, kCcTQd, kClTQd, kGc, kGl, kVisc, kCoul, kChannels };
  NominalArm arm_;
  int p_;
  double vc_;
  SecondOrderFilter filter_;
  std::array<Vec3, kChannels> y_{}, yd_{};  // filter states per channel
  double one_y_ = 0.0, one_yd_ = 0.0;       // H[1]
  RegressionSample out_;
};

struct EstimatorGains {
  std::string type = "ls";        // "ls" | "gradient"
  ParamVec gamma0;                // initial (LS) or constant (gradient) adaptation rate, diagonal
  double forgetting_1_s = 0.0;    // alpha [1/s]
  double nu = 0.0;                // normalization
};

class ParameterEstimator {
 public:
  virtual ~ParameterEstimator() = default;
  // One sample of the regression; advances theta_hat by Ts.
  virtual void update(const RegressionSample& s);
  const ParamVec& theta() const { return theta_; }
  const ParamVec& theta_rate() const { return rate_; }
  const ParamMat& gamma() const;  // computed on demand for LS
  const Vec3& prediction_error() const { return eps_; }
  const ParameterBox& box() const { return box_; }
  void set_theta(const ParamVec& th);  // clamped into the box

 protected:
  ParameterEstimator(const ParameterBox& box, const EstimatorGains& g, const ParamVec& theta0, double ts_s);
  // Gamma * x (LS: a Cholesky solve of the information matrix, no inverse formed).
  virtual ParamVec gamma_times(const ParamVec& x) const = 0;
  virtual void refresh_gamma() const {}
  // Advances Gamma given phi_f and S = (I + nu phi_f^T Gamma phi_f)^-1.
  virtual void update_gamma(const Regressor& phi, const Eigen::Matrix3d& s) = 0;

  ParameterBox box_;
  EstimatorGains g_;
  double ts_;
  ParamVec theta_, rate_;
  mutable ParamMat gamma_;
  mutable bool gamma_stale_ = false;
  Vec3 eps_ = Vec3::Zero();
};

class LeastSquaresEstimator final : public ParameterEstimator {
 public:
  LeastSquaresEstimator(const ParameterBox& box, const EstimatorGains& g, const ParamVec& theta0, double ts_s);

 private:
  ParamVec gamma_times(const ParamVec& x) const override;
  void refresh_gamma() const override;
  void update_gamma(const Regressor& phi, const Eigen::Matrix3d& s) override;
  ParamMat info_;   // Gamma^-1
  ParamMat info0_;  // Gamma_0^-1
  ParamMat chol_;   // lower Cholesky factor of info_
};

class GradientEstimator final : public ParameterEstimator {
 public:
  GradientEstimator(const ParameterBox& box, const EstimatorGains& g, const ParamVec& theta0, double ts_s);

 private:
  ParamVec gamma_times(const ParamVec& x) const override { return gamma_ * x; }
  void update_gamma(const Regressor&, const Eigen::Matrix3d&) override {}
};

// Eq. (14)-(15) for an adaptation function tau given directly (DARC's tau = phi_2^T z2, Eq. 16):
//   theta_hat' = sat(Proj(Gamma tau)), theta_hat += Ts theta_hat', then a clamp into Omega.
struct AdaptationStep {
  ParamVec theta, rate;
};
AdaptationStep tracking_error_adaptation(const ParameterBox& box, const ParamMat& gamma, const ParamVec& theta,
                                         const ParamVec& tau, double ts_s);

// DARC's estimator: theta_hat adapted from the tracking error of step 1 with a constant Gamma
// (gamma0), not from the physical-model regression. It is driven by update_tracking(tau) with
// tau = phi_2^T z2 (control/arc_steps.hpp: tracking_error_adaptation_function); update() of a
// regression sample throws std::logic_error.
class TrackingErrorEstimator final : public ParameterEstimator {
 public:
  TrackingErrorEstimator(const ParameterBox& box, const EstimatorGains& g, const ParamVec& theta0, double ts_s);
  void update(const RegressionSample& s) override;
  void update_tracking(const ParamVec& tau);

 private:
  ParamVec gamma_times(const ParamVec& x) const override { return gamma_ * x; }
  void update_gamma(const Regressor&, const Eigen::Matrix3d&) override {}
};

// By name: "ls" or "gradient". Throws std::invalid_argument for other names or bad gains.
std::unique_ptr<ParameterEstimator> make_estimator(const ParameterBox& box, const EstimatorGains& g,
                                                   const ParamVec& theta0, double ts_s);

}  // namespace hydroarm::control
