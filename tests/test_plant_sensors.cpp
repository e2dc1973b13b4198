// The plant's boundary (what it accepts, what it keeps hidden) and the sensor model.

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "sim/plant.hpp"
#include "sim/sensors.hpp"
#include "test_support.hpp"

namespace hydroarm {
namespace {

using model::Vec3;

TEST(Plant, RejectsBadStartAndPayloadNamingTheField) {
  const auto& p = test::defaults();
  try {
    sim::Plant(p, Vec3(1.5, 0.3, -1.2), 0.0);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("q0[0] = 1.5"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("allowed ["), std::string::npos) << e.what();
  }
  try {
    sim::Plant(p, Vec3(0.0, 0.3, -1.2), 80.0);
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("payload_kg = 80"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("[0, 50] kg"), std::string::npos) << e.what();
  }
  sim::Plant plant(p, Vec3(0.0, 0.3, -1.2), 10.0);
  EXPECT_THROW(plant.set_payload_kg(std::nan("")), std::invalid_argument);
  EXPECT_THROW(plant.step(Vec3::Zero(), 1e-4), std::invalid_argument);  // not a whole rigid step
  EXPECT_DOUBLE_EQ(plant.truth().payload_kg, 10.0);
}

TEST(Plant, StartsInStaticBalanceAndTimeIsExact) {
  const auto& p = test::defaults();
  sim::Plant plant(p, Vec3(0.0, 0.3, -1.2), 22.5);
  for (int k = 0; k < 1000; ++k) plant.step_control_period(Vec3::Zero());
  EXPECT_EQ(plant.truth().state.t_s, 1.0);
  // Chamber 1 balances gravity at t = 0: after 1 s the joints have barely moved (< 1 mrad).
  EXPECT_LT((plant.truth().state.q_rad - Vec3(0.0, 0.3, -1.2)).cwiseAbs().maxCoeff(), 1e-3);
}

TEST(Plant, PayloadChangeMidMotionKeepsTheMotion) {
  sim::Plant plant(test::defaults(), Vec3(0.0, 0.3, -1.2), 0.0);
  for (int k = 0; k < 300; ++k) plant.step_control_period(Vec3(0.5, 0.2, 0.0));
  const auto before = plant.truth().state;
  plant.set_payload_kg(22.5);
  EXPECT_EQ(plant.truth().payload_kg, 22.5);
  plant.step_control_period(Vec3(0.5, 0.2, 0.0));
  // The joint state is continuous across the change (1 ms of motion at < 1 rad/s).
  EXPECT_LT((plant.truth().state.q_rad - before.q_rad).norm(), 2e-3);
  EXPECT_LT((plant.truth().state.qd_rad_s - before.qd_rad_s).norm(), 0.3);
}

TEST(Sensors, DisabledPassesTruthThrough) {
  auto sp = test::defaults().sensors;
  sp.enabled = false;
  sim::Sensors s(sp, 1e-3);
  sim::PlantState st;
  st.q_rad = {0.1, 0.2, 0.3};
  st.qd_rad_s = {1, 2, 3};
  st.p1_pa = {1e6, 2e6, 3e6};
  const auto m = s.sample(st);
  EXPECT_EQ(m.q_rad, st.q_rad);
  EXPECT_EQ(m.qd_rad_s, st.qd_rad_s);
  EXPECT_EQ(m.p1_pa, st.p1_pa);
}

TEST(Sensors, QuantizationNoiseAndVelocityFilter) {
  const auto sp = test::defaults().sensors;
  const double ts = 1e-3;
  sim::Sensors s(sp, ts);
  const double step = 2 * std::numbers::pi / sp.encoder_counts_per_rev;
  const double w = 0.4;  // rad/s ramp on every joint
  double sum = 0, sum2 = 0;
  const int n = 20000;
  model::Measurement m;
  for (int k = 0; k < n; ++k) {
    sim::PlantState st;
    st.t_s = k * ts;
    st.q_rad = Vec3::Constant(w * st.t_s + 0.01);
    st.p1_pa = Vec3::Constant(3e6);
    st.p2_pa = Vec3::Constant(2e6);
    m = s.sample(st);
    // Encoder: a whole number of counts, within half a count of the truth.
    for (int i = 0; i < 3; ++i) {
      EXPECT_NEAR(m.q_rad[i] / step, std::round(m.q_rad[i] / step), 1e-6);
      EXPECT_LE(std::abs(m.q_rad[i] - st.q_rad[i]), 0.5 * step + 1e-15);
    }
    const double e = m.p1_pa[0] - 3e6;
    sum += e;
    sum2 += e * e;
  }
  // Pressure noise: sample std within 3 % of sigma (n = 20000: std error of std ~0.5 %).
  const double mean = sum / n, sd = std::sqrt(sum2 / n - mean * mean);
  EXPECT_NEAR(sd, sp.pressure_noise_std_pa, 0.03 * sp.pressure_noise_std_pa);
  EXPECT_LT(std::abs(mean), 4 * sp.pressure_noise_std_pa / std::sqrt(n));
  // Velocity from the filtered difference: settles on the ramp rate (quantization ripple of
  // the difference is step/Ts = 0.048 rad/s, attenuated by the 100 Hz filter).
  EXPECT_NEAR(m.qd_rad_s[0], w, 0.03);
}

TEST(Sensors, SameSeedSameSamplesOtherSeedOtherNoise) {
  auto sp = test::defaults().sensors;
  sim::Sensors a(sp, 1e-3), b(sp, 1e-3);
  sp.seed += 1;
  sim::Sensors c(sp, 1e-3);
  sim::PlantState st;
  st.p1_pa = Vec3::Constant(3e6);
  bool differs = false;
  for (int k = 0; k < 100; ++k) {
    const auto ma = a.sample(st), mb = b.sample(st), mc = c.sample(st);
    EXPECT_EQ(ma.p1_pa, mb.p1_pa);
    differs = differs || (ma.p1_pa != mc.p1_pa);
  }
  EXPECT_TRUE(differs);
}

}  // namespace
}  // namespace hydroarm
