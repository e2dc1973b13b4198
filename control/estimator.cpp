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
  return update(dynamics_split<double>(arm_, q, qd), cylinder_jacobian<double>(arm_, q), qd, force);
}

const RegressionSample& PhysicalRegression::update(const DynamicsSplit<double>& d, const Vec3& jac, const Vec3& qd,
                                                   const Vec3& force) {
  const Vec3 tau = jac.cwiseProduct(force);
  const Vec3 xd = jac.cwiseProduct(qd);
  const Vec3 visc = jac.cwiseProduct(xd);                                      // J^2 qd
  const Vec3 coul = jac.cwiseProduct((xd / vc_).array().tanh().matrix());      // J tanh(xd / v_c)
  const std::array<Vec3, kChannels> u = {tau, d.mc * qd, d.ml * qd, d.cc.transpose() * qd, d.cl.transpose() * qd,
                                         d.gc, d.gl, visc, coul};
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

const ParamMat& ParameterEstimator::gamma() const {
  if (gamma_stale_) {
    refresh_gamma();
    gamma_stale_ = false;
  }
  return gamma_;
}

void ParameterEstimator::update(const RegressionSample& s) {
  const Regressor& phi = s.phi_f;
  eps_ = s.y_f - phi.transpose() * theta_;
  Eigen::Matrix3d s_mat = Eigen::Matrix3d::Identity();
  if (g_.nu > 0.0) {  // (I + nu phi^T Gamma phi)^-1, 3x3 SPD
    Eigen::Matrix<double, Eigen::Dynamic, 3, 0, kMaxParams, 3> gphi(phi.rows(), 3);
    for (int c = 0; c < 3; ++c) gphi.col(c) = gamma_times(phi.col(c));
    s_mat = (Eigen::Matrix3d::Identity() + g_.nu * phi.transpose() * gphi).inverse();
  }
  const ParamVec tau = phi * (s_mat * eps_);
  const ParamVec zeta = gamma_times(tau);
  // Eq. (14) changes zeta (and needs the full Gamma) only where theta_hat sits on a face and
  // zeta points out of it; otherwise Proj(zeta) = zeta.
  bool outward = false;
  for (int i = 0; i < box_.size(); ++i) {
    const double tol = 1e-9 * (1.0 + box_.hi[i] - box_.lo[i]);
    outward = outward || (theta_[i] >= box_.hi[i] - tol && zeta[i] > 0.0) || (theta_[i] <= box_.lo[i] + tol && zeta[i] < 0.0);
  }
  rate_ = rate_limit(outward ? project(box_, theta_, gamma(), zeta) : zeta, box_.rate_max);
  theta_ += ts_ * rate_;
  theta_ = theta_.cwiseMax(box_.lo).cwiseMin(box_.hi);  // numerical guard only
  update_gamma(phi, s_mat);
}

namespace {
// Floor of a Cholesky pivot: keeps the factor finite if rounding makes a pivot non-positive.
constexpr double kMinPivot = 1e-300;

// Cholesky factor (lower) of a small SPD matrix with plain loops: for p <= 10 this is far cheaper
// than Eigen's dynamic-size path (blocked kernels).
ParamMat cholesky(const ParamMat& a) {
  const int n = static_cast<int>(a.rows());
  ParamMat l = ParamMat::Zero(n, n);
  for (int j = 0; j < n; ++j) {
    double d = a(j, j);
    for (int k = 0; k < j; ++k) d -= l(j, k) * l(j, k);
    l(j, j) = std::sqrt(std::max(d, kMinPivot));
    for (int i = j + 1; i < n; ++i) {
      double s = a(i, j);
      for (int k = 0; k < j; ++k) s -= l(i, k) * l(j, k);
      l(i, j) = s / l(j, j);
    }
  }
  return l;
}
// Solves L L^T x = b.
ParamVec cholesky_solve(const ParamMat& l, const ParamVec& b) {
  const int n = static_cast<int>(l.rows());
  ParamVec y(n);
  for (int i = 0; i < n; ++i) {
    double s = b[i];
    for (int k = 0; k < i; ++k) s -= l(i, k) * y[k];
    y[i] = s / l(i, i);
  }
  for (int i = n - 1; i >= 0; --i) {
    double s = y[i];
    for (int k = i + 1; k < n; ++k) s -= l(k, i) * y[k];
    y[i] = s / l(i, i);
  }
  return y;
}
// (L L^T)^-1 (column j: cholesky_solve of e_j), all columns at once with the columns innermost
// (independent chains; 4x faster than ten solves), each entry with cholesky_solve's operations in
// its order. The forward pass skips the leading
// zeros of e_j: subtracting l * 0 from 0 or 1 leaves it unchanged, so the entries are the same.
using RowMajorParamMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor, kMaxParams, kMaxParams>;
RowMajorParamMat cholesky_inverse(const ParamMat& l) {
  const int n = static_cast<int>(l.rows());
  RowMajorParamMat y = RowMajorParamMat::Identity(n, n);  // y(i, j): entry i of column j
  for (int k = 0; k < n; ++k) {
    const double lkk = l(k, k);
    for (int j = 0; j <= k; ++j) y(k, j) /= lkk;
    for (int i = k + 1; i < n; ++i) {
      const double lik = l(i, k);
      for (int j = 0; j <= k; ++j) y(i, j) -= lik * y(k, j);
    }
  }
  for (int i = n - 1; i >= 0; --i) {
    for (int k = i + 1; k < n; ++k) {
      const double lki = l(k, i);
      for (int j = 0; j < n; ++j) y(i, j) -= lki * y(k, j);
    }
    const double lii = l(i, i);
    for (int j = 0; j < n; ++j) y(i, j) /= lii;
  }
  return y;
}
}  // namespace

LeastSquaresEstimator::LeastSquaresEstimator(const ParameterBox& box, const EstimatorGains& g, const ParamVec& theta0,
                                             double ts_s)
    : ParameterEstimator(box, g, theta0, ts_s) {
  info_ = g.gamma0.cwiseInverse().asDiagonal();
  info0_ = info_;
  chol_ = cholesky(info_);
}

ParamVec LeastSquaresEstimator::gamma_times(const ParamVec& x) const { return cholesky_solve(chol_, x); }

void LeastSquaresEstimator::refresh_gamma() const {
  const int n = static_cast<int>(info_.rows());
  const RowMajorParamMat x = cholesky_inverse(chol_);
  gamma_.resize(n, n);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) gamma_(i, j) = 0.5 * (x(i, j) + x(j, i));
}

