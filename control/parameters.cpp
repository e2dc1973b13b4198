#include "control/parameters.hpp"

#include <Eigen/Cholesky>

namespace hydroarm::control {

namespace {
// Relative tolerance for "theta is on a face of the box".
constexpr double kFaceTol = 1e-9;
}  // namespace

ParamVec project(const ParameterBox& box, const ParamVec& theta, const ParamMat& gamma, const ParamVec& zeta) {
  const int p = box.size();
  // Candidate faces: theta on the boundary; outward normal +e_i (upper) or -e_i (lower).
  int face_sign[kMaxParams];
  for (int i = 0; i < p; ++i) {
    const double tol = kFaceTol * (1.0 + box.hi[i] - box.lo[i]);
    face_sign[i] = theta[i] >= box.hi[i] - tol ? 1 : (theta[i] <= box.lo[i] + tol ? -1 : 0);
  }
  bool active[kMaxParams] = {};
  ParamVec out = zeta;
  for (int iter = 0; iter < 2 * p + 2; ++iter) {
    // Projection onto {v : n_i^T v = 0, i active} in the Gamma^-1 metric:
    //   v = zeta - Gamma N (N^T Gamma N)^-1 N^T zeta, multipliers lambda = (N^T Gamma N)^-1 N^T zeta.
    int idx[kMaxParams];
    int k = 0;
    for (int i = 0; i < p; ++i)
      if (active[i]) idx[k++] = i;
    ParamVec lambda;
    out = zeta;
    if (k > 0) {
      Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxParams, kMaxParams> ngn(k, k);
      ParamVec ntz(k);
      for (int a = 0; a < k; ++a) {
        ntz[a] = face_sign[idx[a]] * zeta[idx[a]];
        for (int b = 0; b < k; ++b) ngn(a, b) = face_sign[idx[a]] * face_sign[idx[b]] * gamma(idx[a], idx[b]);
      }
      lambda = ngn.ldlt().solve(ntz);
      for (int a = 0; a < k; ++a) out -= gamma.col(idx[a]) * (face_sign[idx[a]] * lambda[a]);
    }
    // KKT: release a face whose multiplier is negative (the update points inward there).
    int release = -1;
    double most_negative = 0.0;
    for (int a = 0; a < k; ++a)
      if (lambda[a] < most_negative) {
        most_negative = lambda[a];
        release = idx[a];
      }
    if (release >= 0) {
      active[release] = false;
      continue;
    }
    // Add the face the projected update still violates most.
    int add = -1;
    double worst = 0.0;
    for (int i = 0; i < p; ++i) {
      if (!face_sign[i] || active[i]) continue;
      const double v = face_sign[i] * out[i];
      if (v > worst) {
        worst = v;
        add = i;
      }
    }
    if (add < 0) return out;
    active[add] = true;
  }
  return out;
}

ParamVec rate_limit(const ParamVec& zeta, const ParamVec& rate_max) {
  const double n = zeta.cwiseQuotient(rate_max).norm();
  return n <= 1.0 ? zeta : ParamVec(zeta / n);
}

}  // namespace hydroarm::control
