#pragma once
// An experiment file (JSON, the same for `hydroarm-sim run` and, later, the server): the
// controller and estimator by name, their gains, the parameter bounds, the trajectory, the
// duration, the true payload, sensor noise and seed, plant-parameter overrides (an RFC 7386
// merge patch onto model/params/default_plant.json) and timed events. Fields marked optional
// in visit_fields keep the defaults below; every other field is required. Loading is strict:
// unknown fields and bad values fail with the file, the field, the value and the range.

#include <cmath>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "control/arc.hpp"
#include "control/controller.hpp"
#include "control/trajectory.hpp"
#include "model/params.hpp"

namespace hydroarm {
class JsonIn;  // model/json_fields.hpp
}

namespace hydroarm::run {

using namespace hydroarm::control;  // run is built on the controllers (and the plant: sim::)

// Omega_theta (Eq. 10), rate limits (Eq. 15) and the initial estimate.
struct ParameterSetup {
  bool friction = false;  // estimate each cylinder's viscous friction too (p = 7)
  bool coulomb = false;   // and its Coulomb friction (p = 10; needs friction)
  double coulomb_velocity_m_s = 1e-3;                // v_c of tanh(xd / v_c)
  Vec3 coulomb_max_n{1000.0, 1000.0, 1000.0};        // 0 <= f_i <= this
  Vec3 coulomb_rate_max_n_s{1000.0, 1000.0, 1000.0};
  Vec3 coulomb0_n = Vec3::Zero();
  double payload_min_kg = 0.0;
  double payload_max_kg = 50.0;
  Vec3 disturbance_max_nm{300.0, 600.0, 300.0};   // |T_n,i| bound
  Vec3 friction_max_n_s_m{1e4, 1e4, 1e4};           // 0 <= b_i <= this
  double payload_rate_max_kg_s = 50.0;
  Vec3 disturbance_rate_max_nm_s{500.0, 500.0, 500.0};
  Vec3 friction_rate_max_n_s_m_s{1e4, 1e4, 1e4};
  double payload0_kg = 0.0;
  Vec3 disturbance0_nm = Vec3::Zero();
  Vec3 friction0_n_s_m = Vec3::Zero();
};

struct EstimationSetup {
  // Diagonal of Gamma (LS: initial; gradient: constant), per parameter group.
  double gamma_payload = 1.0;
  Vec3 gamma_disturbance{1.0, 1.0, 1.0};
  Vec3 gamma_friction{1.0, 1.0, 1.0};
  Vec3 gamma_coulomb{10.0, 10.0, 10.0};
  double forgetting_1_s = 0.1;    // LS alpha
  double nu = 1.0;
  double filter_hz = 8.0;         // H_f
  double filter_zeta = 1.0;
};

// Plant faults, health symptoms applied on top of the plant parameters (factors, 1 = healthy).
struct PlantFaults {
  double friction_factor = 1.0;          // cylinder viscous and Coulomb friction (wear)
  double internal_leakage_factor = 1.0;  // leakage across the pistons (seal wear)
  double bulk_modulus_factor = 1.0;      // effective bulk modulus (entrained air)
  double supply_pressure_factor = 1.0;   // pump / supply pressure drop
};

// A change to a running closed loop: what PATCH /api/rig applies live and what a timed event of an
// experiment file applies at its time. Every part is optional; they apply in the order below
// (apply_change in closed_loop.hpp), the same for a live change and a file event, so a run with
// live changes replays exactly from a file whose events carry them.
struct LiveChange {
  std::optional<std::string> controller;  // diarc | iarc | darc | baseline
  std::optional<double> payload_kg;       // the plant's true payload (hidden from the controller)
  std::optional<PlantFaults> faults;      // replaces the run's faults (relative to the healthy plant)
  std::optional<ArcGains> gains;          // gains and baseline_gains: both or neither (see ClosedLoop)
  std::optional<PidGains> baseline_gains;
  std::optional<TrajectorySpec> trajectory;  // blended in from the running reference
  std::optional<std::string> estimator;   // ls | gradient (DIARC, IARC)
  bool empty() const { return !controller && !payload_kg && !faults && !gains && !baseline_gains && !trajectory && !estimator; }
};

// A timed change of an experiment file, applied at the first control tick at or after t_s. In a
// file, `gains`, `baseline_gains`, `trajectory` and `faults` merge onto the values the experiment
// and its earlier events left (as PATCH /api/rig merges onto the rig's settings); once loaded an
// event holds the whole values.
struct Event {
  double t_s = 0.0;
  LiveChange change;
};

struct Experiment {
  std::string name = "experiment";
  std::string controller = "diarc";  // diarc | iarc | darc | baseline
  std::string estimator = "ls";      // ls | gradient (DIARC, IARC)
  double duration_s = 10.0;
  double payload_kg = 0.0;           // the plant's true payload (hidden from the controller)
  std::uint64_t seed = 1;
  bool sensor_noise = true;
  std::optional<Vec3> q0_rad;        // default: the trajectory's start
  TrajectorySpec trajectory;
  ParameterSetup parameters;
  EstimationSetup estimation;
  ArcGains arc;
  PidGains baseline;
  SafetyLimits safety;
  nlohmann::json plant_overrides = nlohmann::json::object();
  PlantFaults faults;
  std::vector<Event> events;
};

Experiment experiment_from_json(const nlohmann::json& j, const std::string& source);
Experiment load_experiment_file(const std::string& path);
nlohmann::ordered_json to_json(const Experiment& e);

// The plant parameters the experiment implies (defaults + overrides + faults, sensors per the file).
model::PlantParams plant_params_for(const Experiment& e, const std::string& source);
// Faults applied to healthy parameters (factors on friction, leakage, bulk modulus, supply).
model::PlantParams with_faults(model::PlantParams healthy, const PlantFaults& f);
int parameter_count(const ParameterSetup& s);  // 4, 7 or 10
ParameterBox parameter_box(const ParameterSetup& s);
ParamVec initial_estimate(const ParameterSetup& s);
EstimatorGains estimator_gains(const Experiment& e);
std::unique_ptr<Controller> make_controller(const Experiment& e, const model::PlantParams& plant);

template <class V> void visit_fields(V& v, ParameterSetup& s) {
  v.optional("friction", [&](V& w) { w.flag("friction", s.friction); });
  v.optional("coulomb", [&](V& w) { w.flag("coulomb", s.coulomb); });
  v.optional("coulomb_velocity_m_s", [&](V& w) { w.number("coulomb_velocity_m_s", s.coulomb_velocity_m_s, {1e-6, 1.0}, "m/s"); });
  v.optional("coulomb_max_n", [&](V& w) { w.vector("coulomb_max_n", s.coulomb_max_n, {1e-6, 1e6}, "N"); });
  v.optional("coulomb_rate_max_n_s", [&](V& w) { w.vector("coulomb_rate_max_n_s", s.coulomb_rate_max_n_s, {1e-6, 1e7}, "N/s"); });
  v.optional("coulomb0_n", [&](V& w) { w.vector("coulomb0_n", s.coulomb0_n, {0.0, 1e6}, "N"); });
  v.optional("payload_min_kg", [&](V& w) { w.number("payload_min_kg", s.payload_min_kg, {0.0, 1e4}, "kg"); });
  v.optional("payload_max_kg", [&](V& w) { w.number("payload_max_kg", s.payload_max_kg, {0.0, 1e4}, "kg"); });
  v.optional("disturbance_max_nm", [&](V& w) { w.vector("disturbance_max_nm", s.disturbance_max_nm, {0.0, 1e5}, "N*m"); });
  v.optional("friction_max_n_s_m", [&](V& w) { w.vector("friction_max_n_s_m", s.friction_max_n_s_m, {1e-6, 1e7}, "N*s/m"); });
  v.optional("payload_rate_max_kg_s", [&](V& w) { w.number("payload_rate_max_kg_s", s.payload_rate_max_kg_s, {1e-6, 1e5}, "kg/s"); });
  v.optional("disturbance_rate_max_nm_s", [&](V& w) { w.vector("disturbance_rate_max_nm_s", s.disturbance_rate_max_nm_s, {1e-6, 1e6}, "N*m/s"); });
  v.optional("friction_rate_max_n_s_m_s", [&](V& w) { w.vector("friction_rate_max_n_s_m_s", s.friction_rate_max_n_s_m_s, {1e-6, 1e8}, "N*s/m/s"); });
  v.optional("payload0_kg", [&](V& w) { w.number("payload0_kg", s.payload0_kg, {0.0, 1e4}, "kg"); });
  v.optional("disturbance0_nm", [&](V& w) { w.vector("disturbance0_nm", s.disturbance0_nm, {-1e5, 1e5}, "N*m"); });
  v.optional("friction0_n_s_m", [&](V& w) { w.vector("friction0_n_s_m", s.friction0_n_s_m, {0.0, 1e7}, "N*s/m"); });
}
template <class V> void visit_fields(V& v, EstimationSetup& s) {
  v.optional("gamma_payload", [&](V& w) { w.number("gamma_payload", s.gamma_payload, {1e-12, 1e12}, ""); });
  v.optional("gamma_disturbance", [&](V& w) { w.vector("gamma_disturbance", s.gamma_disturbance, {1e-12, 1e12}, ""); });
  v.optional("gamma_friction", [&](V& w) { w.vector("gamma_friction", s.gamma_friction, {1e-12, 1e12}, ""); });
  v.optional("gamma_coulomb", [&](V& w) { w.vector("gamma_coulomb", s.gamma_coulomb, {1e-12, 1e12}, ""); });
  v.optional("forgetting_1_s", [&](V& w) { w.number("forgetting_1_s", s.forgetting_1_s, {0.0, 100.0}, "1/s"); });
  v.optional("nu", [&](V& w) { w.number("nu", s.nu, {0.0, 1e6}, ""); });
  v.optional("filter_hz", [&](V& w) { w.number("filter_hz", s.filter_hz, {0.1, 100.0}, "Hz"); });
  v.optional("filter_zeta", [&](V& w) { w.number("filter_zeta", s.filter_zeta, {0.1, 5.0}, ""); });
}
template <class V> void visit_fields(V& v, PlantFaults& f) {
  v.optional("friction_factor", [&](V& w) { w.number("friction_factor", f.friction_factor, {0.1, 10.0}, ""); });
  v.optional("internal_leakage_factor", [&](V& w) { w.number("internal_leakage_factor", f.internal_leakage_factor, {0.0, 1000.0}, ""); });
  v.optional("bulk_modulus_factor", [&](V& w) { w.number("bulk_modulus_factor", f.bulk_modulus_factor, {0.05, 1.0}, ""); });
  v.optional("supply_pressure_factor", [&](V& w) { w.number("supply_pressure_factor", f.supply_pressure_factor, {0.3, 1.0}, ""); });
}
// The change's parts; reading needs the running values (see Event), so experiment.cpp reads
// events with read_event and this writes them.
template <class V> void visit_fields(V& v, Event& e) {
  static_assert(!std::is_same_v<V, JsonIn>, "events are read by experiment_from_json (merge onto the running values)");
  auto& c = e.change;
  v.number("t_s", e.t_s, {0.0, 1e6}, "s");
  if (c.controller) v.text("controller", *c.controller, {});
  if (c.payload_kg) v.number("payload_kg", *c.payload_kg, {0.0, 1e4}, "kg");
  if (c.faults) v.object("faults", *c.faults);
  if (c.gains) v.object("gains", *c.gains);
  if (c.baseline_gains) v.object("baseline_gains", *c.baseline_gains);
  if (c.trajectory) v.object("trajectory", *c.trajectory);
  if (c.estimator) v.text("estimator", *c.estimator, {});
}

}  // namespace hydroarm::run
