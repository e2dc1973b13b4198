#pragma once
// Sensor model: what a controller is allowed to see of the plant, sampled once per control
// period (design reference section 3):
//   q_m   = encoder quantization of q, step 2*pi / counts_per_rev, round to nearest
//   qd_m  = first-order low-pass (cutoff f_v) of the backward difference (q_m[k] - q_m[k-1]) / Ts
//   p_m   = p + white Gaussian noise (sigma_p)
// Seeded (std::mt19937_64) so a run is reproducible; disabled = true values pass through.

#include <random>

#include "model/measurement.hpp"
#include "sim/plant.hpp"

namespace hydroarm::sim {

using namespace hydroarm::model;  // sim is built on the model's parameters and relations


class Sensors {
 public:
  Sensors(const SensorParams& params, double sample_period_s);
  // Call once per sample period, in time order.
  Measurement sample(const PlantState& truth);

 private:
  SensorParams p_;
  double ts_;
  double q_step_;
  double alpha_;  // filter coefficient 1 - exp(-2 pi f_v Ts)
  std::mt19937_64 rng_;
  std::normal_distribution<double> noise_;
  bool first_ = true;
  Vec3 q_prev_ = Vec3::Zero();
  Vec3 qd_filt_ = Vec3::Zero();
};

}  // namespace hydroarm::sim
