#include "control/controller.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

namespace hydroarm::control {

bool Controller::check_safety(const model::Measurement& m, const Reference& ref, const SafetyLimits& lim) {
  if (diverged_) return true;
  const bool finite = m.q_rad.allFinite() && m.qd_rad_s.allFinite() && m.p1_pa.allFinite() && m.p2_pa.allFinite();
  if (!finite) {
    reason_ = "non-finite measurement";
  } else {
    const Vec3 e = (m.q_rad - ref.q).cwiseAbs();
    if (e.maxCoeff() > lim.max_joint_error_rad) {
      std::ostringstream os;
      os << "joint error " << e.maxCoeff() << " rad beyond max_joint_error_rad = " << lim.max_joint_error_rad;
      reason_ = os.str();
    } else {
      return false;
    }
  }
  diverged_ = true;
  return true;
}

PidController::PidController(const NominalArm& arm, const PidGains& g, const SafetyLimits& lim, double ts_s)
    : arm_(arm), lim_(lim), ts_(ts_s) {
  set_gains(g);
}

void PidController::set_gains(const PidGains& g) {
  for (int i = 0; i < 3; ++i)
    if (!(g.kp_1_m[i] >= 0) || !(g.ki_1_m_s[i] >= 0) || !(g.kd_s_m[i] >= 0))
      throw std::invalid_argument("baseline gains must be non-negative (joint " + std::to_string(i) + ")");
  g_ = g;
}

Vec3 PidController::update(const model::Measurement& m, const Reference& ref) {
  if (check_safety(m, ref, lim_)) return Vec3::Zero();
  Vec3 u;
  for (int i = 0; i < 3; ++i) {
    const auto& c = arm_.cylinders[i];
    const double ex = model::cylinder_x(c, ref.q[i]) - model::cylinder_x(c, m.q_rad[i]);
    const double xd_ref = model::cylinder_dx_dq(c, ref.q[i]) * ref.qd[i];
    const double xd = model::cylinder_dx_dq(c, m.q_rad[i]) * m.qd_rad_s[i];
    double v = g_.kp_1_m[i] * ex + g_.ki_1_m_s[i] * integral_[i] + g_.kd_s_m[i] * (xd_ref - xd);
    if (g_.feedforward_speed_m_s > 0.0) v += xd_ref / g_.feedforward_speed_m_s;
    u[i] = std::clamp(v, -1.0, 1.0);
    // Anti-windup: integrate only while unsaturated.
    if (std::abs(v) < 1.0) integral_[i] += ts_ * ex;
  }
  return u;
}

}  // namespace hydroarm::control
