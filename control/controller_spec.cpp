#include "control/controller_spec.hpp"

namespace hydroarm::control {

int parameter_count(const ParameterSetup& s) { return s.coulomb ? 10 : (s.friction ? 7 : 4); }

ParameterBox parameter_box(const ParameterSetup& s) {
  const int p = parameter_count(s);
  ParameterBox b;
  b.lo = ParamVec::Zero(p);
  b.hi = ParamVec::Zero(p);
  b.rate_max = ParamVec::Zero(p);
  b.lo[kPayload] = s.payload_min_kg;
  b.hi[kPayload] = s.payload_max_kg;
  b.rate_max[kPayload] = s.payload_rate_max_kg_s;
  for (int i = 0; i < 3; ++i) {
    b.lo[kDisturbance + i] = -s.disturbance_max_nm[i];
    b.hi[kDisturbance + i] = s.disturbance_max_nm[i];
    b.rate_max[kDisturbance + i] = s.disturbance_rate_max_nm_s[i];
    if (s.friction) {
      b.lo[kFriction + i] = 0.0;
      b.hi[kFriction + i] = s.friction_max_n_s_m[i];
      b.rate_max[kFriction + i] = s.friction_rate_max_n_s_m_s[i];
    }
    if (s.coulomb) {
      b.lo[kCoulomb + i] = 0.0;
      b.hi[kCoulomb + i] = s.coulomb_max_n[i];
      b.rate_max[kCoulomb + i] = s.coulomb_rate_max_n_s[i];
    }
  }
  return b;
}

ParamVec initial_estimate(const ParameterSetup& s) {
  ParamVec th = ParamVec::Zero(parameter_count(s));
  th[kPayload] = s.payload0_kg;
  th.segment<3>(kDisturbance) = s.disturbance0_nm;
  if (s.friction) th.segment<3>(kFriction) = s.friction0_n_s_m;
  if (s.coulomb) th.segment<3>(kCoulomb) = s.coulomb0_n;
  return th;
}

EstimatorGains estimator_gains(const ControllerSpec& e) {
  const auto& s = e.estimation;
  EstimatorGains g;
  g.type = e.estimator;
  const int p = parameter_count(e.parameters);
  g.gamma0 = ParamVec::Zero(p);
  g.gamma0[kPayload] = s.gamma_payload;
  g.gamma0.segment<3>(kDisturbance) = s.gamma_disturbance;
  if (p > kFriction) g.gamma0.segment<3>(kFriction) = s.gamma_friction;
  if (p > kCoulomb) g.gamma0.segment<3>(kCoulomb) = s.gamma_coulomb;
  g.forgetting_1_s = s.forgetting_1_s;
  g.nu = s.nu;
  return g;
}

}  // namespace hydroarm::control
