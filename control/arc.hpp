#pragma once
// Adaptive robust controllers of the paper, one backstepping structure (Eq. 17-32):
//   DIARC  step 1 uses theta_hat from the indirect (physical-model) estimator; step 2 adapts
//          beta_hat directly (Eq. 32). The paper's integrated design.
//   IARC   as DIARC, but beta_hat = powers of theta_hat (no direct adaptation).
//   DARC   theta_hat adapted from the tracking error, tau = phi_2^T z2 (with projection), and
//          beta_hat adapted directly: the "direct" design the paper compares with.
//
// Step 1 (Eq. 17-20): z1 = q - q_d, qd_r = qd_d - k1 z1, z2 = qd - qd_r,
//   P_Ld  = (dx/dq)^-1 [M_hat qdd_r + C_hat qd_r + G_hat - T_n_hat + b_hat qd - K2 z2 + tau_s]
//   tau_s,i = -h_i tanh(kappa h_i z2_i / eps2_i),  kappa = 0.2785, h_i >= |(phi_2 theta_tilde)_i| + delta_T,i
//   (meets both conditions of Eq. 20: z2_i tau_s,i <= 0 and z2_i (tau_s,i + d_i) <= eps2_i for |d_i| <= h_i).
// Step 2 (Eq. 21-32): z3 = P_L - P_Ld with P_L = A1 P1 - A2 P2 [N] from measured pressures.
//   The calculable part of I dP_Ld/dt (Eq. 26) uses the exact partial derivatives of P_Ld with
//   respect to q, qd, theta_hat and t (in closed form, desired_force_analytic; the forward-mode AD
//   version desired_force_ad is the reference the tests compare with) and
//   I_hat qdd = -C_t_hat qd - G_t_hat + Mbar_hat (dx/dq) P_L + d_n_hat (Eq. 22): qdd is never measured.
//   Q_Lda = (A1^2/V1 + A2^2/V2) xd + (-(dx/dq) z2 + I dP_Ld/dt_hat - 1/2 dI_hat/dt z3 - I_hat K3 z3) / (I_hat beta_e)
//   (Eq. 27 with the design reference's correction of the 1/2 dI/dt term, and I_hat K3 in place
//   of the paper's I_c K3: see adaptive_load_flow).
//   Q_Lds,i = -(1/beta_e) h3_i tanh(kappa h3_i z3_i / eps3_i), h3 bounding |phi_3 beta_tilde + dP_Ld/dqd d_tilde| / I_c
//   (Eq. 30; h3 is a stated design bound, see robust_term_step2).
//   u_i = Q_Ld,i / (A1/V1 kq1 g3 + A2/V2 kq2 g4)  (Eq. 31), then |u| <= 1.
//   beta = [m, m^2, m^3, T_n, m T_n, m^2 T_n] (the over-parametrization of Eq. 22-26). Step 2 uses
//   beta_hat = beta(theta_hat) + delta_beta_hat, the step-1 estimate plus a direct correction
//   adapted by Eq. (32), delta_beta' = Proj(Gamma_beta phi_3^T z3): Yao's "fast dynamic
//   compensation" (see beta_hat for why).
// Each equation is a free function of control/arc_steps.hpp, with the design choices it embodies
// stated next to it; ArcController::update calls them in order.

#include <memory>
#include <string>

#include "control/controller.hpp"
#include "control/arc_steps.hpp"
#include "control/estimator.hpp"
#include "model/params.hpp"

namespace hydroarm::control {

struct ArcGains {
  Vec3 k1_1_s{30.0, 30.0, 30.0};
  Vec3 k2_nm_s_rad{2000.0, 1000.0, 500.0};
  Vec3 k3_1_s{100.0, 100.0, 100.0};
  Vec3 eps2_nm_rad_s{20.0, 20.0, 20.0};  // eps2 per joint (Eq. 20)
  Vec3 eps3_n2_s{1e6, 1e6, 1e6};         // eps3 / I_c per joint (Eq. 30)
  Vec3 h3_n_s{1e4, 1e4, 1e4};            // bound on |phi_3 beta_tilde + dP_Ld/dqd d_tilde| / I_c (stated, see below)
  Vec3 delta_t_nm{20.0, 20.0, 20.0};     // delta_T: bound on |T_tilde| (Eq. 11)
  bool robust = true;                    // false: P_Lds = Q_Lds = 0 (for studies only)
  double gamma_beta = 0.0;               // direct adaptation rate of beta, normalized by range^2 [1/s per (N*...)]
  double min_pressure_drop_pa = 1e5;     // floor on the valve pressure drops in Eq. 31
};

// How the law gets the partial derivatives of P_Ld (Eq. 23, 26): closed form (the default), or
// forward-mode AD over 17 directions (3 times slower; kept as the reference the tests compare with).
enum class PldDerivatives { analytic, automatic };

struct ArcConfig {
  std::string variant = "diarc";  // diarc | iarc | darc
  PldDerivatives derivatives = PldDerivatives::analytic;
  ArcGains gains;
  ParameterBox box;               // Omega_theta and rates
  ParamVec theta0;                // initial estimate
  EstimatorGains estimator;       // indirect estimator (DIARC, IARC); DARC uses gamma0 as its Gamma
  double filter_hz = 8.0;         // H_f of the regression (Eq. 12)
  double filter_zeta = 1.0;
  double coulomb_velocity_m_s = 1e-3;  // v_c of the Coulomb regressor tanh(xd / v_c)
  SafetyLimits safety;
};

// Throws std::invalid_argument naming the gain unless every gain is positive (delta_T >= 0).
void check_gains(const ArcGains& g);

// Intermediate signals of one update, for tests and telemetry.
struct ArcSignals {
  Vec3 z1, z2, z3;
  Vec3 p_ld_n;             // desired cylinder force
  Vec3 tau_s_nm;           // step-1 robust torque
  Vec3 h_nm;               // step-1 uncertainty bound
  Vec3 q_ld, q_lda, q_lds; // desired load flow terms [m^2/s]
  Eigen::Matrix3d dp_dq, dp_dqd;
  Vec3 dp_dt;
  Vec3 w0;               // dP_Ld/dq qd + dP_Ld/dtheta theta_hat' + dP_Ld/dt (Eq. 26)
  double i_hat = 0.0;    // I_hat (Eq. 26)
  Vec3 iqdd_hat;         // I_hat qdd (Eq. 22)
  Vec3 ipld_hat;         // calculable part of I dP_Ld/dt (Eq. 26)
};

class ArcController final : public Controller {
 public:
  ArcController(const model::ArmParams& arm, const ArcConfig& cfg, double ts_s);
  Vec3 update(const model::Measurement& m, const Reference& ref) override;
  ParamVec estimates() const override;
  std::string name() const override { return cfg_.variant; }
  const ArcSignals& signals() const { return sig_; }
  const BetaVec& beta() const { return beta_; }
  // Swaps the indirect estimator between ticks (keeps theta_hat); DIARC/IARC only.
  void set_estimator(const EstimatorGains& g);
  // Closed-form (default) or AD derivatives of P_Ld from the next update on (tests, benchmarks).
  void set_derivatives(PldDerivatives d) { cfg_.derivatives = d; }
  // New gains from the next update on (a live change; the estimates and filters carry over).
  void set_gains(const ArcGains& g);

