#include "control/estimator.hpp"

#include <cmath>
#include <numbers>
#include <stdexcept>

#include <Eigen/Cholesky>
#include <unsupported/Eigen/MatrixFunctions>

namespace hydroarm::control {

SecondOrderFilter::SecondOrderFilter(double wf, double zeta, double ts) {
  // x' = A x + B u, A = [0 1; -wf^2 -2 zeta wf], B = [0; wf^2]; Phi = e^{A Ts},
  // Gamma = A^-1 (Phi - I) B (A is invertible for wf > 0).
  Eigen::Matrix2d a;
  a << 0.0, 1.0, -wf * wf, -2.0 * zeta * wf;
  const Eigen::Matrix2d phi = (a * ts).exp();
  const Eigen::Vector2d gam = a.inverse() * (phi - Eigen::Matrix2d::Identity()) * Eigen::Vector2d(0.0, wf * wf);
  a_[0] = phi(0, 0);
  a_[1] = phi(0, 1);
  a_[2] = phi(1, 0);
  a_[3] = phi(1, 1);
  b_[0] = gam[0];
  b_[1] = gam[1];
}

PhysicalRegression::PhysicalRegression(const NominalArm& arm, int n_params, double filter_hz, double filter_zeta,
                                       double ts_s, double coulomb_velocity_m_s)
    : arm_(arm),
      p_(n_params),
      vc_(coulomb_velocity_m_s),
      filter_(2.0 * std::numbers::pi * filter_hz, filter_zeta, ts_s) {
  for (auto& v : y_) v.setZero();
  for (auto& v : yd_) v.setZero();
  out_.phi_f = Regressor::Zero(p_, 3);
  out_.y_f.setZero();
}

const RegressionSample& PhysicalRegression::update(const Vec3& q, const Vec3& qd, const Vec3& force) {
  const InertiaSplit<double> in = inertia_split<double>(arm_, q);
  const Mat3 cc = christoffel_c(in.dmc_dq, qd), cl = christoffel_c(in.dml_dq, qd);
  Vec3 gc, gl;
  gravity_split<double>(arm_, q, gc, gl);
  const Vec3 jac = cylinder_jacobian<double>(arm_, q);
  const Vec3 tau = jac.cwiseProduct(force);
  const Vec3 xd = jac.cwiseProduct(qd);
  const Vec3 visc = jac.cwiseProduct(xd);                                      // J^2 qd
  const Vec3 coul = jac.cwiseProduct((xd / vc_).array().tanh().matrix());      // J tanh(xd / v_c)
  const std::array<Vec3, kChannels> u = {tau, in.mc * qd, in.ml * qd, cc.transpose() * qd, cl.transpose() * qd,
                                         gc, gl, visc, coul};
  for (int c = 0; c < kChannels; ++c)
    for (int i = 0; i < 3; ++i) filter_.step(y_[c][i], yd_[c][i], u[c][i]);
  filter_.step(one_y_, one_yd_, 1.0);

  out_.y_f = y_[kTau] - yd_[kMcQd] + y_[kCcTQd] - y_[kGc];
  out_.phi_f.setZero();
  out_.phi_f.row(kPayload) = (yd_[kMlQd] - y_[kClTQd] + y_[kGl]).transpose();
  for (int i = 0; i < 3; ++i) out_.phi_f(kDisturbance + i, i) = -one_y_;
  if (p_ > kFriction)
    for (int i = 0; i < 3; ++i) out_.phi_f(kFriction + i, i) = y_[kVisc][i];
  if (p_ > kCoulomb)
    for (int i = 0; i < 3; ++i) out_.phi_f(kCoulomb + i, i) = y_[kCoul][i];
  return out_;
}

ParameterEstimator::ParameterEstimator(const ParameterBox& box, const EstimatorGains& g, const ParamVec& theta0,
                                       double ts_s)
    : box_(box), g_(g), ts_(ts_s) {
  const int p = box.size();
  if (g.gamma0.size() != p) throw std::invalid_argument("estimator: gamma0 must have one entry per parameter");
  for (int i = 0; i < p; ++i)
    if (!(g.gamma0[i] > 0.0) || !std::isfinite(g.gamma0[i]))
      throw std::invalid_argument("estimator: gamma0[" + std::to_string(i) + "] = " + std::to_string(g.gamma0[i]) +
                                  " must be positive and finite");
  if (!box.contains(theta0)) throw std::invalid_argument("estimator: the initial estimate must lie inside the bounds");
  theta_ = theta0;
  rate_ = ParamVec::Zero(p);
  gamma_ = g.gamma0.asDiagonal();
}

void ParameterEstimator::set_theta(const ParamVec& th) { theta_ = th.cwiseMax(box_.lo).cwiseMin(box_.hi); }

void ParameterEstimator::update(const RegressionSample& s) {
  const Regressor& phi = s.phi_f;
  eps_ = s.y_f - phi.transpose() * theta_;
  const Eigen::Matrix3d s_mat =
      (Eigen::Matrix3d::Identity() + g_.nu * phi.transpose() * gamma_ * phi).inverse();  // 3x3, SPD
  const ParamVec tau = phi * (s_mat * eps_);
  const ParamVec zeta = gamma_ * tau;
  rate_ = rate_limit(project(box_, theta_, gamma_, zeta), box_.rate_max);
  theta_ += ts_ * rate_;
  theta_ = theta_.cwiseMax(box_.lo).cwiseMin(box_.hi);  // numerical guard only
  update_gamma(phi, s_mat);
}

LeastSquaresEstimator::LeastSquaresEstimator(const ParameterBox& box, const EstimatorGains& g, const ParamVec& theta0,
                                             double ts_s)
    : ParameterEstimator(box, g, theta0, ts_s) {
  info_ = g.gamma0.cwiseInverse().asDiagonal();
  info0_ = info_;
}

void LeastSquaresEstimator::update_gamma(const Regressor& phi, const Eigen::Matrix3d& s) {
  // d(Gamma^-1)/dt = -alpha (Gamma^-1 - Gamma_0^-1) + phi S phi^T: Eq. (13)'s forgetting, toward
  // the prior information instead of toward zero, so Gamma <= Gamma_0 in every direction.
  const double norm_trace = gamma_.diagonal().cwiseQuotient(g_.gamma0).sum();  // tr(Gamma_0^-1 Gamma)
  const double alpha = norm_trace >= g_.gamma_trace_max ? 0.0 : g_.forgetting_1_s;
  info_ += ts_ * (-alpha * (info_ - info0_) + phi * s * phi.transpose());
  info_ = 0.5 * (info_ + info_.transpose());
  gamma_ = info_.ldlt().solve(ParamMat::Identity(info_.rows(), info_.cols()));
}

GradientEstimator::GradientEstimator(const ParameterBox& box, const EstimatorGains& g, const ParamVec& theta0,
                                     double ts_s)
    : ParameterEstimator(box, g, theta0, ts_s) {}

std::unique_ptr<ParameterEstimator> make_estimator(const ParameterBox& box, const EstimatorGains& g,
                                                   const ParamVec& theta0, double ts_s) {
  if (g.type == "ls") return std::make_unique<LeastSquaresEstimator>(box, g, theta0, ts_s);
  if (g.type == "gradient") return std::make_unique<GradientEstimator>(box, g, theta0, ts_s);
  throw std::invalid_argument("estimator = \"" + g.type + "\" is not known; allowed \"ls\", \"gradient\"");
}

}  // namespace hydroarm::control
