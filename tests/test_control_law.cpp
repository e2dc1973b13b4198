// The controllers' parts on their own, linked with control/ (and model/) only: no sim, no ODE
// (ctest test_control_law_links_without_ode). Projection (Eq. 14), rate limit (Eq. 15), the
// estimators on synthetic regressions, the step-1 robust term's two conditions (Eq. 20), trajectory
// derivatives, and the steps of the ARC law (control/arc_steps.hpp, Eq. 14-32) one by one: each
// test calls the function the law calls. The checks against the plant are in test_control_units.cpp.

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <random>

#include "control/arc.hpp"
#include "control/arc_steps.hpp"
#include "control/estimator.hpp"
#include "control/trajectory.hpp"
#include "model/hydraulics.hpp"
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

// Eq. (30)'s two conditions for robust_term_step2, in the units of beta_e Q_Lds (per unit I_c).
TEST(ArcSteps, RobustTermStep2MeetsBothConditionsOfEquation30) {
  std::mt19937_64 rng(91);
  std::uniform_real_distribution<double> u(-1, 1);
  const double beta_e = 1.4e9;
  for (int trial = 0; trial < 100000; ++trial) {
    const double h3 = 1e5 * std::abs(u(rng)) + 1e-3, eps3 = 1e7 * std::abs(u(rng)) + 1e-3;
    const double z3 = u(rng) * std::pow(10.0, 5 * u(rng));
    const double d = h3 * u(rng);
    const double qs = control::robust_term_step2(h3, z3, eps3, beta_e);
    EXPECT_LE(z3 * qs, 0.0);
    // kappa's bound holds with equality at the worst z3; 1e-12 relative for the division by beta_e.
    EXPECT_LE(z3 * (beta_e * qs + d), eps3 * (1 + 1e-12));
  }
  control::ArcGains g;
  g.robust = false;
  EXPECT_EQ(control::robust_load_flow(g, Vec3(1e3, -1e3, 5.0), beta_e), Vec3::Zero());
}

// Eq. (14)-(15) for DARC: interior and slow, one Euler step of Gamma tau; on a face with tau
// pointing out, that component is dropped and theta_hat stays in the box; any rate is limited.
TEST(ArcSteps, TrackingErrorAdaptationKeepsThetaInTheBox) {
  const auto box = box4();
  const ParamMat gamma = (ParamVec(4) << 10.0, 100.0, 100.0, 100.0).finished().asDiagonal();
  const ParamVec mid = (0.5 * (box.lo + box.hi)).eval();
  const ParamVec small = (ParamVec(4) << 0.1, 0.2, -0.3, 0.4).finished();
  const auto s = control::tracking_error_adaptation(box, gamma, mid, small, 1e-3);
  EXPECT_EQ(s.rate, ParamVec(gamma * small));
  EXPECT_EQ(s.theta, ParamVec(mid + 1e-3 * s.rate));
  std::mt19937_64 rng(111);
  std::normal_distribution<double> n(0, 100);
  for (int trial = 0; trial < 1000; ++trial) {
    ParamVec th = mid, tau(4);
    for (int i = 0; i < 4; ++i) {
      const int r = static_cast<int>(rng() % 3);
      th[i] = r == 0 ? box.lo[i] : (r == 1 ? box.hi[i] : th[i]);
      tau[i] = n(rng);
    }
    const auto st = control::tracking_error_adaptation(box, gamma, th, tau, 1e-3);
    EXPECT_TRUE(box.contains(st.theta)) << trial;
    for (int i = 0; i < 4; ++i) {
      if (th[i] >= box.hi[i]) {
        EXPECT_LE(st.rate[i], 0.0) << trial;
      }
      if (th[i] <= box.lo[i]) {
        EXPECT_GE(st.rate[i], 0.0) << trial;
      }
    }
    EXPECT_LE(st.rate.cwiseQuotient(box.rate_max).norm(), 1.0 + 1e-12);
  }
  // The estimator kind wraps the same step and refuses a regression sample.
  control::EstimatorGains g;
  g.gamma0 = (ParamVec(4) << 10.0, 100.0, 100.0, 100.0).finished();
  control::TrackingErrorEstimator est(box, g, mid, 1e-3);
  est.update_tracking(small);
  EXPECT_EQ(est.theta(), s.theta);
  EXPECT_EQ(est.theta_rate(), s.rate);
  control::RegressionSample rs;
  rs.phi_f = control::Regressor::Zero(4, 3);
  rs.y_f = Vec3::Zero();
  control::ParameterEstimator& base = est;
  EXPECT_THROW(base.update(rs), std::logic_error);
}

