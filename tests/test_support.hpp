#pragma once
// Shared helpers for the test suite: default parameters, deterministic random poses.

#include <random>

#include "model/cylinder_geometry.hpp"
#include "model/params.hpp"
#include "model/arm_kinematics.hpp"

namespace hydroarm::test {

inline const model::PlantParams& defaults() {
  static const model::PlantParams p = model::default_plant_params();
  return p;
}

// A pose drawn uniformly inside every joint's stroke (margin as a fraction of the range).
inline model::Vec3 random_pose(std::mt19937_64& rng, double margin = 0.02) {
  model::Vec3 q;
  for (int i = 0; i < model::kJoints; ++i) {
    const auto r = model::joint_range(model::make_cylinder_geometry(defaults().arm.actuators[i].cylinder));
    const double m = margin * (r.hi_rad - r.lo_rad);
    q[i] = std::uniform_real_distribution<double>(r.lo_rad + m, r.hi_rad - m)(rng);
  }
  return q;
}

inline model::Vec3 random_vec(std::mt19937_64& rng, double scale) {
  std::uniform_real_distribution<double> d(-scale, scale);
  return {d(rng), d(rng), d(rng)};
}

}  // namespace hydroarm::test
