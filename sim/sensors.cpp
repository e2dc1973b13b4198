#include "sim/sensors.hpp"

#include <cmath>
#include <numbers>

namespace hydroarm::sim {

Sensors::Sensors(const SensorParams& params, double sample_period_s)
    : p_(params),
      ts_(sample_period_s),
      q_step_(2.0 * std::numbers::pi / params.encoder_counts_per_rev),
      alpha_(1.0 - std::exp(-2.0 * std::numbers::pi * params.velocity_filter_hz * sample_period_s)),
      rng_(params.seed),
      noise_(0.0, params.pressure_noise_std_pa) {}

Measurement Sensors::sample(const PlantState& s) {
  Measurement m;
  m.t_s = s.t_s;
  if (!p_.enabled) {
    m.q_rad = s.q_rad;
    m.qd_rad_s = s.qd_rad_s;
    m.p1_pa = s.p1_pa;
    m.p2_pa = s.p2_pa;
    return m;
  }
  for (int i = 0; i < kJoints; ++i) m.q_rad[i] = q_step_ * std::round(s.q_rad[i] / q_step_);
  if (first_) {
    q_prev_ = m.q_rad;
    qd_filt_.setZero();
    first_ = false;
  }
  qd_filt_ += alpha_ * ((m.q_rad - q_prev_) / ts_ - qd_filt_);
  q_prev_ = m.q_rad;
  m.qd_rad_s = qd_filt_;
  for (int i = 0; i < kJoints; ++i) {
    m.p1_pa[i] = s.p1_pa[i] + (p_.pressure_noise_std_pa > 0.0 ? noise_(rng_) : 0.0);
    m.p2_pa[i] = s.p2_pa[i] + (p_.pressure_noise_std_pa > 0.0 ? noise_(rng_) : 0.0);
  }
  return m;
}

}  // namespace hydroarm::sim