// Eq. (21): P_L = A1 P1 - A2 P2.
TEST(ArcSteps, MeasuredLoadForce) {
  const auto arm = control::make_nominal_arm(test::defaults().arm);
  const Vec3 p1(3e6, 2e6, 1e6), p2(1e6, 2e6, 3e6);
  const Vec3 pl = control::measured_load_force(arm, p1, p2);
  for (int i = 0; i < 3; ++i)
    EXPECT_EQ(pl[i], arm.cylinders[i].area_cap_m2 * p1[i] - arm.cylinders[i].area_rod_m2 * p2[i]);
}

// The beta box: beta(theta) of any theta in Omega lies in it; beta_hat clamps into it and leaves
// an inside value untouched (exactly).
TEST(ArcSteps, BetaHatStaysInTheBetaBox) {
  const auto box = box4();
  const auto bb = control::beta_bounds(box);
  std::mt19937_64 rng(121);
  for (int trial = 0; trial < 1000; ++trial) {
    ParamVec th(4);
    for (int j = 0; j < 4; ++j) th[j] = std::uniform_real_distribution<double>(box.lo[j], box.hi[j])(rng);
    const control::BetaVec b = control::beta_from_theta(th);
    EXPECT_TRUE((b.array() >= bb.lo.array()).all() && (b.array() <= bb.hi.array()).all()) << trial;
    EXPECT_EQ(control::beta_hat(b, control::BetaVec::Zero(), bb), b);
    control::BetaVec d;
    for (int j = 0; j < control::kBeta; ++j) d[j] = std::normal_distribution<double>(0, 2e5)(rng);
    const control::BetaVec c = control::beta_hat(b, d, bb);
    EXPECT_TRUE((c.array() >= bb.lo.array()).all() && (c.array() <= bb.hi.array()).all()) << trial;
    for (int j = 0; j < control::kBeta; ++j) {
      const double v = b[j] + d[j];
      if (v >= bb.lo[j] && v <= bb.hi[j]) {
        EXPECT_EQ(c[j], v);
      }
    }
  }
}

// The model polynomials (Eq. 22) and the inertia (Eq. 26) against the matrices they expand, at
// random poses and payloads; I_hat qdd against det(M) M^-1 (tau - C qd - G + T_n) with the same
// parameters (no friction, p = 4). Different association of the same sums: relative 1e-9.
// dI/dt against a central difference of det(M) along q + qd s (h = 1e-6: error ~h^2, 1e-6 rel).
TEST(ArcSteps, ModelPolynomialsInertiaAndIqddMatchTheMatrices) {
  const auto arm = control::make_nominal_arm(test::defaults().arm);
  std::mt19937_64 rng(131);
  for (int trial = 0; trial < 40; ++trial) {
    const Vec3 q = test::random_pose(rng, 0.1);
    const Vec3 qd = test::random_vec(rng, 0.5);
    const double mass = std::uniform_real_distribution<double>(0.0, 50.0)(rng);
    const Vec3 tn = test::random_vec(rng, 50.0);
    const Vec3 pl = test::random_vec(rng, 2e5);
    ParamVec th(4);
    th << mass, tn[0], tn[1], tn[2];
    const auto d = control::dynamics_split<double>(arm, q, qd);
    const auto poly = control::inertia_polynomials<double>(d.mc, d.ml);
    const auto rates = control::inertia_polynomial_rates(arm, q, qd);
    const auto mp = control::ct_gt_polynomials(d, poly, qd);
    const control::BetaVec beta = control::beta_from_theta(th);
    const control::Mat3 mm = d.mc + mass * d.ml;
    const control::Mat3 adj = control::adjugate3<double>(mm);
    const Vec3 ctg_true = adj * ((d.cc + mass * d.cl) * qd + d.gc + mass * d.gl);
    const Vec3 ctg_poly = mp.ctg[0] + mp.ctg[1] * mass + mp.ctg[2] * mass * mass + mp.ctg[3] * mass * mass * mass;
    EXPECT_LT((ctg_poly - ctg_true).norm(), 1e-9 * (1 + ctg_true.norm())) << trial;
    const auto ie = control::inertia_estimate(poly, rates, beta, control::BetaVec::Zero());
    const double det = mm.determinant();
    EXPECT_LT(std::abs(ie.i_hat - det), 1e-9 * std::abs(det)) << trial;
    const double hs = 1e-6;
    const auto det_at = [&](double s) {
      const auto ds = control::dynamics_split<double>(arm, Vec3(q + s * qd), qd);
      return (ds.mc + mass * ds.ml).determinant();
    };
    const double ddet = (det_at(hs) - det_at(-hs)) / (2 * hs);
    EXPECT_LT(std::abs(ie.i_hat_dot - ddet), 1e-6 * (std::abs(ddet) + std::abs(det))) << trial;
    const Vec3 jac = control::cylinder_jacobian<double>(arm, q);
    const auto iq = control::inertia_times_qdd(mp, beta, {jac, pl, qd, Vec3::Zero(), th, 1e-3});
    const Vec3 rhs = jac.cwiseProduct(pl) - (d.cc + mass * d.cl) * qd - (d.gc + mass * d.gl) + tn;
    const Vec3 want = det * mm.inverse() * rhs;
    EXPECT_LT((iq.iqdd_hat - want).norm(), 1e-9 * (1 + (adj * rhs).norm())) << trial;
  }
}

