// The parts of the controllers: projection (Eq. 14), rate limit (Eq. 15), the estimators on
// synthetic regressions, the physical-model regression on the real plant (Eq. 12), the
// step-1 robust term's two conditions (Eq. 20), trajectory derivatives, and the automatic
// derivatives of P_Ld (Eq. 23, 26) against finite differences.

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <random>

#include "control/arc.hpp"
#include "control/estimator.hpp"
#include "run/experiment.hpp"
#include "control/trajectory.hpp"
#include "sim/plant.hpp"
#include "test_support.hpp"

namespace hydroarm {
namespace {

using control::ParamMat;
using control::ParamVec;
using control::Vec3;

control::ParameterBox box4(double rate_scale = 1.0) {
  control::ParameterBox b;
  b.lo.resize(4);
  b.hi.resize(4);
  b.rate_max.resize(4);
  b.lo << 0, -50, -100, -50;
  b.hi << 50, 50, 100, 50;
  b.rate_max << 50 * rate_scale, 500 * rate_scale, 500 * rate_scale, 500 * rate_scale;
  return b;
}

ParamMat random_spd(std::mt19937_64& rng, int p) {
  std::normal_distribution<double> n(0, 1);
  ParamMat a(p, p);
  for (int i = 0; i < p; ++i)
    for (int j = 0; j < p; ++j) a(i, j) = n(rng);
  return a * a.transpose() + 0.1 * ParamMat::Identity(p, p);
}

TEST(Projection, InteriorIsIdentityAndFacesKeepThetaInside) {
  const auto box = box4();
  std::mt19937_64 rng(31);
  std::normal_distribution<double> n(0, 10);
  for (int trial = 0; trial < 500; ++trial) {
    const ParamMat gamma = random_spd(rng, 4);
    ParamVec zeta(4);
    for (int i = 0; i < 4; ++i) zeta[i] = n(rng);
    // Interior point: untouched.
    const ParamVec mid = (0.5 * (box.lo + box.hi)).eval();
    EXPECT_LT((control::project(box, mid, gamma, zeta) - zeta).norm(), 1e-12);
    // A point on a random set of faces (edges and corners included).
    ParamVec th = mid;
    for (int i = 0; i < 4; ++i) {
      const int r = static_cast<int>(rng() % 3);
      th[i] = r == 0 ? box.lo[i] : (r == 1 ? box.hi[i] : th[i]);
    }
    const ParamVec v = control::project(box, th, gamma, zeta);
    for (int i = 0; i < 4; ++i) {
      if (th[i] >= box.hi[i]) {
        EXPECT_LE(v[i], 1e-9 * (1 + std::abs(zeta[i]))) << "upper face " << i;
      }
      if (th[i] <= box.lo[i]) {
        EXPECT_GE(v[i], -1e-9 * (1 + std::abs(zeta[i]))) << "lower face " << i;
      }
    }
    // The projection's inequality (property P2 of Eq. 14): for any theta in Omega,
    // (th_hat - theta)^T (Gamma^-1 Proj(Gamma tau) - tau) <= 0.
    const ParamVec tau = gamma.ldlt().solve(zeta);
    const ParamVec pr = gamma.ldlt().solve(v) - tau;
    for (int k = 0; k < 20; ++k) {
      ParamVec theta(4);
      for (int i = 0; i < 4; ++i) theta[i] = std::uniform_real_distribution<double>(box.lo[i], box.hi[i])(rng);
      EXPECT_LE((th - theta).dot(pr), 1e-8 * (1 + zeta.norm() * (box.hi - box.lo).norm()));
    }
  }
}

TEST(RateLimit, ScalesIntoTheWeightedBallAndKeepsDirection) {
  ParamVec rmax(4);
  rmax << 50, 500, 500, 500;
  ParamVec small(4), big(4);
  small << 1, 10, -10, 5;
  big << 400, 10, -10, 5;
  EXPECT_EQ(control::rate_limit(small, rmax), small);
  const ParamVec s = control::rate_limit(big, rmax);
  EXPECT_NEAR(s.cwiseQuotient(rmax).norm(), 1.0, 1e-12);
  EXPECT_NEAR(s.normalized().dot(big.normalized()), 1.0, 1e-12);
}

// y = phi^T theta* with persistently exciting random phi (p x 3 per sample).
struct Synthetic {
  std::mt19937_64 rng{41};
  ParamVec truth = (ParamVec(4) << 22.5, 3.0, -12.0, 7.0).finished();
  control::RegressionSample next(bool excited) {
    control::RegressionSample s;
    s.phi_f = control::Regressor::Zero(4, 3);
    std::normal_distribution<double> n(0, 1);
    if (excited) {
      for (int i = 0; i < 3; ++i) s.phi_f(0, i) = 5.0 * n(rng);
      for (int i = 0; i < 3; ++i) s.phi_f(1 + i, i) = -1.0 + 0.3 * n(rng);
    }
    s.y_f = s.phi_f.transpose() * truth;
    return s;
  }
};

control::EstimatorGains gains(const std::string& type) {
  control::EstimatorGains g;
  g.type = type;
  g.gamma0 = (ParamVec(4) << 10.0, 100.0, 100.0, 100.0).finished();
  g.forgetting_1_s = 0.1;
  g.nu = 0.0;
  return g;
}

TEST(Estimators, ConvergeWithExcitationStayBoundedWithout) {
  for (const char* type : {"ls", "gradient"}) {
    auto est = control::make_estimator(box4(1e3), gains(type), ParamVec::Zero(4), 1e-3);
    Synthetic syn;
    for (int k = 0; k < 20000; ++k) est->update(syn.next(true));
    // Noise-free and exciting. Gradient: exponential at rate ~Gamma phi phi^T = 250/s, so to
    // rounding (bound 1e-9 of |theta*|). LS: hyperbolic, |theta_tilde| ~ |theta_tilde_0| /
    // (1 + Gamma_0 lambda t) until the forgetting (0.1/s) takes over: measured 4.6e-3 after 20 s
    // (1.7e-4 of |theta*|); bound 1e-3.
    const double tol = std::string(type) == "ls" ? 1e-3 : 1e-9;
    EXPECT_LT((est->theta() - syn.truth).norm(), tol * syn.truth.norm()) << type << " " << est->theta().transpose();
    // Then no excitation for 100 s: estimates stay put and inside Omega; LS covariance stays <= Gamma_0.
    const ParamVec before = est->theta();
    for (int k = 0; k < 100000; ++k) est->update(syn.next(false));
    EXPECT_LT((est->theta() - before).norm(), 1e-9) << type;
    EXPECT_TRUE(box4().contains(est->theta()));
    const ParamVec g0 = gains(type).gamma0;
    for (int i = 0; i < 4; ++i) EXPECT_LE(est->gamma()(i, i), g0[i] * (1 + 1e-9)) << type << " " << i;
  }
}

TEST(Estimators, ProjectionHoldsAgainstADataSetPointingOutside) {
  auto est = control::make_estimator(box4(), gains("ls"), ParamVec::Zero(4), 1e-3);
  Synthetic syn;
  syn.truth[0] = 80.0;  // beyond the 50 kg bound
  for (int k = 0; k < 5000; ++k) {
    est->update(syn.next(true));
    ASSERT_TRUE(box4().contains(est->theta()));
  }
  EXPECT_NEAR(est->theta()[0], 50.0, 1e-9);
}

// Eq. (12) on the real plant: with the true parameters the filtered regression balances.
TEST(PhysicalRegression, BalancesOnThePlantWithTrueParameters) {
  auto p = test::defaults();
  p.sensors.enabled = false;
  sim::Plant plant(p, Vec3(0.0, 0.3, -1.2), 22.5);
  const auto arm = control::make_nominal_arm(p.arm);
  control::PhysicalRegression reg(arm, 10, 8.0, 1.0, 1e-3, p.arm.actuators[0].cylinder.coulomb_velocity_m_s);
  ParamVec truth = ParamVec::Zero(10);
  truth[control::kPayload] = 22.5;
  for (int i = 0; i < 3; ++i) {
    truth[control::kFriction + i] = p.arm.actuators[i].cylinder.viscous_friction_n_s_m;
    truth[control::kCoulomb + i] = p.arm.actuators[i].cylinder.coulomb_friction_n;
  }
  double worst = 0.0, scale = 0.0;
  for (int k = 0; k < 4000; ++k) {
    const double s = std::sin(2 * M_PI * 0.5 * k * 1e-3);
    plant.step_control_period(Vec3(0.4 * s, 0.2 * s, -0.2 * s));
    const auto& st = plant.truth().state;
    Vec3 f;
    for (int i = 0; i < 3; ++i) f[i] = arm.cylinders[i].area_cap_m2 * st.p1_pa[i] - arm.cylinders[i].area_rod_m2 * st.p2_pa[i];
    const auto& r = reg.update(st.q_rad, st.qd_rad_s, f);
    if (k > 1000) {  // after the filters' start-up
      worst = std::max(worst, (r.y_f - r.phi_f.transpose() * truth).cwiseAbs().maxCoeff());
      scale = std::max(scale, r.y_f.cwiseAbs().maxCoeff());
    }
  }
  // Residual from sampling the signals at 1 kHz: measured 0.06 % of the output; bound 0.6 %.
  std::cout << "regression residual " << worst << " N*m of " << scale << " N*m\n";
  EXPECT_LT(worst, 6e-3 * scale);
}

TEST(RobustTerm, MeetsBothConditionsOfEquation20) {
  std::mt19937_64 rng(51);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int trial = 0; trial < 100000; ++trial) {
    const double h = 1000 * std::abs(u(rng)) + 1e-3, eps = 100 * std::abs(u(rng)) + 1e-3;
    const double z2 = u(rng) * std::pow(10.0, 3 * u(rng));
    const double d = h * u(rng);  // any uncertainty with |d| <= h
    const double ts = control::robust_term_step1(h, z2, eps);
    EXPECT_LE(z2 * ts, 0.0);                    // condition ii: dissipative
    EXPECT_LE(z2 * (ts + d), eps * (1 + 1e-12));  // condition i: dominates the uncertainty
  }
}

// q_d', q_d'', q_d''' of a reference at t against central differences of the next lower one.
template <class At>
void expect_derivatives_match(const At& at, double t, const std::string& what) {
  const double h = 1e-5;
  const control::Reference a = at(t - h), b = at(t + h), c = at(t);
  // Central differences: error ~h^2 |q^(4)| ~ 1e-8; bound 1e-6 (relative to the scale).
  EXPECT_LT(((b.q - a.q) / (2 * h) - c.qd).norm(), 1e-6 * (1 + c.qd.norm())) << what << " t " << t;
  EXPECT_LT(((b.qd - a.qd) / (2 * h) - c.qdd).norm(), 1e-6 * (1 + c.qdd.norm())) << what << " t " << t;
  EXPECT_LT(((b.qdd - a.qdd) / (2 * h) - c.qddd).norm(), 1e-5 * (1 + c.qddd.norm())) << what << " t " << t;
}

TEST(Trajectory, DerivativesMatchFiniteDifferences) {
  control::TrajectorySpec p2p;
  p2p.joints[0] = {true, 0.0, 0.4, 0.0};
  p2p.joints[1] = {false, 0.3, 0.0, 0.0};
  p2p.joints[2] = {true, -1.2, 0.2, 0.0};
  control::TrajectorySpec sine = p2p;
  sine.shape = "sine";
  sine.joints[2].phase_deg = 30.0;
  for (const auto& spec : {p2p, sine}) {
    const double T = control::natural_duration_s(spec);
    for (double t = 0.013; t < T; t += 0.0917) {
      expect_derivatives_match([&](double tt) { return control::evaluate(spec, tt); }, t, spec.shape);
    }
    // Starts at rest on the start of the motion.
    const auto r0 = control::evaluate(spec, 0.0);
    EXPECT_LT(r0.qd.norm() + r0.qdd.norm(), 1e-12);
  }
  EXPECT_NEAR(control::evaluate(p2p, 0.0).q[0], -0.4, 1e-15);
  EXPECT_NEAR(control::evaluate(p2p, 3.0).q[0], 0.4, 1e-15);  // dwell 1 s, move 2 s
}

TEST(Trajectory, LiveChangeBlendsInKeepingTheReferenceC3) {
  // Swing 0.4 rad point-to-point; at 4.3 s (mid-move) change to a 0.2 rad sine, and at 5.1 s
  // (inside that blend) to a 0.1 rad point-to-point: the reference and its first three
  // derivatives stay continuous, the derivatives stay consistent, and after the last blend the
  // reference is the new trajectory from its own origin.
  control::TrajectorySpec a;
  a.joints[0] = {true, 0.0, 0.4, 0.0};
  a.joints[1] = {false, 0.3, 0.0, 0.0};
  a.joints[2] = {false, -1.2, 0.0, 0.0};
  control::TrajectorySpec b = a;
  b.shape = "sine";
  b.joints[0].amplitude_rad = 0.2;
  b.ramp_s = 2.0;
  control::TrajectorySpec c = a;
  c.joints[0].amplitude_rad = 0.1;
  c.move_time_s = 1.5;
  control::ReferenceSchedule sched(a);
  const auto before = sched.at(4.3);
  sched.change(b, 4.3);
  const auto at = sched.at(4.3);
  EXPECT_LT((at.q - before.q).norm() + (at.qd - before.qd).norm() + (at.qdd - before.qdd).norm() +
                (at.qddd - before.qddd).norm(), 1e-12);
  sched.change(c, 5.1);
  for (double t = 4.31; t < 9.0; t += 0.0371)
    expect_derivatives_match([&](double tt) { return sched.at(tt); }, t, "schedule");
  // Continuity at both blend ends (a jump would show as a difference of O(1), not O(h)).
  for (double t : {5.1, 4.3 + 2.0, 5.1 + 1.5}) {  // c starts; b's blend ends inside c's; c's ends
    const auto m = sched.at(t - 1e-9), p = sched.at(t + 1e-9);
    EXPECT_LT((p.q - m.q).norm() + (p.qd - m.qd).norm() + (p.qdd - m.qdd).norm() + (p.qddd - m.qddd).norm(), 1e-5) << t;
  }
  for (double t = 6.7; t < 12.0; t += 0.25) {
    const auto r = sched.at(t), want = control::evaluate(c, t - 5.1);
    EXPECT_LT((r.q - want.q).norm() + (r.qddd - want.qddd).norm(), 1e-12) << t;
  }
  EXPECT_EQ(sched.current().joints[0].amplitude_rad, 0.1);
}

TEST(DesiredForce, AutomaticDerivativesMatchFiniteDifferences) {
  const auto e = run::load_experiment_file(std::string(HYDROARM_SOURCE_DIR) + "/experiments/arm3_diarc_ls.json");
  const auto arm = control::make_nominal_arm(test::defaults().arm);
  const auto box = run::parameter_box(e.parameters);
  std::mt19937_64 rng(61);
  for (int trial = 0; trial < 40; ++trial) {
    const Vec3 q = test::random_pose(rng, 0.1);
    const Vec3 qd = test::random_vec(rng, 0.5);
    ParamVec th(box.size());
    for (int j = 0; j < box.size(); ++j) th[j] = std::uniform_real_distribution<double>(box.lo[j], box.hi[j])(rng);
    const double t = std::uniform_real_distribution<double>(1.0, 20.0)(rng);
    const auto ref = control::evaluate(e.trajectory, t);
    const double vc = e.parameters.coulomb_velocity_m_s;
    const auto ad = control::desired_force_ad(arm, e.arc, box, vc, q, qd, th, ref);
    auto f = [&](const Vec3& qq, const Vec3& vv, const ParamVec& tt, double time) {
      return control::desired_force_value(arm, e.arc, box, vc, qq, vv, tt, control::evaluate(e.trajectory, time));
    };
    EXPECT_LT((ad.value_n - f(q, qd, th, t)).norm(), 1e-9 * (1 + ad.value_n.norm()));
    // Central differences with step h: error ~h^2 f''' plus rounding ~eps |P| / h. The
    // tanh terms are steep (slope up to kappa h^2 / eps2), so the tolerance is relative
    // to the derivative's scale: measured < 1e-5, bound 1e-4.
    for (int k = 0; k < 3; ++k) {
      const double h = 1e-6;
      Vec3 dq = Vec3::Zero(), dv = Vec3::Zero();
      dq[k] = h;
      dv[k] = h;
      const Vec3 fd_q = (f(q + dq, qd, th, t) - f(q - dq, qd, th, t)) / (2 * h);
      const Vec3 fd_qd = (f(q, qd + dv, th, t) - f(q, qd - dv, th, t)) / (2 * h);
      EXPECT_LT((ad.d_dq.col(k) - fd_q).norm(), 1e-4 * (1 + ad.d_dq.norm())) << "q" << k;
      EXPECT_LT((ad.d_dqd.col(k) - fd_qd).norm(), 1e-4 * (1 + ad.d_dqd.norm())) << "qd" << k;
    }
    for (int j = 0; j < box.size(); ++j) {
      const double h = 1e-6 * (box.hi[j] - box.lo[j]);
      ParamVec tp = th, tm = th;
      tp[j] += h;
      tm[j] -= h;
      const Vec3 fd = (f(q, qd, tp, t) - f(q, qd, tm, t)) / (2 * h);
      EXPECT_LT((ad.d_dtheta.col(j) - fd).norm(), 1e-4 * (1 + ad.d_dtheta.col(j).norm())) << "theta" << j;
    }
    const double h = 1e-6;
    const Vec3 fd_t = (f(q, qd, th, t + h) - f(q, qd, th, t - h)) / (2 * h);
    EXPECT_LT((ad.d_dt - fd_t).norm(), 1e-4 * (1 + ad.d_dt.norm())) << "t";
  }
}

}  // namespace
}  // namespace hydroarm
