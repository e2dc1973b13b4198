// Cylinder kinematics x(q), dx/dq, d2x/dq2 against finite differences over the whole stroke,
// the joint range the stroke allows, and the arm's forward kinematics at known poses.

#include <gtest/gtest.h>

#include <cmath>

#include "model/arm_kinematics.hpp"
#include "model/cylinder_geometry.hpp"
#include "test_support.hpp"

namespace hydroarm {
namespace {

TEST(CylinderGeometry, DerivativesMatchFiniteDifferencesOverTheStroke) {
  for (int i = 0; i < model::kJoints; ++i) {
    const auto g = model::make_cylinder_geometry(test::defaults().arm.actuators[i].cylinder);
    const auto r = model::joint_range(g);
    for (int k = 0; k <= 200; ++k) {
      const double q = r.lo_rad + (r.hi_rad - r.lo_rad) * k / 200.0;
      // Central differences, h = 1e-5 rad: truncation ~h^2 * x''' ~ 1e-11 m/rad, rounding
      // ~eps * x / h ~ 1e-11; bound 1e-8.
      const double h = 1e-5;
      const double fd1 = (model::cylinder_x(g, q + h) - model::cylinder_x(g, q - h)) / (2 * h);
      const double fd2 = (model::cylinder_dx_dq(g, q + h) - model::cylinder_dx_dq(g, q - h)) / (2 * h);
      EXPECT_NEAR(model::cylinder_dx_dq(g, q), fd1, 1e-8) << "joint " << i << " q " << q;
      EXPECT_NEAR(model::cylinder_d2x_dq2(g, q), fd2, 1e-8) << "joint " << i << " q " << q;
      // The moment arm never vanishes inside the stroke (phi stays inside (0, pi)).
      EXPECT_GT(std::abs(model::cylinder_dx_dq(g, q)), 0.05) << "joint " << i;
    }
  }
}

TEST(CylinderGeometry, RangeEndsAreTheStrokeEnds) {
  for (int i = 0; i < model::kJoints; ++i) {
    const auto& c = test::defaults().arm.actuators[i].cylinder;
    const auto g = model::make_cylinder_geometry(c);
    const auto r = model::joint_range(g);
    const double x_lo = model::cylinder_x(g, r.lo_rad), x_hi = model::cylinder_x(g, r.hi_rad);
    EXPECT_NEAR(std::min(x_lo, x_hi), 0.0, 1e-12);
    EXPECT_NEAR(std::max(x_lo, x_hi), c.stroke_m, 1e-12);
    // Areas from bore and rod (design reference table: A1, A2 to 4 digits).
    EXPECT_NEAR(g.area_cap_m2, std::numbers::pi * c.bore_m * c.bore_m / 4, 1e-15);
  }
  const auto swing = model::make_cylinder_geometry(test::defaults().arm.actuators[0].cylinder);
  EXPECT_NEAR(swing.area_cap_m2, 2.027e-3, 1e-6);
  EXPECT_NEAR(swing.area_rod_m2, 1.520e-3, 1e-6);
  // Pin angle at full stroke as in the design table (119.6 deg for the swing).
  EXPECT_NEAR(model::pin_angle_at_x(swing, swing.stroke_m) * 180 / std::numbers::pi, 119.6, 0.1);
}

TEST(ArmKinematics, KnownPoses) {
  const auto& arm = test::defaults().arm;
  const model::Vec3 q0{0.0, 0.0, 0.0};
  const auto f = model::forward_kinematics(arm, q0);
  // Stretched out horizontally: the tip at r0 + L1 + L2, at the boom foot height.
  EXPECT_NEAR((f.tip - model::Vec3(0.1 + 0.8 + 0.6, 0.0, 0.3)).norm(), 0.0, 1e-12);
  // Swing by 90 deg, boom up 90 deg, stick folded back 90 deg.
  const double h = std::numbers::pi / 2;
  const auto g = model::forward_kinematics(arm, model::Vec3(h, h, -h));
  EXPECT_NEAR((g.joint_origin[2] - model::Vec3(0.0, 0.1, 0.3 + 0.8)).norm(), 0.0, 1e-12);
  EXPECT_NEAR((g.tip - model::Vec3(0.0, 0.1 + 0.6, 0.3 + 0.8)).norm(), 0.0, 1e-12);
  // Positive q2 raises the boom: the right-hand rule about the boom axis agrees.
  const model::Vec3 dq = f.joint_axis[1].cross(f.tip - f.joint_origin[1]);
  EXPECT_GT(dq.z(), 0.0);
}

}  // namespace
}  // namespace hydroarm