// Eq. (29): phi_3 is the beta-Jacobian of the beta-dependent part of the z3 dynamics,
//   G(beta) = I(beta) w - dP_Ld/dqd (I qdd)(beta) + 1/2 dI/dt(beta) z3
// built from inertia_estimate and inertia_times_qdd (p = 4, no friction compensation, which is
// held as known). G is affine in beta, so a difference with unit steps is exact up to rounding
// (relative 1e-7 of the scale of G and the column: large terms cancel in a column).
TEST(ArcSteps, Phi3IsTheBetaJacobianOfTheZ3Dynamics) {
  const auto arm = control::make_nominal_arm(test::defaults().arm);
  std::mt19937_64 rng(141);
  for (int trial = 0; trial < 20; ++trial) {
    const Vec3 q = test::random_pose(rng, 0.1);
    const Vec3 qd = test::random_vec(rng, 0.5);
    const Vec3 pl = test::random_vec(rng, 2e5);
    const auto d = control::dynamics_split<double>(arm, q, qd);
    const auto poly = control::inertia_polynomials<double>(d.mc, d.ml);
    const auto rates = control::inertia_polynomial_rates(arm, q, qd);
    const auto mp = control::ct_gt_polynomials(d, poly, qd);
    const Vec3 jac = control::cylinder_jacobian<double>(arm, q);
    control::Phi3Input in;
    in.q_lda = test::random_vec(rng, 1e-2);
    in.cv = test::random_vec(rng, 1.0).cwiseAbs();
    in.jac = jac;
    in.qd = qd;
    in.z3 = test::random_vec(rng, 1e3);
    in.w0 = test::random_vec(rng, 1e4);
    in.k3_1_s = Vec3(100, 100, 100);
    in.tau_pl = jac.cwiseProduct(pl);
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) in.dp_dqd(r, c) = 1e3 * std::uniform_real_distribution<double>(-1, 1)(rng);
    in.beta_e = 1.4e9;
    const control::Phi3 phi = control::phi3(in, poly, rates, mp);
    Vec3 w;
    for (int i = 0; i < 3; ++i)
      w[i] = in.beta_e * (in.q_lda[i] - in.cv[i] * jac[i] * qd[i]) + in.k3_1_s[i] * in.z3[i] - in.w0[i];
    const auto g_of = [&](const control::BetaVec& b) {
      const auto ie = control::inertia_estimate(poly, rates, b, control::BetaVec::Zero());
      ParamVec th = ParamVec::Zero(4);
      const auto iq = control::inertia_times_qdd(mp, b, {jac, pl, qd, Vec3::Zero(), th, 1e-3});
      return Vec3(ie.i_hat * w - in.dp_dqd * iq.iqdd_hat + 0.5 * (ie.i_hat_dot - rates.ic_dot) * in.z3);
    };
    const control::BetaVec b0 = control::BetaVec::Zero();
    const Vec3 g0 = g_of(b0);
    for (int j = 0; j < control::kBeta; ++j) {
      const Vec3 col = g_of(control::BetaVec::Unit(j)) - g0;
      EXPECT_LT((col - phi.col(j)).norm(), 1e-7 * (1 + col.norm() + g0.norm())) << trial << " col " << j;
    }
  }
}

