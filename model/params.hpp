#pragma once
// Plant parameters: plain structs, loaded once from JSON and validated (SI units; the JSON
// keys carry the unit suffix). Values and their sources: sim/README.md and
// ../shared/design/model-and-control.md sections 2-3.
//
// ArmParams is everything a controller may know (geometry, masses, hydraulics). The payload
// mass is deliberately NOT a parameter: it is the plant's hidden state (Plant::set_payload_kg),
// visible only through the plant's GroundTruth record.

#include <array>
#include <cstdint>
#include <string>

#include <nlohmann/json_fwd.hpp>

namespace hydroarm::model {

inline constexpr int kJoints = 3;  // swing, boom, stick

struct TurretParams {
  double mass_kg;
  double com_height_m;      // COM on the swing axis, above the base
  double inertia_xx_kgm2;   // about the COM, turret frame
  double inertia_yy_kgm2;
  double inertia_zz_kgm2;   // about the swing axis
};

// A slender link: x axis along the link from its proximal joint; the hinge axis is the link
// frame's y axis. Principal inertias about the COM.
struct LinkParams {
  double length_m;
  double mass_kg;
  double com_from_joint_m;
  double inertia_axial_kgm2;       // about the link's long axis
  double inertia_transverse_kgm2;  // about both axes perpendicular to the link
};

// Single-rod cylinder pinned at distance a from the joint on the proximal link and b on the
// distal link: L(q) = sqrt(a^2 + b^2 - 2ab cos(phi)), phi = phi_offset + direction * q.
struct CylinderParams {
  double bore_m;
  double rod_m;
  double stroke_m;
  double pin_a_m;
  double pin_b_m;
  double phi_at_x0_deg;       // pin angle phi at full retraction x = 0
  double phi_offset_deg;      // phi at q = 0
  int direction;              // +1: extension increases q; -1: extension decreases q
  double hose_volume_cap_m3;  // chamber 1 dead volume (Vh1)
  double hose_volume_rod_m3;  // chamber 2 dead volume (Vh2)
  double internal_leakage_m3_s_pa;  // Ct, across the piston
  double viscous_friction_n_s_m;
  double coulomb_friction_n;
  double coulomb_velocity_m_s;      // tanh smoothing velocity
  double end_stop_stiffness_n_m;    // compressive-only spring-damper at x < 0 and x > stroke
  double end_stop_damping_n_s_m;
  // This cylinder's effective bulk modulus relative to hydraulics.bulk_modulus_pa: air entrained in
  // its oil and hoses lowers it (a health fault; optional in the file, 1 = the system's value).
  double bulk_modulus_factor = 1.0;
};

struct ValveParams {
  double flow_gain_cap_m3_s_sqrtpa;  // kq1, per metering edge, for |u| = 1
  double flow_gain_rod_m3_s_sqrtpa;  // kq2
  double spool_natural_frequency_hz;
  double spool_damping_ratio;
  double null_leakage_m3_s_pa;       // laminar leakage of each port to P and T at u = 0
};

struct ActuatorParams {
  std::string joint;  // "swing", "boom", "stick"
  CylinderParams cylinder;
  ValveParams valve;
};

struct HydraulicParams {
  double supply_pressure_pa;   // absolute
  double tank_pressure_pa;     // absolute
  double bulk_modulus_pa;      // effective, oil + hoses
  double orifice_transition_pa;  // p_cr of the laminar blend at small pressure drop
  double cavitation_floor_pa;    // absolute; pressures do not fall below it
  double relief_crack_pa;        // absolute
  double relief_gain_m3_s_pa;    // relief flow per Pa above cracking
  double min_volume_m3;          // floor on a chamber's volume
  double initial_rod_pressure_pa;  // chamber 2 at t = 0; chamber 1 balances gravity
};

struct ArmParams {
  double gravity_m_s2;
  double boom_foot_radial_m;  // boom joint offset from the swing axis
  double boom_foot_height_m;  // boom joint above the base
  TurretParams turret;
  LinkParams boom;
  LinkParams stick;
  double tool_mass_kg;        // point mass at the stick tip (known)
  double payload_max_kg;      // largest payload the rig accepts (bound for validation)
  HydraulicParams hydraulics;
  std::array<ActuatorParams, kJoints> actuators;
};

// Cylinder i's effective bulk modulus beta_e [Pa]: the system's, times its own factor (air).
inline double cylinder_bulk_modulus_pa(const ArmParams& arm, int i) {
  return arm.hydraulics.bulk_modulus_pa * arm.actuators[static_cast<std::size_t>(i)].cylinder.bulk_modulus_factor;
}

struct SensorParams {
  bool enabled;                   // false: the controller sees true q, true qdot, true pressures
  double encoder_counts_per_rev;  // joint encoders
  double pressure_noise_std_pa;   // white Gaussian, per sample
  double velocity_filter_hz;      // first-order low-pass on the encoder difference
  std::uint64_t seed;
};

struct IntegrationParams {
  double hydraulic_step_s;   // RK4 step of pressures and spools
  double rigid_body_step_s;  // ODE dWorldStep; an integer multiple of the hydraulic step
  double control_period_s;   // sampling and zero-order hold; an integer multiple of the rigid step
  double ode_erp;            // ODE joint error reduction
  double ode_cfm;            // ODE constraint force mixing
  // How the mechanics and the fluid are coupled within a rigid-body step (sim/README.md,
  // "Integration"). Optional in the file; absent = "first_order", the scheme of files written
  // before the field existed.
  //   "first_order":  the velocity ODE leaves after a step is taken as the velocity at the step's
  //                   end (symplectic Euler): reported q-dot and the friction force lag by half a
  //                   step, global error O(h).
  //   "second_order": the same one dWorldStep and fluid RK4 per step, read as Stormer-Verlet
  //                   (leapfrog): ODE's velocity is the mid-step velocity, the step-end velocity
  //                   (reported, and used for friction at the next step's start) is extrapolated
  //                   from the last two mid-step velocities, global error O(h^2).
  std::string coupling = "first_order";
};

struct PlantParams {
  ArmParams arm;
  SensorParams sensors;
  IntegrationParams integration;
};

// The parameter file shipped with the project (model/params/default_plant.json), compiled in.
const char* default_plant_json_text();
PlantParams default_plant_params();

// Strict load: every field required, unknown fields rejected, then cross-field checks.
// Errors are hydroarm::FieldError naming `source`, the field path, the value and the range.
PlantParams plant_params_from_json(const nlohmann::json& j, const std::string& source);
PlantParams load_plant_params_file(const std::string& path);
// Defaults with overrides applied (experiment files' plant_overrides): an RFC 7386 merge patch,
// except that an array of the same length is merged element by element, so one actuator's
// field can be overridden as {"arm": {"actuators": [{}, {"cylinder": {"stroke_m": 0.28}}, {}]}}.
void merge_overrides(nlohmann::json& target, const nlohmann::json& patch);
PlantParams plant_params_with_overrides(const nlohmann::json& patch, const std::string& source);
nlohmann::ordered_json to_json(const PlantParams& p);

// Integer ratios of the step sizes (validated at load).
int hydraulic_substeps(const IntegrationParams& p);  // per rigid-body step
int rigid_substeps(const IntegrationParams& p);      // per control period

// The declared fields (also the documentation of ranges and units).
template <class V> void visit_fields(V& v, TurretParams& p) {
  v.number("mass_kg", p.mass_kg, {0.1, 1e4}, "kg");
  v.number("com_height_m", p.com_height_m, {0.0, 5.0}, "m");
  v.number("inertia_xx_kgm2", p.inertia_xx_kgm2, {1e-4, 1e4}, "kg*m^2");
  v.number("inertia_yy_kgm2", p.inertia_yy_kgm2, {1e-4, 1e4}, "kg*m^2");
  v.number("inertia_zz_kgm2", p.inertia_zz_kgm2, {1e-4, 1e4}, "kg*m^2");
}
template <class V> void visit_fields(V& v, LinkParams& p) {
  v.number("length_m", p.length_m, {0.05, 10.0}, "m");
  v.number("mass_kg", p.mass_kg, {0.1, 1e4}, "kg");
  v.number("com_from_joint_m", p.com_from_joint_m, {0.0, 10.0}, "m");
  v.number("inertia_axial_kgm2", p.inertia_axial_kgm2, {1e-5, 1e4}, "kg*m^2");
  v.number("inertia_transverse_kgm2", p.inertia_transverse_kgm2, {1e-5, 1e4}, "kg*m^2");
}
template <class V> void visit_fields(V& v, CylinderParams& p) {
  v.number("bore_m", p.bore_m, {0.005, 0.5}, "m");
  v.number("rod_m", p.rod_m, {0.002, 0.5}, "m");
  v.number("stroke_m", p.stroke_m, {0.01, 3.0}, "m");
  v.number("pin_a_m", p.pin_a_m, {0.01, 5.0}, "m");
  v.number("pin_b_m", p.pin_b_m, {0.01, 5.0}, "m");
  v.number("phi_at_x0_deg", p.phi_at_x0_deg, {1.0, 179.0}, "deg");
  v.number("phi_offset_deg", p.phi_offset_deg, {-360.0, 360.0}, "deg");
  v.integer("direction", p.direction, -1, 1);
  v.number("hose_volume_cap_m3", p.hose_volume_cap_m3, {1e-7, 1e-1}, "m^3");
  v.number("hose_volume_rod_m3", p.hose_volume_rod_m3, {1e-7, 1e-1}, "m^3");
  v.number("internal_leakage_m3_s_pa", p.internal_leakage_m3_s_pa, {0.0, 1e-9}, "m^3/(s*Pa)");
  v.number("viscous_friction_n_s_m", p.viscous_friction_n_s_m, {0.0, 1e6}, "N*s/m");
  v.number("coulomb_friction_n", p.coulomb_friction_n, {0.0, 1e5}, "N");
  v.number("coulomb_velocity_m_s", p.coulomb_velocity_m_s, {1e-6, 1.0}, "m/s");
  v.number("end_stop_stiffness_n_m", p.end_stop_stiffness_n_m, {1e4, 1e9}, "N/m");
  v.number("end_stop_damping_n_s_m", p.end_stop_damping_n_s_m, {0.0, 1e7}, "N*s/m");
  v.optional("bulk_modulus_factor", [&](V& w) { w.number("bulk_modulus_factor", p.bulk_modulus_factor, {0.05, 2.0}, ""); });
}
template <class V> void visit_fields(V& v, ValveParams& p) {
  v.number("flow_gain_cap_m3_s_sqrtpa", p.flow_gain_cap_m3_s_sqrtpa, {1e-10, 1e-4}, "m^3/(s*sqrt(Pa))");
  v.number("flow_gain_rod_m3_s_sqrtpa", p.flow_gain_rod_m3_s_sqrtpa, {1e-10, 1e-4}, "m^3/(s*sqrt(Pa))");
  v.number("spool_natural_frequency_hz", p.spool_natural_frequency_hz, {1.0, 1000.0}, "Hz");
  v.number("spool_damping_ratio", p.spool_damping_ratio, {0.05, 5.0}, "");
  v.number("null_leakage_m3_s_pa", p.null_leakage_m3_s_pa, {0.0, 1e-10}, "m^3/(s*Pa)");
}
template <class V> void visit_fields(V& v, ActuatorParams& p) {
  v.text("joint", p.joint, {"swing", "boom", "stick"});
  v.object("cylinder", p.cylinder);
  v.object("valve", p.valve);
}
template <class V> void visit_fields(V& v, HydraulicParams& p) {
  v.number("supply_pressure_pa", p.supply_pressure_pa, {1e5, 5e7}, "Pa");
  v.number("tank_pressure_pa", p.tank_pressure_pa, {0.0, 2e6}, "Pa");
  v.number("bulk_modulus_pa", p.bulk_modulus_pa, {1e6, 2.5e9}, "Pa");
  v.number("orifice_transition_pa", p.orifice_transition_pa, {1e2, 1e6}, "Pa");
  v.number("cavitation_floor_pa", p.cavitation_floor_pa, {1.0, 1e5}, "Pa");
  v.number("relief_crack_pa", p.relief_crack_pa, {1e5, 6e7}, "Pa");
  v.number("relief_gain_m3_s_pa", p.relief_gain_m3_s_pa, {1e-12, 1e-6}, "m^3/(s*Pa)");
  v.number("min_volume_m3", p.min_volume_m3, {1e-9, 1e-2}, "m^3");
  v.number("initial_rod_pressure_pa", p.initial_rod_pressure_pa, {1e3, 5e7}, "Pa");
}
template <class V> void visit_fields(V& v, ArmParams& p) {
  v.number("gravity_m_s2", p.gravity_m_s2, {0.0, 30.0}, "m/s^2");
  v.number("boom_foot_radial_m", p.boom_foot_radial_m, {0.0, 5.0}, "m");
  v.number("boom_foot_height_m", p.boom_foot_height_m, {0.0, 5.0}, "m");
  v.object("turret", p.turret);
  v.object("boom", p.boom);
  v.object("stick", p.stick);
  v.number("tool_mass_kg", p.tool_mass_kg, {0.1, 1e4}, "kg");
  v.number("payload_max_kg", p.payload_max_kg, {0.0, 1e4}, "kg");
  v.object("hydraulics", p.hydraulics);
  v.array("actuators", p.actuators);
}
template <class V> void visit_fields(V& v, SensorParams& p) {
  v.flag("enabled", p.enabled);
  v.number("encoder_counts_per_rev", p.encoder_counts_per_rev, {16.0, 1e9}, "counts/rev");
  v.number("pressure_noise_std_pa", p.pressure_noise_std_pa, {0.0, 1e6}, "Pa");
  v.number("velocity_filter_hz", p.velocity_filter_hz, {1.0, 1e4}, "Hz");
  v.seed("seed", p.seed);
}
template <class V> void visit_fields(V& v, IntegrationParams& p) {
  v.number("hydraulic_step_s", p.hydraulic_step_s, {1e-6, 1e-3}, "s");
  v.number("rigid_body_step_s", p.rigid_body_step_s, {1e-6, 1e-2}, "s");
  v.number("control_period_s", p.control_period_s, {1e-5, 1e-1}, "s");
  v.number("ode_erp", p.ode_erp, {0.0, 1.0}, "");
  v.number("ode_cfm", p.ode_cfm, {0.0, 1e-3}, "");
  v.optional("coupling", [&](V& w) { w.text("coupling", p.coupling, {"first_order", "second_order"}); });
}
template <class V> void visit_fields(V& v, PlantParams& p) {
  v.object("arm", p.arm);
  v.object("sensors", p.sensors);
  v.object("integration", p.integration);
}

}  // namespace hydroarm::model
