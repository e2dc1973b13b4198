// The closed-form partial derivatives of P_Ld (desired_force_analytic, what the law uses) against
// the forward-mode AD reference (desired_force_ad), state by state over the workspace, and the
// law's outputs with either along closed-loop runs of DIARC, IARC and DARC.

#include <gtest/gtest.h>

#include <algorithm>
#include <iostream>
#include <random>

#include "control/arc.hpp"
#include "control/trajectory.hpp"
#include "run/closed_loop.hpp"
#include "run/experiment.hpp"
#include "sim/sensors.hpp"
#include "test_support.hpp"

namespace hydroarm {
namespace {

using control::ParamVec;
using control::Vec3;

constexpr double kRelTol = 1e-9;
// Absolute floor of an entry, relative to the largest entry of its block (d/dq, d/dqd, d/dtheta,
// d/dt): an entry that is zero or cancels to near zero (d/dq1 of the rigid-body terms, a
// joint's T_n column in another joint's row) carries the rounding of the block's largest
// summands, ~1e-16 of them; 1e-12 leaves 1e4 of margin and is 1e-3 of the relative tolerance.
constexpr double kFloorOfBlockMax = 1e-12;

run::Experiment load(const std::string& name) {
  return run::load_experiment_file(std::string(HYDROARM_SOURCE_DIR) + "/experiments/" + name + ".json");
}

// Largest |a - b| / (|b| + floor) over the entries of one derivative block; the floor scales with
// the block's largest entry.
template <class A, class B>
double block_error(const A& a, const B& b) {
  const double floor = kFloorOfBlockMax * std::max(b.cwiseAbs().maxCoeff(), a.cwiseAbs().maxCoeff());
  double worst = 0.0;
  for (int r = 0; r < b.rows(); ++r)
    for (int c = 0; c < b.cols(); ++c) {
      const double d = std::abs(a(r, c) - b(r, c));
      if (d == 0.0) continue;
      worst = std::max(worst, d / (std::abs(b(r, c)) + floor));
    }
  return worst;
}

control::Reference random_reference(std::mt19937_64& rng) {
  control::Reference r;
  r.q = test::random_pose(rng, 0.0);
  r.qd = test::random_vec(rng, 1.0);
  r.qdd = test::random_vec(rng, 5.0);
  r.qddd = test::random_vec(rng, 50.0);
  return r;
}

// Every configuration of the law's P_Ld: 4, 7, 10 parameters, robust term on and off; random
// states over every joint's whole stroke, rates, estimates in Omega_theta and references, with
// some exactly at rest (qd = 0, on the reference: z1 = z2 = 0, where tanh and |x| turn).
TEST(PldDerivatives, AnalyticMatchAutomaticEverywhere) {
  const auto e0 = load("swing_diarc_ls");
  const auto arm = control::make_nominal_arm(test::defaults().arm);
  std::mt19937_64 rng(20261223);
  double worst[4] = {0, 0, 0, 0};
  const char* names[4] = {"d/dq", "d/dqd", "d/dtheta", "d/dt"};
  int n = 0;
  for (int p : {4, 7, 10})
    for (bool robust : {true, false}) {
      auto e = e0;
      e.parameters.friction = p >= 7;
      e.parameters.coulomb = p >= 10;
      e.arc.robust = robust;
      const auto box = run::parameter_box(e.parameters);
      ASSERT_EQ(box.size(), p);
      const double vc = e.parameters.coulomb_velocity_m_s;
      for (int trial = 0; trial < 1500; ++trial) {
        const auto ref = random_reference(rng);
        Vec3 q = test::random_pose(rng, 0.0);
        Vec3 qd = test::random_vec(rng, 1.0);
        if (trial % 10 == 0) qd.setZero();
        if (trial % 20 == 0) {  // on the reference: z1 = z2 = 0
          q = ref.q;
          qd = ref.qd;
        }
        ParamVec th(p);
        for (int j = 0; j < p; ++j) th[j] = std::uniform_real_distribution<double>(box.lo[j], box.hi[j])(rng);
        const auto ad = control::desired_force_ad(arm, e.arc, box, vc, q, qd, th, ref);
        const auto an = control::desired_force_analytic(arm, e.arc, box, vc, q, qd, th, ref);
        // The value: the same double operations in the same order.
        ASSERT_EQ(an.value_n, ad.value_n) << trial;
        ASSERT_EQ(an.tau_s_nm, ad.tau_s_nm) << trial;
        ASSERT_EQ(an.h_nm, ad.h_nm) << trial;
        const double err[4] = {block_error(an.d_dq, ad.d_dq), block_error(an.d_dqd, ad.d_dqd),
                               block_error(an.d_dtheta, ad.d_dtheta), block_error(an.d_dt, ad.d_dt)};
        for (int b = 0; b < 4; ++b) {
          worst[b] = std::max(worst[b], err[b]);
          ASSERT_LT(err[b], kRelTol) << names[b] << " p " << p << " robust " << robust << " trial " << trial
                                     << "\nd/dq analytic\n" << an.d_dq << "\nAD\n" << ad.d_dq;
        }
        ++n;
      }
    }
  std::cout << n << " states: max relative difference";
  for (int b = 0; b < 4; ++b) std::cout << ' ' << names[b] << ' ' << worst[b];
  std::cout << '\n';
}

// Relative difference with a floor: the largest |a - b| / (|b| + floor).
template <class V>
double relative(const V& a, const V& b, const V& floor) {
  double worst = 0.0;
  for (int i = 0; i < b.size(); ++i) {
    const double d = std::abs(a[i] - b[i]);
    if (d > 0.0) worst = std::max(worst, d / (std::abs(b[i]) + floor[i]));
  }
  return worst;
}

// The closed loop runs the analytic law; an AD law beside it sees the same measurements (a second
// Sensors of the same seed, sampled at the same states) and must command the same u and hold the
// same estimates, tick by tick, over the whole run. A second analytic law beside it checks that the
// measurements are reproduced (it must agree exactly).
void closed_loop_agrees(const std::string& file, const std::string& variant) {
  auto e = load(file);
  e.controller = variant;
  run::ClosedLoop loop(e, file);
  const auto params = loop.plant_params();
  auto make = [&](control::PldDerivatives d) {
    auto c = run::make_controller(e, params);
    auto* arc = dynamic_cast<control::ArcController*>(c.get());
    EXPECT_NE(arc, nullptr);
    arc->set_derivatives(d);
    return c;
  };
  auto twin = make(control::PldDerivatives::analytic);
  auto ad = make(control::PldDerivatives::automatic);
  sim::Sensors sensors(params.sensors, params.integration.control_period_s);
  const auto box = run::parameter_box(e.parameters);
  // Floors: u is a spool fraction in [-1, 1], the sum of feedforward, feedback and robust flows of
  // up to full stroke, so a u near 0 carries their rounding (~1e-16 of full stroke): the floor
  // 1e-6 makes the absolute tolerance 1e-15 of full stroke, a few roundings of those terms; an
  // estimate's floor is 1e-12 of its range in Omega_theta (estimates that start at 0 and pass zero).
  const Vec3 u_floor = Vec3::Constant(1e-6);
  const ParamVec th_floor = 1e-12 * (box.hi - box.lo);
  double worst_u = 0.0, worst_th = 0.0;
  while (!loop.finished()) {
    const model::Measurement m = sensors.sample(loop.sample().truth->state);
    const auto ref = loop.sample().ref;
    const Vec3 u_twin = twin->update(m, ref);
    const Vec3 u_ad = ad->update(m, ref);
    loop.step();
    ASSERT_EQ(loop.sample().u, u_twin) << loop.sample().t_s;
    ASSERT_EQ(loop.controller().estimates(), twin->estimates()) << loop.sample().t_s;
    const double du = relative(u_ad, u_twin, u_floor);
    const double dth = relative(ad->estimates(), twin->estimates(), th_floor);
    worst_u = std::max(worst_u, du);
    worst_th = std::max(worst_th, dth);
    ASSERT_LT(du, kRelTol) << "u at " << loop.sample().t_s << ": " << u_ad.transpose() << " vs " << u_twin.transpose();
    ASSERT_LT(dth, kRelTol) << "theta at " << loop.sample().t_s;
  }
  EXPECT_EQ(loop.status(), "completed");
  std::cout << variant << " (" << file << ", " << loop.sample().t_s << " s): max relative difference u " << worst_u
            << ", estimates " << worst_th << '\n';
}

TEST(PldDerivatives, ClosedLoopDiarcUnchanged) { closed_loop_agrees("swing_diarc_ls", "diarc"); }
TEST(PldDerivatives, ClosedLoopIarcUnchanged) { closed_loop_agrees("swing_diarc_ls", "iarc"); }
TEST(PldDerivatives, ClosedLoopDarcUnchanged) { closed_loop_agrees("swing_darc", "darc"); }
TEST(PldDerivatives, ClosedLoopArm3DiarcUnchanged) { closed_loop_agrees("arm3_diarc_ls", "diarc"); }

}  // namespace
}  // namespace hydroarm
