#pragma once
// The steps of the adaptive robust law (paper Eq. 14-32) as free functions, one per equation,
// in the order ArcController::update calls them (control/arc.hpp for the overview):
//   step 1   tracking_errors (Eq. 17), robust_term_step1 (Eq. 20, inside desired_force_ad),
//            DARC only: tracking_error_adaptation_function (Eq. 16, tau = phi_2^T z2) and
//            tracking_error_adaptation (Eq. 14-15, control/estimator.hpp);
//   step 2   measured_load_force (Eq. 21), inertia_polynomial_rates and ct_gt_polynomials
//            (Eq. 22-23), beta_hat (Eq. 32's estimate), inertia_estimate (Eq. 26-27),
//            inertia_times_qdd (Eq. 22), desired_force_rate (Eq. 26), chamber_volumes and
//            adaptive_load_flow (Eq. 27), phi3 (Eq. 29), robust_load_flow (Eq. 30),
//            valve_inversion (Eq. 31), direct_adaptation (Eq. 32).
// Every function is pure (no state): its inputs are what the law has at that point of a tick.
// The arithmetic is the law's, expression for expression (the samples of every shipped
// experiment are bit-for-bit those of the single-function law this replaced).

#include <array>
#include <cmath>

#include <Eigen/Core>

#include "control/controller.hpp"
#include "control/nominal_model.hpp"
#include "control/parameters.hpp"
#include "model/params.hpp"