 private:
  model::ArmParams params_;
  NominalArm arm_;
  ArcConfig cfg_;
  double ts_;
  PhysicalRegression regression_;
  std::unique_ptr<ParameterEstimator> estimator_;  // indirect (DIARC, IARC) or tracking-error (DARC)
  TrackingErrorEstimator* darc_ = nullptr;          // estimator_ of a DARC controller, else null
  BetaVec beta_ = BetaVec::Zero(), beta_rate_ = BetaVec::Zero();
  BetaVec dbeta_ = BetaVec::Zero();  // direct correction of Eq. (32)
  BetaBounds beta_bounds_;           // of the box, which is fixed at construction
  ArcSignals sig_{};
};

// P_Ld (Eq. 18, with the Eq. 20 robust term) and its exact partial derivatives by forward AD.
struct DesiredForce {
  Vec3 value_n;
  Eigen::Matrix3d d_dq, d_dqd;
  Eigen::Matrix<double, 3, Eigen::Dynamic, 0, 3, kMaxParams> d_dtheta;
  Vec3 d_dt;
  Vec3 tau_s_nm, h_nm;  // robust torque and its bound
};
DesiredForce desired_force_ad(const NominalArm& arm, const ArcGains& g, const ParameterBox& box, double coulomb_v_m_s,
                              const Vec3& q, const Vec3& qd, const ParamVec& theta, const Reference& ref);
// The same value and partial derivatives in closed form (the chain rule through Eq. 17-20, the
// inverse dynamics' partials of nominal_model.hpp): what ArcController uses by default. The value
// is the AD version's bit for bit (the same double operations); the derivatives agree to rounding.
DesiredForce desired_force_analytic(const NominalArm& arm, const ArcGains& g, const ParameterBox& box,
                                    double coulomb_v_m_s, const Vec3& q, const Vec3& qd, const ParamVec& theta,
                                    const Reference& ref);
// The same value in plain doubles (for finite-difference checks).
Vec3 desired_force_value(const NominalArm& arm, const ArcGains& g, const ParameterBox& box, double coulomb_v_m_s,
                         const Vec3& q, const Vec3& qd, const ParamVec& theta, const Reference& ref);

// Its fields in experiment files and PATCH /api/rig (keys with units, allowed ranges).
template <class V> void visit_fields(V& v, ArcGains& g) {
  v.optional("k1_1_s", [&](V& w) { w.vector("k1_1_s", g.k1_1_s, {1e-3, 1e4}, "1/s"); });
  v.optional("k2_nm_s_rad", [&](V& w) { w.vector("k2_nm_s_rad", g.k2_nm_s_rad, {1e-3, 1e7}, "N*m*s/rad"); });
  v.optional("k3_1_s", [&](V& w) { w.vector("k3_1_s", g.k3_1_s, {1e-3, 1e5}, "1/s"); });
  v.optional("eps2_nm_rad_s", [&](V& w) { w.vector("eps2_nm_rad_s", g.eps2_nm_rad_s, {1e-6, 1e9}, "N*m*rad/s"); });
  v.optional("eps3_n2_s", [&](V& w) { w.vector("eps3_n2_s", g.eps3_n2_s, {1e-6, 1e15}, "N^2/s"); });
  v.optional("h3_n_s", [&](V& w) { w.vector("h3_n_s", g.h3_n_s, {1e-6, 1e12}, "N/s"); });
  v.optional("delta_t_nm", [&](V& w) { w.vector("delta_t_nm", g.delta_t_nm, {0.0, 1e5}, "N*m"); });
  v.optional("robust", [&](V& w) { w.flag("robust", g.robust); });
  v.optional("gamma_beta", [&](V& w) { w.number("gamma_beta", g.gamma_beta, {0.0, 1e6}, ""); });
  v.optional("min_pressure_drop_pa", [&](V& w) { w.number("min_pressure_drop_pa", g.min_pressure_drop_pa, {1.0, 1e7}, "Pa"); });
}

}  // namespace hydroarm::control
