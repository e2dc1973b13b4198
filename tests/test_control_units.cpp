// The controllers' parts checked against the plant and the closed loop (so this binary links
// sim/ and run/; the controller-only tests are in test_control_law.cpp): the physical-model
// regression on the real plant (Eq. 12), the automatic derivatives of P_Ld (Eq. 23, 26) against
// finite differences on a shipped experiment, the valve inversion undone by the plant's flow map,
// dP_Ld/dt along the closed loop, and the law calling the tested robust terms.

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <random>

#include "control/arc.hpp"
#include "control/arc_steps.hpp"
#include "control/estimator.hpp"
#include "control/trajectory.hpp"
#include "model/hydraulics.hpp"
#include "run/closed_loop.hpp"
#include "run/experiment.hpp"
#include "sim/plant.hpp"
#include "test_support.hpp"

namespace hydroarm {
namespace {

using control::ParamMat;
using control::ParamVec;
using control::Vec3;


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

// ---- The steps of the ARC law (control/arc_steps.hpp) ------------------------------------

run::Experiment load_shipped(const std::string& name) {
  return run::load_experiment_file(std::string(HYDROARM_SOURCE_DIR) + "/experiments/" + name);
}

// Eq. (31) undone by the plant's own flow map: u from valve_inversion, then the load flow the
// plant meters at xv = u (model::actuator_flows, Q_L = A1/V1 Q1 + A2/V2 Q2 as the controller
// defines it) gives Q_Ld back. The plant meters kq xv f(dp) with the regularized root
// f(dp) = dp / (dp^2 + p_cr^2)^(1/4) = sqrt(dp) (1 + (p_cr/dp)^2)^(-1/4), the law inverts
// kq sqrt(max(dp, dmin)); with every drop above dmin the plant's flow is the desired one times
// 1 - (weighted mean of eps_e), eps_e = 1 - (1 + (p_cr/dp_e)^2)^(-1/4) ~ (p_cr/dp_e)^2 / 4 per edge.
// Here p_cr = 50 kPa and the drops are >= 2 MPa, so eps_e <= 1.6e-4: the ratio is checked to lie
// between 1 - max eps_e and 1 - min eps_e (plus 1e-12 for rounding), i.e. the only difference is
// the plant's laminar regularization, and the plant always meters slightly less.
TEST(ArcSteps, ValveInversionIsUndoneByThePlantsFlowMap) {
  const auto& p = test::defaults();
  const auto arm = control::make_nominal_arm(p.arm);
  const auto& h = p.arm.hydraulics;
  const double pcr = h.orifice_transition_pa, dmin = 1e5;
  ASSERT_LT(pcr, 1e5);
  std::mt19937_64 rng(71);
  std::uniform_real_distribution<double> pres(2.1e6, 4.9e6), frac(0.05, 0.95), pick(0.0, 1.0);
  const auto eps_of = [&](double dp) { return 1.0 - std::pow(1.0 + (pcr / dp) * (pcr / dp), -0.25); };
  double worst_eps = 0.0;
  int forward = 0, reverse = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    const Vec3 q = test::random_pose(rng, 0.1);
    const auto vol = control::joint_chamber_volumes(arm, p.arm, q);
    const int i = trial % 3;
    const auto m = model::make_actuator_model(p.arm.actuators[i]);
    const double p1 = pres(rng), p2 = pres(rng);
    const double sign = pick(rng) < 0.5 ? -1.0 : 1.0;
    // The authority at these pressures: the gain of Eq. (31) at |u| = 1.
    control::ValveInversionInput in{sign, p1, p2, h.supply_pressure_pa, h.tank_pressure_pa, arm.cylinders[i].area_cap_m2,
                                    arm.cylinders[i].area_rod_m2, vol.v1_m3[i], vol.v2_m3[i], m.kq1, m.kq2, dmin};
    const double dp1 = sign > 0 ? h.supply_pressure_pa - p1 : p1 - h.tank_pressure_pa;
    const double dp2 = sign > 0 ? p2 - h.tank_pressure_pa : h.supply_pressure_pa - p2;
    const double authority = in.a1_m2 / in.v1_m3 * m.kq1 * std::sqrt(dp1) + in.a2_m2 / in.v2_m3 * m.kq2 * std::sqrt(dp2);
    in.q_ld = sign * frac(rng) * authority;
    const double u = control::valve_inversion(in);
    ASSERT_LT(std::abs(u), 1.0);
    ASSERT_EQ(u > 0, in.q_ld > 0);
    (u > 0 ? forward : reverse)++;
    const model::ActuatorState st{p1, p2, u, 0.0};
    const auto f = model::actuator_flows(m, h, st);
    const double ql_plant = in.a1_m2 / in.v1_m3 * f.q1_in + in.a2_m2 / in.v2_m3 * f.q2_out;
    const double ratio = ql_plant / in.q_ld;
    const double e_hi = std::max(eps_of(dp1), eps_of(dp2)), e_lo = std::min(eps_of(dp1), eps_of(dp2));
    worst_eps = std::max(worst_eps, e_hi);
    EXPECT_GE(ratio, 1.0 - e_hi - 1e-12) << trial;
    EXPECT_LE(ratio, 1.0 - e_lo + 1e-12) << trial;
  }
  EXPECT_LT(worst_eps, 1.6e-4);
  EXPECT_GT(forward, 500);
  EXPECT_GT(reverse, 500);
  // Beyond the authority the spool limit holds.
  control::ValveInversionInput big{1.0, 3e6, 3e6, h.supply_pressure_pa, h.tank_pressure_pa, arm.cylinders[0].area_cap_m2,
                                   arm.cylinders[0].area_rod_m2, 1e-3, 1e-3, 1e-7, 1e-7, dmin};
  EXPECT_EQ(control::valve_inversion(big), 1.0);
  big.q_ld = -1.0;
  EXPECT_EQ(control::valve_inversion(big), -1.0);
}

// Eq. (26) along a real closed loop: the AD terms of dP_Ld/dt with the plant's acceleration,
//   w0 + dP_Ld/dqd qdd,  w0 = dP_Ld/dq qd + dP_Ld/dtheta theta_hat' + dP_Ld/dt (desired_force_rate),
// against the central difference (P_Ld[k+1] - P_Ld[k-1]) / (2 Ts) of the P_Ld the law computed.
// swing_diarc_ls without sensor noise (the law sees the plant's q, qd), during the first move
// (t = 1.2-2.8 s, theta_hat adapting fast); qdd is the central difference of the plant's qd.
// The plant integrates with ODE's semi-implicit Euler (q advances with the velocity at the end of
// each rigid-body step h_r = 0.25 ms), so the sampled q moves at qd + qdd h_r/2, not at the
// sampled qd: the identity holds with dq/dt of the samples in the dP_Ld/dq term. Measured, with
// max |dP_Ld/dt| = 2.4e3 N/s (its terms reach 3.9e5 N/s and cancel):
//   identity (dq/dt of the samples)            0.46 % of max |dP_Ld/dt|   bound 1.5 %
//   the law's w0 (sampled qd)                  3.8 %                       bound 6 %
//   the law's w0 + dP_Ld/dq qdd h_r/2          0.47 %                      bound 1.5 %
// (the rest: central-difference truncation and theta_hat' seen as the mean of two ticks' rates).
// A wrong or missing term is far larger: without dP_Ld/dt the residual is 3.9e5 N/s, without
// the qdd term 4.1e4 N/s (both checked to exceed 10x the max). The law's own estimate, with
// Eq. 22's I_hat qdd for the true one, is printed, not bounded (7.8e3 N/s): it carries the model
// mismatch the robust term covers. Theta held fixed gives the same residuals (printed).
TEST(ArcSteps, DesiredForceRateMatchesTheClosedLoopFiniteDifference) {
  auto e = load_shipped("swing_diarc_ls.json");
  e.sensor_noise = false;
  e.duration_s = 3.0;
  run::ClosedLoop loop(e, "swing_diarc_ls.json (no noise)");
  auto* arc = dynamic_cast<control::ArcController*>(&loop.controller());
  ASSERT_NE(arc, nullptr);
  const double ts = loop.plant_params().integration.control_period_s;
  const auto arm = control::make_nominal_arm(loop.plant_params().arm);
  const auto box = run::parameter_box(e.parameters);
  const double vc = e.parameters.coulomb_velocity_m_s;
  // Per tick k: what the law saw (the plant's state at t_k, the reference, theta_hat before the
  // tick) and what it computed.
  std::vector<sim::PlantState> st;
  std::vector<control::Reference> refs;
  std::vector<ParamVec> th;
  std::vector<control::ArcSignals> sig;
  while (!loop.finished()) {
    st.push_back(loop.sample().truth->state);
    refs.push_back(loop.sample().ref);
    th.push_back(loop.sample().theta_hat);
    loop.step();
    sig.push_back(arc->signals());
  }
  ASSERT_EQ(loop.status(), "completed");
  double worst = 0.0, scale = 0.0, worst_est = 0.0, worst_no_t = 0.0, worst_no_qdd = 0.0;
  double worst_fixed = 0.0, scale_terms = 0.0, worst_motion = 0.0, worst_stagger = 0.0;
  int n = 0;
  for (std::size_t k = 1; k + 1 < sig.size(); ++k) {
    const double t = static_cast<double>(k) * ts;
    if (t < 1.2 || t > 2.8) continue;
    const auto& sg = sig[k];
    // The law's P_Ld is P_Ld of what it saw (the same function: exact).
    const auto pd = control::desired_force_ad(arm, e.arc, box, vc, st[k].q_rad, st[k].qd_rad_s, th[k], refs[k]);
    ASSERT_EQ(pd.value_n, sg.p_ld_n) << k;
    const Vec3 fd = (sig[k + 1].p_ld_n - sig[k - 1].p_ld_n) / (2 * ts);
    const Vec3 qdd = (st[k + 1].qd_rad_s - st[k - 1].qd_rad_s) / (2 * ts);
    const Vec3 chain = sg.w0 + sg.dp_dqd * qdd;
    scale = std::max(scale, fd.cwiseAbs().maxCoeff());
    worst = std::max(worst, (chain - fd).cwiseAbs().maxCoeff());
    worst_est = std::max(worst_est, (sg.ipld_hat / sg.i_hat - fd).cwiseAbs().maxCoeff());
    worst_no_t = std::max(worst_no_t, (chain - sg.dp_dt - fd).cwiseAbs().maxCoeff());
    worst_no_qdd = std::max(worst_no_qdd, (sg.w0 - fd).cwiseAbs().maxCoeff());
    // theta_hat held at th[k]: the partial derivatives in q, qd, t alone along the motion.
    const auto p_at = [&](std::size_t j) {
      return control::desired_force_value(arm, e.arc, box, vc, st[j].q_rad, st[j].qd_rad_s, th[k], refs[j]);
    };
    const Vec3 fd_fixed = (p_at(k + 1) - p_at(k - 1)) / (2 * ts);
    const Vec3 chain_fixed = sg.dp_dq * st[k].qd_rad_s + sg.dp_dqd * qdd + sg.dp_dt;
    worst_fixed = std::max(worst_fixed, (chain_fixed - fd_fixed).cwiseAbs().maxCoeff());
    scale_terms = std::max(scale_terms, sg.dp_dt.cwiseAbs().maxCoeff());
    const Vec3 qdot = (st[k + 1].q_rad - st[k - 1].q_rad) / (2 * ts);
    const Vec3 chain_motion = chain + sg.dp_dq * (qdot - st[k].qd_rad_s);
    const Vec3 stagger = sg.dp_dq * qdd * (0.5 * loop.plant_params().integration.rigid_body_step_s);
    worst_motion = std::max(worst_motion, (chain_motion - fd).cwiseAbs().maxCoeff());
    worst_stagger = std::max(worst_stagger, (chain + stagger - fd).cwiseAbs().maxCoeff());
    ++n;
  }
  ASSERT_GT(n, 1000);
  std::cout << "dP_Ld/dt: max " << scale << " N/s; residual of the law's w0 " << worst << ", with dq/dt of the samples "
            << worst_motion << ", with the stagger " << worst_stagger << ", theta held " << worst_fixed
            << " (terms up to " << scale_terms << "); with Eq. 22's I_hat qdd " << worst_est << "; without dP_Ld/dt "
            << worst_no_t << ", without the qdd term " << worst_no_qdd << "\n";
  EXPECT_LT(worst_motion, 1.5e-2 * scale);
  EXPECT_LT(worst_stagger, 1.5e-2 * scale);
  EXPECT_LT(worst, 6e-2 * scale);
  EXPECT_GT(worst_no_t, 10 * scale);
  EXPECT_GT(worst_no_qdd, 10 * scale);
}

// The step-1 robust term the law uses is the one the Eq. 20 test exercises: P_Ld's tau_s equals
// robust_term_step1 of its own h and z2 (the same operations on the same doubles: exact).
TEST(ArcSteps, TheLawUsesTheTestedRobustTerms) {
  const auto e = load_shipped("arm3_diarc_ls.json");
  const auto& pp = test::defaults();
  const auto arm = control::make_nominal_arm(pp.arm);
  const auto box = run::parameter_box(e.parameters);
  std::mt19937_64 rng(81);
  for (int trial = 0; trial < 20; ++trial) {
    const Vec3 q = test::random_pose(rng, 0.1);
    const Vec3 qd = test::random_vec(rng, 0.5);
    const ParamVec th = run::initial_estimate(e.parameters);
    const auto ref = control::evaluate(e.trajectory, 1.0 + trial);
    const auto ad = control::desired_force_ad(arm, e.arc, box, e.parameters.coulomb_velocity_m_s, q, qd, th, ref);
    const auto err = control::tracking_errors(q, qd, ref, e.arc.k1_1_s);
    for (int i = 0; i < 3; ++i)
      EXPECT_EQ(ad.tau_s_nm[i], control::robust_term_step1(ad.h_nm[i], err.z2[i], e.arc.eps2_nm_rad_s[i])) << i;
  }
  // Step 2: the law's Q_Lds is robust_term_step2 of its z3.
  auto ctrl = run::make_controller(e, pp);
  auto& law = dynamic_cast<control::ArcController&>(*ctrl);
  const auto ref = control::evaluate(e.trajectory, 1.5);
  model::Measurement m;
  m.t_s = 1.5;
  m.q_rad = ref.q + Vec3(1e-3, -2e-3, 1e-3);
  m.qd_rad_s = ref.qd + Vec3(1e-2, -5e-3, 2e-3);
  m.p1_pa = Vec3(3.0e6, 4.0e6, 2.5e6);
  m.p2_pa = Vec3(2.0e6, 1.5e6, 3.0e6);
  for (int tick = 0; tick < 3; ++tick) {
    const Vec3 u = law.update(m, ref);
    const auto& sg = law.signals();
    ASSERT_GT(sg.z3.norm(), 0.0);
    for (int i = 0; i < 3; ++i) {
      EXPECT_EQ(sg.q_lds[i], control::robust_term_step2(e.arc.h3_n_s[i], sg.z3[i], e.arc.eps3_n2_s[i],
                                                         pp.arm.hydraulics.bulk_modulus_pa));
      EXPECT_EQ(sg.q_ld[i], sg.q_lda[i] + sg.q_lds[i]);
      EXPECT_LE(std::abs(u[i]), 1.0);
    }
  }
}

// DARC's adaptation function is tau = phi_2^T z2 = -(dtau_model/dtheta)^T z2, where the model
// torque of P_Ld is (dx/dq) P_Ld (P_Ld's robust term does not depend on theta): checked against
// the AD derivative dP_Ld/dtheta. Two computations of the same products: relative 1e-9.
TEST(ArcSteps, TrackingErrorAdaptationFunctionIsPhi2TransposeZ2) {
  const auto e = load_shipped("arm3_diarc_ls.json");
  const auto arm = control::make_nominal_arm(test::defaults().arm);
  const auto box = run::parameter_box(e.parameters);
  const double vc = e.parameters.coulomb_velocity_m_s;
  std::mt19937_64 rng(101);
  for (int trial = 0; trial < 40; ++trial) {
    const Vec3 q = test::random_pose(rng, 0.1);
    const Vec3 qd = test::random_vec(rng, 0.5);
    ParamVec th(box.size());
    for (int j = 0; j < box.size(); ++j) th[j] = std::uniform_real_distribution<double>(box.lo[j], box.hi[j])(rng);
    const auto ref = control::evaluate(e.trajectory, 2.0 + 0.37 * trial);
    const auto err = control::tracking_errors(q, qd, ref, e.arc.k1_1_s);
    const ParamVec tau = control::tracking_error_adaptation_function(arm, box.size(), vc, e.arc.k1_1_s, q, qd, ref, err);
    const auto ad = control::desired_force_ad(arm, e.arc, box, vc, q, qd, th, ref);
    const Vec3 jac = control::cylinder_jacobian<double>(arm, q);
    const Eigen::Matrix<double, 3, Eigen::Dynamic, 0, 3, control::kMaxParams> dtau = jac.asDiagonal() * ad.d_dtheta;
    ParamVec want = ParamVec::Zero(box.size());
    for (int j = 0; j < box.size(); ++j) want[j] = -dtau.col(j).dot(err.z2);
    EXPECT_LT((tau - want).norm(), 1e-9 * (1 + want.norm())) << trial;
  }
}

}  // namespace
}  // namespace hydroarm