namespace hydroarm::control {

struct ArcGains;
struct DesiredForce;

inline constexpr double kKappa = 0.2785;  // |x| - x tanh(x / e) <= kappa e
inline constexpr int kBeta = 12;
using BetaVec = Eigen::Matrix<double, kBeta, 1>;
using Phi3 = Eigen::Matrix<double, 3, kBeta>;

// ---- Step 1 -------------------------------------------------------------------------------

// Eq. (17): z1 = q - q_d, z2 = qd - qd_r with qd_r = qd_d - k1 z1.
struct TrackingErrors {
  Vec3 z1, z2;
};
TrackingErrors tracking_errors(const Vec3& q, const Vec3& qd, const Reference& ref, const Vec3& k1_1_s);

// Eq. (20) for one joint: tau_s = -h tanh(kappa h z2 / eps2). With h >= |(phi_2 theta_tilde)_i| +
// delta_T,i it meets both conditions: z2 tau_s <= 0 and z2 (tau_s + d) <= eps2 for |d| <= h.
// Templated: P_Ld (desired_force_ad) calls it with forward-AD scalars, the tests with doubles.
template <class T>
T robust_term_step1(const T& h, const T& z2, double eps2) {
  using std::tanh;
  return T(-h * tanh(kKappa * h * z2 / eps2));
}

// Eq. (16) for DARC: the tracking-error adaptation function tau = phi_2^T z2, phi_2 of Eq. (19)
// with the friction columns of parameters.hpp (p = 7, 10); the Coulomb column uses the desired
// velocity, as P_Ld does. p = number of parameters, vc = v_c of tanh(xd / v_c).
ParamVec tracking_error_adaptation_function(const NominalArm& arm, int p, double vc, const Vec3& k1_1_s,
                                            const Vec3& q, const Vec3& qd, const Reference& ref,
                                            const TrackingErrors& e);
// The same from the model at q already built (M, G split in m_L and dx/dq: an update's).
ParamVec tracking_error_adaptation_function(const InertiaSplit<double>& in, const Vec3& gc, const Vec3& gl,
                                            const Vec3& jac, int p, double vc, const Vec3& k1_1_s, const Vec3& qd,
                                            const Reference& ref, const TrackingErrors& e);

// ---- Step 2 -------------------------------------------------------------------------------

// Eq. (21): the measured load force P_L = A1 P1 - A2 P2 per cylinder [N]; z3 = P_L - P_Ld.
Vec3 measured_load_force(const NominalArm& arm, const Vec3& p1_pa, const Vec3& p2_pa);

// dI/dt along the motion (Eq. 24, 27: the 1/2 dI/dt z3 term): the directional derivative, in q
// along qd, of the coefficients of I = |M| = I_c + sum I_si m^i (forward AD in q).
struct InertiaRates {
  double ic_dot;
  std::array<double, 3> is_dot;
};
InertiaRates inertia_polynomial_rates(const NominalArm& arm, const Vec3& q, const Vec3& qd);
// The same from the joint trigonometry at q (an update's, computed once): the seeds of the forward
// AD in q along qd are formed from it with AD's own rules, so the rates are the same.
InertiaRates inertia_polynomial_rates(const NominalArm& arm, const JointTrig<double>& tr, const Vec3& qd);

// Eq. (22): C_t qd + G_t = Mbar (C qd + G) as a polynomial in m (ctg[0..3]) and
// Mbar = adj(M) as one (mbar[0..2] = Mbar_c, Mbar_1, Mbar_2).
struct ModelPolynomials {
  std::array<Vec3, 4> ctg;
  std::array<Mat3, 3> mbar;
};
ModelPolynomials ct_gt_polynomials(const DynamicsSplit<double>& d, const InertiaPolynomials<double>& poly,
                                   const Vec3& qd);

// beta = [m, m^2, m^3, T_n, m T_n, m^2 T_n] (the over-parametrization of Eq. 22-26).
BetaVec beta_from_theta(const ParamVec& theta);
// Box and rate limits of beta from theta's (m >= 0 is required by the loader).
struct BetaBounds {
  BetaVec lo, hi, rate;
};
BetaBounds beta_bounds(const ParameterBox& theta_box);

// Step 2's estimate: beta_hat = beta(theta_hat) + delta_beta_hat, the step-1 estimate (the
// physical-model one, or for DARC the tracking-error one) plus the direct correction of Eq. (32)
// (IARC has none), clamped into the beta box. Adapting beta alone from 0 (the literal reading)
// leaves step 2 with a wrong inertia for tens of seconds, and the model-based acceleration then
// speeds the force loop up by (K2 + k1 M)/M_hat, past the spool's bandwidth (measured: valve
// chatter, 12 mm errors): Yao's "fast dynamic compensation".
BetaVec beta_hat(const BetaVec& beta_theta, const BetaVec& delta_beta, const BetaBounds& bounds);

// Eq. (26)-(27): I_hat = I_c + sum I_si beta_i and dI_hat/dt (with beta_hat's rate).
struct InertiaEstimate {
  double i_hat, i_hat_dot;
};
InertiaEstimate inertia_estimate(const InertiaPolynomials<double>& poly, const InertiaRates& rates,
                                 const BetaVec& beta, const BetaVec& beta_rate);

// Eq. (22): I_hat qdd = -C_t_hat qd - G_t_hat + Mbar_hat (dx/dq) P_L + d_n_hat: qdd is never
// measured. The estimated friction torque is a known compensation in d_n (not re-parametrized),
// its Coulomb part with the desired velocity, as in P_Ld.
struct InertiaTimesQddInput {
  Vec3 jac;       // dx/dq
  Vec3 p_l;       // measured load force [N]
  Vec3 qd, qd_des;
  ParamVec theta;  // theta_hat of step 1 (its size selects the friction terms)
  double coulomb_v_m_s;
};
struct InertiaTimesQdd {
  Vec3 tau_pl;    // (dx/dq) P_L
  Vec3 iqdd_hat;  // I_hat qdd
};
InertiaTimesQdd inertia_times_qdd(const ModelPolynomials& mp, const BetaVec& beta, const InertiaTimesQddInput& in);

// Eq. (26), the calculable part of I dP_Ld/dt:
//   I_hat (dP_Ld/dq qd + dP_Ld/dtheta theta_hat' + dP_Ld/dt) + dP_Ld/dqd (I_hat qdd)
// with the exact partial derivatives of P_Ld (desired_force_analytic or _ad). w0 is the bracket,
// dP_Ld/dt without the acceleration term.
struct DesiredForceRate {
  Vec3 w0;
  Vec3 ipld_hat;
};
DesiredForceRate desired_force_rate(const DesiredForce& pd, const Vec3& qd, const ParamVec& theta_rate, double i_hat,
                                    const Vec3& iqdd_hat);

// The chamber volumes V1, V2 (as the plant's, with the floor V_min) and
// cv = A1^2/V1 + A2^2/V2 (Eq. 23, 27).
struct JointChamberVolumes {
  Vec3 v1_m3, v2_m3, cv;
};
JointChamberVolumes joint_chamber_volumes(const NominalArm& arm, const model::ArmParams& params, const Vec3& q);
// The same from the cylinder displacements already computed (JointKinematics::x_m).
JointChamberVolumes joint_chamber_volumes_at(const NominalArm& arm, const model::ArmParams& params, const Vec3& x_m);

// Eq. (27): Q_Lda = (A1^2/V1 + A2^2/V2) xd + (-(dx/dq) z2 + I dP_Ld/dt_hat - 1/2 dI_hat/dt z3 - I_hat K3 z3) / (I_hat beta_e)
// (with the design reference's correction of the 1/2 dI/dt term, and I_hat K3 in place
// of the paper's I_c K3: the closed loop then has -z3^T I K3 z3 <= -z3^T I_c K3 z3, so Theorem 1's
// bound (33) holds unchanged, while K3 becomes the force loop's rate whatever the payload; with
// I_c K3 the rate is K3 I_c/I_hat, which varies 130x between 0 and 50 kg on this arm.)
struct AdaptiveFlowInput {
  Vec3 cv, jac, qd, z2, z3;
  Vec3 ipld_hat;  // Eq. (26)
  Vec3 k3_1_s;
  double i_hat, i_hat_dot, beta_e;
};
Vec3 adaptive_load_flow(const AdaptiveFlowInput& in);

// Eq. (29): phi_3, the beta-linear part of the z3 dynamics, derived column by column:
//   columns 0..2  I_si w + dP_Ld/dqd (C_ti qd + G_ti - Mbar_i (dx/dq) P_L) + 1/2 dI_si/dt z3  (no Mbar_3)
//   columns 3..11 -dP_Ld/dqd Mbar_c, -dP_Ld/dqd Mbar_1, -dP_Ld/dqd Mbar_2
// with w = beta_e (Q_Lda - Cv xd) - w0 without Q_Lda's feedback part -K3 z3: that part gives
// phi_3 a term -I_si K3 z3 and tau_beta a term -I_si K3 z3^2 of one sign, which sensor noise
// in z3 turns into a steady drift of beta_hat.
struct Phi3Input {
  Vec3 q_lda, cv, jac, qd, z3, w0, k3_1_s, tau_pl;
  Eigen::Matrix3d dp_dqd;
  double beta_e;
};
Phi3 phi3(const Phi3Input& in, const InertiaPolynomials<double>& poly, const InertiaRates& rates,
          const ModelPolynomials& mp);

// Eq. (30) for one joint: Q_Lds = -(1/beta_e) h3 tanh(kappa h3 z3 / eps3), h3 bounding
// |phi_3 beta_tilde + dP_Ld/dqd d_tilde| / I_c (per unit I_c, as eps3). It meets both conditions:
// z3 beta_e Q_Lds <= 0 and z3 (beta_e Q_Lds + d) <= eps3 for |d| <= h3.
// h3 is a stated design bound: computed over the box hull of beta it is ~1e9 N/s, five orders
// of magnitude beyond the valve's authority (the over-parametrization inflates it).
double robust_term_step2(double h3, double z3, double eps3, double beta_e);
// Eq. (30) for the three joints (zero when g.robust is false).
Vec3 robust_load_flow(const ArcGains& g, const Vec3& z3, double beta_e);

// Eq. (31): u = Q_Ld / (A1/V1 kq1 g3 + A2/V2 kq2 g4), the load-flow map inverted with the measured
// pressures, g3, g4 the square roots of the metering edges' pressure drops for sign(Q_Ld)
// (floored at dmin), then the spool limit |u| <= 1. The load flow is Q_L = A1/V1 Q1 + A2/V2 Q2.
struct ValveInversionInput {
  double q_ld;                  // desired load flow Q_Ld [m^2/s]
  double p1_pa, p2_pa;          // measured chamber pressures
  double supply_pa, tank_pa;
  double a1_m2, a2_m2, v1_m3, v2_m3;
  double kq1, kq2;              // m^3/(s*sqrt(Pa)) per metering edge at |u| = 1
  double min_pressure_drop_pa;  // dmin
};
double valve_inversion(const ValveInversionInput& in);

// Eq. (32): the direct correction delta_beta' = Proj(Gamma_beta phi_3^T z3) (DIARC, DARC),
// Gamma_beta = gamma_beta diag(range^2) (normalized), with the total beta_hat kept in its box
// (Gamma_beta is diagonal, so Eq. 14 reduces to dropping outward components at active faces)
// and the rate limit of Eq. (15); one Euler step of Ts, then delta_beta is clamped so that
// beta(theta_hat) + delta_beta stays in the box.
struct DirectAdaptationInput {
  Phi3 phi3;
  Vec3 z3;
  BetaVec beta;        // beta_hat of this tick
  BetaVec beta_theta;  // beta(theta_hat)
  BetaVec delta_beta;  // the correction before this tick
  double gamma_beta, ts_s;
};
struct DirectAdaptation {
  BetaVec rate;        // delta_beta' (and beta_hat's rate for dI_hat/dt of the next tick)
  BetaVec delta_beta;  // after the step
};
DirectAdaptation direct_adaptation(const DirectAdaptationInput& in, const BetaBounds& bounds);

}  // namespace hydroarm::control
