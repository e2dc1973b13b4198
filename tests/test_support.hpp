#pragma once
// Shared helpers for the test suite: default parameters, deterministic random poses.

#include <random>

#include "sim/cylinder_geometry.hpp"
#include "sim/params.hpp"
#include "sim/arm_kinematics.hpp"

namespace hydroarm::test {

inline const sim::PlantParams& defaults() {
  static const sim::PlantParams p = sim::default_plant_params();
  return p;
}

// A pose drawn uniformly inside every joint's stroke (margin as a fraction of the range).
inline sim::Vec3 random_pose(std::mt19937_64& rng, double margin = 0.02) {
  sim::Vec3 q;
  for (int i = 0; i < sim::kJoints; ++i) {
    const auto r = sim::joint_range(sim::make_cylinder_geometry(defaults().arm.actuators[i].cylinder));
    const double m = margin * (r.hi_rad - r.lo_rad);
    q[i] = std::uniform_real_distribution<double>(r.lo_rad + m, r.hi_rad - m)(rng);
  }
  return q;
}

inline sim::Vec3 random_vec(std::mt19937_64& rng, double scale) {
  std::uniform_real_distribution<double> d(-scale, scale);
  return {d(rng), d(rng), d(rng)};
}

}  // namespace hydroarm::test
