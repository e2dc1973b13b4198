#pragma once
// One loop contract for every controller (ros2_control style, explicit time):
//   u = update(measurement, reference)   once per control period Ts, valves held until the next.
// A controller sees only sensed signals (model::Measurement) and its nominal model; it never
// reads the plant's truth. Safety: a non-finite or diverging state closes the valves (u = 0)
// and latches `diverged()`.

#include <memory>
#include <string>

#include "control/parameters.hpp"
#include "control/trajectory.hpp"
#include "model/measurement.hpp"

namespace hydroarm::control {

struct SafetyLimits {
  double max_joint_error_rad = 0.5;  // |q - q_d| beyond this on any joint: diverged
};

class Controller {
 public:
  virtual ~Controller() = default;
  virtual Vec3 update(const model::Measurement& m, const Reference& ref) = 0;
  // Current parameter estimates theta_hat (payload first; empty for controllers without).
  virtual ParamVec estimates() const { return {}; }
  virtual std::string name() const = 0;
  bool diverged() const { return diverged_; }
  const std::string& divergence_reason() const { return reason_; }

 protected:
  // Returns true (and latches) when the state is non-finite or the error is beyond the limit.
  bool check_safety(const model::Measurement& m, const Reference& ref, const SafetyLimits& lim);
  bool diverged_ = false;
  std::string reason_;
};

// Baseline: PID on cylinder displacement, u = Kp e_x + Ki int e_x + Kd (xd_d - xd), e_x = x_d - x,
// optional velocity feed-forward u_ff = xd_d / v_ff. What adaptive robust control is compared with.
struct PidGains {
  Vec3 kp_1_m{100.0, 100.0, 100.0};
  Vec3 ki_1_m_s{0.0, 0.0, 0.0};
  Vec3 kd_s_m{0.0, 0.0, 0.0};
  double feedforward_speed_m_s = 0.0;  // 0: off; else u_ff = xd_d / this
};

class PidController final : public Controller {
 public:
  PidController(const NominalArm& arm, const PidGains& g, const SafetyLimits& lim, double ts_s);
  Vec3 update(const model::Measurement& m, const Reference& ref) override;
  std::string name() const override { return "baseline"; }
  void set_gains(const PidGains& g);  // from the next update on; the integral carries over

 private:
  NominalArm arm_;
  PidGains g_;
  SafetyLimits lim_;
  double ts_;
  Vec3 integral_ = Vec3::Zero();
};

// Its fields in experiment files and PATCH /api/rig (keys with units, allowed ranges).
template <class V> void visit_fields(V& v, PidGains& g) {
  v.optional("kp_1_m", [&](V& w) { w.vector("kp_1_m", g.kp_1_m, {0.0, 1e6}, "1/m"); });
  v.optional("ki_1_m_s", [&](V& w) { w.vector("ki_1_m_s", g.ki_1_m_s, {0.0, 1e8}, "1/(m*s)"); });
  v.optional("kd_s_m", [&](V& w) { w.vector("kd_s_m", g.kd_s_m, {0.0, 1e4}, "s/m"); });
  v.optional("feedforward_speed_m_s", [&](V& w) { w.number("feedforward_speed_m_s", g.feedforward_speed_m_s, {0.0, 10.0}, "m/s"); });
}

template <class V> void visit_fields(V& v, SafetyLimits& s) {
  v.optional("max_joint_error_rad", [&](V& w) { w.number("max_joint_error_rad", s.max_joint_error_rad, {1e-4, 3.2}, "rad"); });
}

}  // namespace hydroarm::control
