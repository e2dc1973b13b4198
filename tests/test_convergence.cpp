// Step-size convergence: halving every step size (hydraulic, rigid-body, control) changes a
// 5 s open-loop response by less than 0.1 %: joint angles relative to their excursion and
// chamber pressures relative to the supply pressure, pointwise at every 1 ms sample.

#include <gtest/gtest.h>

#include <vector>

#include "sim/plant.hpp"
#include "sim/valve_profile.hpp"
#include "test_support.hpp"

namespace hydroarm {
namespace {

using model::Vec3;

struct Response {
  std::vector<Vec3> q, p1, p2;
};

Response run(const model::PlantParams& p, double payload) {
  // Back-and-forth on all joints, inside the strokes, then the valves close (the arm rings).
  const auto profile = sim::parse_valve_profile(
      "t_s,u1,u2,u3\n0,0,0,0\n0.2,0.4,0.3,-0.3\n1.2,-0.4,-0.2,0.4\n2.2,0.4,0.3,-0.3\n3.2,-0.4,-0.3,0.3\n4.2,0,0,0\n",
      "profile");
  sim::Plant plant(p, Vec3(0.0, 0.3, -1.2), payload);
  Response r;
  const double tc = p.integration.control_period_s;
  const int per_ms = static_cast<int>(1e-3 / tc + 0.5);
  for (int ms = 0; ms < 5000; ++ms) {
    for (int j = 0; j < per_ms; ++j) plant.step_control_period(profile.at(plant.truth().state.t_s + 1e-12));
    r.q.push_back(plant.truth().state.q_rad);
    r.p1.push_back(plant.truth().state.p1_pa);
    r.p2.push_back(plant.truth().state.p2_pa);
  }
  return r;
}

TEST(StepSizeConvergence, HalvingStepsChangesFiveSecondResponseByLessThanOnePermille) {
  for (double payload : {0.0, 22.5}) {
    const auto base = test::defaults();
    auto half = base;
    half.integration.hydraulic_step_s /= 2;
    half.integration.rigid_body_step_s /= 2;
    half.integration.control_period_s /= 2;
    const Response a = run(base, payload), b = run(half, payload);
    Vec3 lo = a.q[0], hi = a.q[0];
    for (const auto& q : a.q) {
      lo = lo.cwiseMin(q);
      hi = hi.cwiseMax(q);
    }
    const Vec3 excursion = hi - lo;
    double worst_q = 0.0, worst_p = 0.0;
    for (std::size_t k = 0; k < a.q.size(); ++k) {
      worst_q = std::max(worst_q, ((a.q[k] - b.q[k]).cwiseAbs().cwiseQuotient(excursion)).maxCoeff());
      worst_p = std::max(worst_p, std::max((a.p1[k] - b.p1[k]).cwiseAbs().maxCoeff(), (a.p2[k] - b.p2[k]).cwiseAbs().maxCoeff()) /
                                      base.arm.hydraulics.supply_pressure_pa);
    }
    // Measured: angles 2.5e-5, pressures 7.3e-4 (22.5 kg); the limit is the 1e-3.
    std::cout << "payload " << payload << " kg: max angle change " << worst_q << ", max pressure change " << worst_p
              << " (fractions)\n";
    EXPECT_LT(worst_q, 1e-3);
    EXPECT_LT(worst_p, 1e-3);
    EXPECT_GT(excursion.minCoeff(), 0.3);  // the response really moves every joint
  }
}

}  // namespace
}  // namespace hydroarm
