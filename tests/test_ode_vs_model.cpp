// ODE's rigid-body dynamics against the controller's nominal model (control/nominal_model.hpp):
// the two are independent implementations (3-D bodies and hinges in ODE, closed-form
// Lagrangian terms in the model) of the same arm, so agreement checks both.

#include <gtest/gtest.h>

#include <random>

#include "control/nominal_model.hpp"
#include "sim/ode_arm.hpp"
#include "test_support.hpp"

namespace hydroarm {
namespace {

using control::Mat3;
using control::Vec3;

Vec3 model_qdd(const control::NominalArm& a, const Vec3& q, const Vec3& qd, const Vec3& tau, double m_l) {
  const auto d = control::dynamics_split<double>(a, q, qd);
  const Mat3 m = d.mc + m_l * d.ml;
  const Mat3 c = d.cc + m_l * d.cl;
  const Vec3 g = d.gc + m_l * d.gl;
  return m.ldlt().solve(tau - c * qd - g);
}

// At rest the accelerations of one ODE step are exact: ODE solves the constraint forces
// at the velocity level, and with qd = 0 there are no centripetal or gyroscopic terms.
TEST(OdeVsModel, AccelerationsAtRestMatchModel) {
  // ODE softens each constraint by CFM / h; with CFM = 0 the one-step accelerations are exact
  // up to rounding (measured max 2.1e-10 relative). Bound: 2e-9.
  auto p = test::defaults();
  p.integration.ode_cfm = 0.0;
  const auto a = control::make_nominal_arm(p.arm);
  std::mt19937_64 rng(11);
  double worst = 0.0;
  for (int trial = 0; trial < 50; ++trial) {
    const Vec3 q = test::random_pose(rng);
    const Vec3 tau = test::random_vec(rng, 2000.0);
    const double m_l = std::uniform_real_distribution<double>(0.0, 50.0)(rng);
    sim::OdeArm arm(p.arm, p.integration, q, m_l);
    const double h = 1e-4;
    arm.step(tau, h);
    const Vec3 qdd_ode = arm.qd_rad_s() / h;
    const Vec3 qdd_model = model_qdd(a, q, Vec3::Zero(), tau, m_l);
    worst = std::max(worst, (qdd_ode - qdd_model).norm() / (1.0 + qdd_model.norm()));
    EXPECT_LT((qdd_ode - qdd_model).norm(), 2e-9 * (1.0 + qdd_model.norm()))
        << "trial " << trial << " ode " << qdd_ode.transpose() << " model " << qdd_model.transpose();
  }
  std::cout << "worst relative acceleration difference at rest: " << worst << "\n";
}

// With velocity, compare mean accelerations over a short horizon: ODE (semi-implicit Euler,
// first order in h) against RK4 of M qdd = tau - C qd - G. The raw difference is ODE's O(h)
// error (measured 3.5e-4 relative at h = 1e-5 s, 8.8e-5 at h/4); Richardson extrapolation
// 2 a(h/2) - a(h) removes it, leaving O(h^2): measured max 2.4e-7 relative. Bound: 2.5e-6.
Vec3 ode_mean_acceleration(const model::PlantParams& p, const Vec3& q0, const Vec3& qd0, const Vec3& tau, double m_l,
                           double h, double horizon) {
  sim::OdeArm arm(p.arm, p.integration, q0, m_l);
  arm.set_state(q0, qd0);
  const int n = static_cast<int>(horizon / h + 0.5);
  for (int k = 0; k < n; ++k) arm.step(tau, h);
  return (arm.qd_rad_s() - qd0) / horizon;
}

Vec3 model_mean_acceleration(const control::NominalArm& a, const Vec3& q0, const Vec3& qd0, const Vec3& tau,
                             double m_l, double h, double horizon) {
  Vec3 q = q0, qd = qd0;
  const int n = static_cast<int>(horizon / h + 0.5);
  auto f = [&](const Vec3& qq, const Vec3& vv) { return model_qdd(a, qq, vv, tau, m_l); };
  for (int k = 0; k < n; ++k) {  // RK4
    const Vec3 k1v = f(q, qd), k1q = qd;
    const Vec3 k2v = f(q + 0.5 * h * k1q, qd + 0.5 * h * k1v), k2q = qd + 0.5 * h * k1v;
    const Vec3 k3v = f(q + 0.5 * h * k2q, qd + 0.5 * h * k2v), k3q = qd + 0.5 * h * k2v;
    const Vec3 k4v = f(q + h * k3q, qd + h * k3v), k4q = qd + h * k3v;
    q += h / 6.0 * (k1q + 2 * k2q + 2 * k3q + k4q);
    qd += h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v);
  }
  return (qd - qd0) / horizon;
}

TEST(OdeVsModel, AccelerationsWithVelocityMatchModel) {
  const auto& p = test::defaults();
  const auto a = control::make_nominal_arm(p.arm);
  std::mt19937_64 rng(12);
  const double h = 1e-5, horizon = 2e-3;
  double worst = 0.0;
  for (int trial = 0; trial < 30; ++trial) {
    const Vec3 q0 = test::random_pose(rng, 0.1);
    const Vec3 qd0 = test::random_vec(rng, 1.0);
    const Vec3 tau = test::random_vec(rng, 2000.0);
    const double m_l = std::uniform_real_distribution<double>(0.0, 50.0)(rng);
    const Vec3 a_h = ode_mean_acceleration(p, q0, qd0, tau, m_l, h, horizon);
    const Vec3 a_h2 = ode_mean_acceleration(p, q0, qd0, tau, m_l, h / 2, horizon);
    const Vec3 acc_ode = 2.0 * a_h2 - a_h;
    const Vec3 acc_model = model_mean_acceleration(a, q0, qd0, tau, m_l, h, horizon);
    const double rel = (acc_ode - acc_model).norm() / (1.0 + acc_model.norm());
    worst = std::max(worst, rel);
    EXPECT_LT(rel, 2.5e-6) << "trial " << trial << " ode " << acc_ode.transpose() << " model " << acc_model.transpose();
  }
  std::cout << "worst relative acceleration difference with velocity: " << worst << "\n";
}

// A payload change between steps re-centres the stick body: the joint state is kept and
// the new accelerations are the model's with the new payload.
TEST(OdeVsModel, PayloadChangeKeepsStateAndMatchesModel) {
  auto p = test::defaults();
  p.integration.ode_cfm = 0.0;
  const auto a = control::make_nominal_arm(p.arm);
  const Vec3 q{0.2, 0.4, -1.0}, qd{0.3, -0.2, 0.4};
  sim::OdeArm arm(p.arm, p.integration, q, 0.0);
  arm.set_state(q, qd);
  arm.set_payload_kg(22.5);
  EXPECT_LT((arm.q_rad() - q).norm(), 1e-12);
  EXPECT_LT((arm.qd_rad_s() - qd).norm(), 1e-12);
  // Tip position unchanged by the re-centring (kinematics from the same angles).
  EXPECT_LT((arm.tip_position_m() - model::forward_kinematics(p.arm, q).tip).norm(), 1e-12);
  arm.set_state(q, Vec3::Zero());
  const Vec3 tau{100.0, 800.0, 300.0};
  const double h = 1e-4;
  arm.step(tau, h);
  const Vec3 qdd_model = model_qdd(a, q, Vec3::Zero(), tau, 22.5);
  EXPECT_LT((arm.qd_rad_s() / h - qdd_model).norm(), 2e-9 * (1.0 + qdd_model.norm()));
}

}  // namespace
}  // namespace hydroarm