// Eq. (27): with z2 = z3 = 0 the adaptive flow is the motion's flow plus I dP_Ld/dt / (I beta_e);
// the feedback terms enter with their signs (-1/2 dI/dt - I_hat K3) z3 / (I_hat beta_e).
TEST(ArcSteps, AdaptiveLoadFlowTerms) {
  control::AdaptiveFlowInput in{Vec3(2.0, 3.0, 4.0), Vec3(0.1, 0.12, -0.09), Vec3(0.2, -0.1, 0.3), Vec3::Zero(),
                                Vec3::Zero(), Vec3(1e5, -2e5, 3e5), Vec3(100, 100, 100), 50.0, 5.0, 1.4e9};
  const Vec3 a = control::adaptive_load_flow(in);
  for (int i = 0; i < 3; ++i)
    EXPECT_NEAR(a[i], in.cv[i] * in.jac[i] * in.qd[i] + in.ipld_hat[i] / (in.i_hat * in.beta_e), 1e-15);
  in.z3 = Vec3(1e4, -1e4, 2e4);
  const Vec3 b = control::adaptive_load_flow(in);
  for (int i = 0; i < 3; ++i)
    EXPECT_NEAR(b[i] - a[i], (-0.5 * in.i_hat_dot - in.i_hat * in.k3_1_s[i]) * in.z3[i] / (in.i_hat * in.beta_e), 1e-15);
}

// Eq. (32): interior and slow, delta_beta' = gamma_beta range^2 phi_3^T z3 exactly; at a face the
// outward component is dropped; the rate is limited; beta(theta) + delta_beta stays in the box.
TEST(ArcSteps, DirectAdaptationProjectsAndLimits) {
  const auto box = box4();
  const auto bb = control::beta_bounds(box);
  std::mt19937_64 rng(151);
  std::normal_distribution<double> n(0, 1);
  for (int trial = 0; trial < 500; ++trial) {
    control::DirectAdaptationInput in;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < control::kBeta; ++c) in.phi3(r, c) = n(rng);
    in.z3 = Vec3(n(rng), n(rng), n(rng));
    ParamVec th(4);
    for (int j = 0; j < 4; ++j) th[j] = std::uniform_real_distribution<double>(box.lo[j], box.hi[j])(rng);
    in.beta_theta = control::beta_from_theta(th);
    in.delta_beta = control::BetaVec::Zero();
    in.beta = in.beta_theta;
    // Put some components on a face.
    for (int j = 0; j < control::kBeta; ++j) {
      const int r = static_cast<int>(rng() % 4);
      if (r == 0) in.beta[j] = bb.lo[j];
      if (r == 1) in.beta[j] = bb.hi[j];
    }
    in.delta_beta = in.beta - in.beta_theta;
    in.gamma_beta = trial % 2 ? 1e-12 : 1e3;  // slow (no rate limit) and fast (limited)
    in.ts_s = 1e-3;
    const auto out = control::direct_adaptation(in, bb);
    const control::BetaVec range = bb.hi - bb.lo;
    const control::BetaVec tau_b = in.phi3.transpose() * in.z3;
    for (int j = 0; j < control::kBeta; ++j) {
      if (in.beta[j] >= bb.hi[j]) {
        EXPECT_LE(out.rate[j], 0.0);
      }
      if (in.beta[j] <= bb.lo[j]) {
        EXPECT_GE(out.rate[j], 0.0);
      }
      const bool face = in.beta[j] >= bb.hi[j] || in.beta[j] <= bb.lo[j];
      if (trial % 2 && !face) {
        EXPECT_EQ(out.rate[j], in.gamma_beta * range[j] * range[j] * tau_b[j]);
      }
    }
    EXPECT_LE(out.rate.cwiseQuotient(bb.rate).norm(), 1.0 + 1e-12);
    const control::BetaVec total = in.beta_theta + out.delta_beta;
    EXPECT_TRUE((total.array() >= bb.lo.array() - 1e-9 * (1 + range.array())).all() &&
                (total.array() <= bb.hi.array() + 1e-9 * (1 + range.array())).all())
        << trial;
  }
}

}  // namespace
}  // namespace hydroarm
