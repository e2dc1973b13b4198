#pragma once
// The unknown parameter vector and its known bounds (paper Eq. 9-11).
//   theta = [m_L, T_n1, T_n2, T_n3]                       (the paper's set, p = 4)
//   theta = [m_L, T_n1, T_n2, T_n3, b_1, b_2, b_3]        (with viscous friction per actuator, p = 7)
//   theta = [..., b_3, f_1, f_2, f_3]                     (and Coulomb friction per actuator, p = 10)
// m_L [kg] payload, T_n [N*m] nominal lumped disturbance, b [N*s/m] cylinder viscous friction,
// f [N] cylinder Coulomb friction. Friction acts on the piston: with xd = (dx/dq) qd the joint
// torque is (dx/dq) (b xd + f tanh(xd / v_c)), so T contains -(dx/dq)^2 b qd - (dx/dq) f tanh(xd / v_c).
// (Joint-space constants cannot represent it: the moment arm varies 0.109-0.150 m over the
// swing stroke, and the mismatch correlates with qdd and leaks into m_L.) Bounds Omega_theta (Eq. 10) and rate limits (Eq. 15) per parameter.

#include <Eigen/Core>

namespace hydroarm::control {

inline constexpr int kMaxParams = 10;
using ParamVec = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxParams, 1>;
using ParamMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxParams, kMaxParams>;
using Regressor = Eigen::Matrix<double, Eigen::Dynamic, 3, 0, kMaxParams, 3>;  // p x 3 (phi_f)

inline constexpr int kPayload = 0;      // index of m_L
inline constexpr int kDisturbance = 1;  // first of T_n1..T_n3
inline constexpr int kFriction = 4;     // first of b_1..b_3 (when estimated)
inline constexpr int kCoulomb = 7;      // first of f_1..f_3 (when estimated)

struct ParameterBox {
  ParamVec lo, hi;      // Omega_theta
  ParamVec rate_max;    // theta_dot_M, per parameter (units of theta per s)
  int size() const { return static_cast<int>(lo.size()); }
  bool contains(const ParamVec& th) const { return (th.array() >= lo.array()).all() && (th.array() <= hi.array()).all(); }
};

// Eq. (14) with the correction "theta on the boundary AND n^T zeta > 0": the update zeta is
// projected, in the metric of Gamma^-1, onto the cone of directions that keep theta in the box.
// For several active faces (edges, corners) the active set is solved exactly (small QP).
ParamVec project(const ParameterBox& box, const ParamVec& theta, const ParamMat& gamma, const ParamVec& zeta);

// Eq. (15) with per-parameter limits: s0 = 1 if ||W zeta|| <= 1 else 1/||W zeta||,
// W = diag(1 / theta_dot_M). (A plain norm would add kg/s to N*m/s.)
ParamVec rate_limit(const ParamVec& zeta, const ParamVec& rate_max);

}  // namespace hydroarm::control
