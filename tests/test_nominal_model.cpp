// Identities of the nominal model (paper Eq. 2-4): dM/dq against finite differences,
// Mdot - 2C skew for the c- and L-parts, Mdot = C + C^T, G against the potential energy of the
// plant's kinematics, adj(M) M = |M| I and the polynomial forms of |M| and adj(M).

#include <gtest/gtest.h>

#include <random>

#include <Eigen/Eigenvalues>

#include "control/nominal_model.hpp"
#include "model/arm_kinematics.hpp"
#include "test_support.hpp"

namespace hydroarm {
namespace {

using control::Mat3;
using control::Vec3;

class NominalModel : public ::testing::Test {
 protected:
  control::NominalArm arm = control::make_nominal_arm(test::defaults().arm);
  std::mt19937_64 rng{21};
};

TEST_F(NominalModel, InertiaDerivativesMatchFiniteDifferences) {
  for (int trial = 0; trial < 50; ++trial) {
    const Vec3 q = test::random_pose(rng);
    const auto s = control::inertia_split<double>(arm, q);
    for (int k = 0; k < 3; ++k) {
      const double h = 1e-6;
      Vec3 qp = q, qm = q;
      qp[k] += h;
      qm[k] -= h;
      const auto sp = control::inertia_split<double>(arm, qp), sm = control::inertia_split<double>(arm, qm);
      // Central differences: error ~h^2 |M'''| + eps |M| / h ~ 1e-9 kg m^2; bound 1e-7.
      EXPECT_LT((s.dmc_dq[k] - (sp.mc - sm.mc) / (2 * h)).norm(), 1e-7) << "k " << k;
      EXPECT_LT((s.dml_dq[k] - (sp.ml - sm.ml) / (2 * h)).norm(), 1e-7) << "k " << k;
    }
    // Symmetric and positive definite for any payload in range.
    for (double m_l : {0.0, 22.5, 50.0}) {
      const Mat3 m = s.mc + m_l * s.ml;
      EXPECT_LT((m - m.transpose()).norm(), 1e-14);
      EXPECT_GT(m.selfadjointView<Eigen::Lower>().eigenvalues().minCoeff(), 0.0);
    }
  }
}

TEST_F(NominalModel, MdotMinusTwoCIsSkewForBothParts) {
  for (int trial = 0; trial < 50; ++trial) {
    const Vec3 q = test::random_pose(rng);
    const Vec3 qd = test::random_vec(rng, 2.0);
    const auto d = control::dynamics_split<double>(arm, q, qd);
    // Mdot along the motion, by central differences of M(q + t qd) (independent of dM/dq).
    const double h = 1e-6;
    const auto sp = control::inertia_split<double>(arm, Vec3(q + h * qd));
    const auto sm = control::inertia_split<double>(arm, Vec3(q - h * qd));
    const Mat3 mcdot = (sp.mc - sm.mc) / (2 * h), mldot = (sp.ml - sm.ml) / (2 * h);
    // Tolerance from the finite difference of M: ~1e-9; bound 1e-7.
    const Mat3 nc = mcdot - 2 * d.cc, nl = mldot - 2 * d.cl;
    EXPECT_LT((nc + nc.transpose()).norm(), 1e-7);
    EXPECT_LT((nl + nl.transpose()).norm(), 1e-7);
    EXPECT_LT((mcdot - d.cc - d.cc.transpose()).norm(), 1e-7);
    EXPECT_LT((mldot - d.cl - d.cl.transpose()).norm(), 1e-7);
  }
}

TEST_F(NominalModel, GravityMatchesPotentialOfPlantKinematics) {
  const auto& p = test::defaults().arm;
  for (int trial = 0; trial < 50; ++trial) {
    const Vec3 q = test::random_pose(rng);
    const double m_l = std::uniform_real_distribution<double>(0.0, 50.0)(rng);
    Vec3 gc, gl;
    control::gravity_split<double>(arm, q, gc, gl);
    // sim's G is a central difference of V (h = 1e-6 rad, error ~1e-9 N m); bound 1e-6 N m.
    EXPECT_LT((gc + m_l * gl - model::gravity_torque_nm(p, q, m_l)).norm(), 1e-6);
  }
}

TEST_F(NominalModel, AdjugateAndDeterminantPolynomials) {
  for (int trial = 0; trial < 50; ++trial) {
    const Vec3 q = test::random_pose(rng);
    const auto s = control::inertia_split<double>(arm, q);
    const auto poly = control::inertia_polynomials<double>(s.mc, s.ml);
    for (double m_l : {0.0, 7.3, 22.5, 50.0}) {
      const Mat3 m = s.mc + m_l * s.ml;
      const double det = m.determinant();
      // Eq. (3): adj(M) M = |M| I; relative to |M| (rounding only: bound 1e-12).
      EXPECT_LT((poly.adj(m_l) * m - det * Mat3::Identity()).norm(), 1e-12 * std::abs(det) * 10);
      EXPECT_NEAR(poly.det(m_l), det, 1e-12 * std::abs(det));
      EXPECT_LT((poly.adj(m_l) - det * m.inverse()).norm(), 1e-10 * poly.adj(m_l).norm());
    }
    // Is3 = |ML|: the point mass alone has a rank-3 tip Jacobian away from singular poses.
    EXPECT_GT(poly.is[2], 0.0);
  }
}

TEST_F(NominalModel, CylinderJacobianIsTheMomentArm) {
  const Vec3 q{0.1, 0.3, -1.2};
  const Vec3 j = control::cylinder_jacobian<double>(arm, q);
  for (int i = 0; i < 3; ++i) EXPECT_DOUBLE_EQ(j[i], model::cylinder_dx_dq(arm.cylinders[i], q[i]));
  // Design reference table: moment arms 0.109-0.150 (swing), 0.186-0.300 (boom), 0.135-0.250 (stick).
  EXPECT_GT(std::abs(j[0]), 0.109);
  EXPECT_LT(std::abs(j[0]), 0.1501);
}

}  // namespace
}  // namespace hydroarm