void LeastSquaresEstimator::update_gamma(const Regressor& phi, const Eigen::Matrix3d& s) {
  // d(Gamma^-1)/dt = -alpha (Gamma^-1 - Gamma_0^-1) + phi S phi^T: Eq. (13)'s forgetting, toward
  // the prior information instead of toward zero, so Gamma <= Gamma_0 in every direction.
  // One Euler step on the lower triangle, mirrored: the matrix stays exactly symmetric. With
  // nu = 0, S = I and phi S phi^T is symmetric as computed; otherwise S carries rounding and the
  // symmetric part is taken. (This replaces a symmetrization in place, info_ = 0.5 (info_ +
  // info_^T), which aliased in Eigen: the upper entries were averaged with the already averaged
  // lower ones.)
  const bool s_identity = s == Eigen::Matrix3d::Identity();
  const Regressor ps = s_identity ? phi : Regressor(phi * s);
  // (x0 + x1) + x2: the order of the vectorized Eigen product this replaced, so with S = I the
  // entries are the same.
  const auto row_dot = [](const Regressor& a, int i, const Regressor& b, int j) {
    return (a(i, 0) * b(j, 0) + a(i, 1) * b(j, 1)) + a(i, 2) * b(j, 2);
  };
  const double alpha = g_.forgetting_1_s;
  const int n = static_cast<int>(info_.rows());
  for (int j = 0; j < n; ++j)
    for (int i = j; i < n; ++i) {
      double pspt = row_dot(ps, i, phi, j);
      if (!s_identity) pspt = 0.5 * (pspt + row_dot(ps, j, phi, i));
      info_(i, j) = info_(j, i) = info_(i, j) + ts_ * (-alpha * (info_(i, j) - info0_(i, j)) + pspt);
    }
  chol_ = cholesky(info_);
  gamma_stale_ = true;
}

GradientEstimator::GradientEstimator(const ParameterBox& box, const EstimatorGains& g, const ParamVec& theta0,
                                     double ts_s)
    : ParameterEstimator(box, g, theta0, ts_s) {}

AdaptationStep tracking_error_adaptation(const ParameterBox& box, const ParamMat& gamma, const ParamVec& theta,
                                         const ParamVec& tau, double ts_s) {
  AdaptationStep out;
  out.rate = rate_limit(project(box, theta, gamma, gamma * tau), box.rate_max);
  out.theta = (theta + ts_s * out.rate).cwiseMax(box.lo).cwiseMin(box.hi);
  return out;
}

TrackingErrorEstimator::TrackingErrorEstimator(const ParameterBox& box, const EstimatorGains& g,
                                               const ParamVec& theta0, double ts_s)
    : ParameterEstimator(box, g, theta0, ts_s) {}

void TrackingErrorEstimator::update(const RegressionSample&) {
  throw std::logic_error("the tracking-error estimator adapts from tau = phi_2^T z2 (update_tracking), not from a regression");
}

void TrackingErrorEstimator::update_tracking(const ParamVec& tau) {
  const AdaptationStep s = tracking_error_adaptation(box_, gamma_, theta_, tau, ts_);
  rate_ = s.rate;
  theta_ = s.theta;
}

std::unique_ptr<ParameterEstimator> make_estimator(const ParameterBox& box, const EstimatorGains& g,
                                                   const ParamVec& theta0, double ts_s) {
  if (g.type == "ls") return std::make_unique<LeastSquaresEstimator>(box, g, theta0, ts_s);
  if (g.type == "gradient") return std::make_unique<GradientEstimator>(box, g, theta0, ts_s);
  throw std::invalid_argument("estimator = \"" + g.type + "\" is not known; allowed \"ls\", \"gradient\"");
}

}  // namespace hydroarm::control
