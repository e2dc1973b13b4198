#include "model/params.hpp"

#include <cmath>
#include <numbers>
#include <sstream>

#include "model/cylinder_geometry.hpp"
#include "model/json_fields.hpp"

namespace hydroarm::model {

namespace {

// n such that big = n * small, to a relative 1e-9; 0 if not an integer multiple.
int integer_ratio(double big, double small) {
  const double r = big / small;
  const double n = std::round(r);
  return (n >= 1.0 && std::abs(r - n) <= 1e-9 * n) ? static_cast<int>(n) : 0;
}


void check_cylinder(const CylinderParams& c, const std::string& src, const std::string& at) {
  if (c.direction != 1 && c.direction != -1)
    field_error(src, at + ".direction", "= " + std::to_string(c.direction) + " must be +1 or -1");
  if (c.rod_m >= c.bore_m)
    field_error(src, at + ".rod_m", "= " + format_number(c.rod_m) + " must be smaller than bore_m = " + format_number(c.bore_m));
  const CylinderGeometry g = make_cylinder_geometry(c);
  const double l_max = g.l_min_m + c.stroke_m;
  // The moment arm vanishes at phi = 0 and pi: keep phi inside (0, 179 deg] over the stroke.
  const double l_limit = std::sqrt(g.a_m * g.a_m + g.b_m * g.b_m -
                                   2.0 * g.a_m * g.b_m * std::cos(deg_to_rad(179.0)));
  if (l_max >= l_limit)
    field_error(src, at + ".stroke_m",
                "= " + format_number(c.stroke_m) + " drives the pin angle past 179 deg; allowed [0, " +
                    format_number(l_limit - g.l_min_m) + "] m for these pins");
}

void check(const PlantParams& p, const std::string& src) {
  const auto& h = p.arm.hydraulics;
  if (h.tank_pressure_pa >= h.supply_pressure_pa)
    field_error(src, "arm.hydraulics.tank_pressure_pa",
                "= " + format_number(h.tank_pressure_pa) + " must be below supply_pressure_pa = " + format_number(h.supply_pressure_pa));
  if (h.cavitation_floor_pa >= h.tank_pressure_pa && h.tank_pressure_pa > 0)
    field_error(src, "arm.hydraulics.cavitation_floor_pa",
                "= " + format_number(h.cavitation_floor_pa) + " must be below tank_pressure_pa = " + format_number(h.tank_pressure_pa));
  if (h.relief_crack_pa <= h.supply_pressure_pa)
    field_error(src, "arm.hydraulics.relief_crack_pa",
                "= " + format_number(h.relief_crack_pa) + " must exceed supply_pressure_pa = " + format_number(h.supply_pressure_pa));
  if (h.initial_rod_pressure_pa < h.cavitation_floor_pa || h.initial_rod_pressure_pa > h.relief_crack_pa)
    field_error(src, "arm.hydraulics.initial_rod_pressure_pa",
                "= " + format_number(h.initial_rod_pressure_pa) + " is out of range; allowed [" + format_number(h.cavitation_floor_pa) +
                    ", " + format_number(h.relief_crack_pa) + "] Pa");
  const char* names[kJoints] = {"swing", "boom", "stick"};
  for (int i = 0; i < kJoints; ++i) {
    const std::string at = "arm.actuators[" + std::to_string(i) + "]";
    if (p.arm.actuators[i].joint != names[i])
      field_error(src, at + ".joint", "= \"" + p.arm.actuators[i].joint + "\" must be \"" + names[i] +
                                          "\" (actuators are listed swing, boom, stick)");
    check_cylinder(p.arm.actuators[i].cylinder, src, at + ".cylinder");
  }
  for (const auto* link : {"boom", "stick"}) {
    const LinkParams& l = std::string(link) == "boom" ? p.arm.boom : p.arm.stick;
    if (l.com_from_joint_m > l.length_m)
      field_error(src, std::string("arm.") + link + ".com_from_joint_m",
                  "= " + format_number(l.com_from_joint_m) + " is out of range; allowed [0, " + format_number(l.length_m) + "] m");
  }
  const auto& in = p.integration;
  if (integer_ratio(in.rigid_body_step_s, in.hydraulic_step_s) == 0)
    field_error(src, "integration.rigid_body_step_s",
                "= " + format_number(in.rigid_body_step_s) + " must be an integer multiple of hydraulic_step_s = " +
                    format_number(in.hydraulic_step_s));
  if (integer_ratio(in.control_period_s, in.rigid_body_step_s) == 0)
    field_error(src, "integration.control_period_s",
                "= " + format_number(in.control_period_s) + " must be an integer multiple of rigid_body_step_s = " +
                    format_number(in.rigid_body_step_s));
}

}  // namespace

PlantParams plant_params_from_json(const nlohmann::json& j, const std::string& source) {
  PlantParams p = read_struct<PlantParams>(j, source);
  check(p, source);
  return p;
}

PlantParams load_plant_params_file(const std::string& path) {
  return plant_params_from_json(read_json_file(path), path);
}

namespace {
// The shipped file, parsed once (it is compiled in and never changes). Never destroyed: a run's
// thread may still read it while static objects are destroyed at exit.
const nlohmann::json& default_plant_json() {
  static const auto* j = new nlohmann::json(parse_json_text(default_plant_json_text(), "default_plant.json"));
  return *j;
}
}  // namespace

PlantParams default_plant_params() {
  static const auto* p = new PlantParams(plant_params_from_json(default_plant_json(), "default_plant.json"));
  return *p;
}

void merge_overrides(nlohmann::json& target, const nlohmann::json& patch) {
  if (patch.is_object() && target.is_object()) {
    for (auto it = patch.begin(); it != patch.end(); ++it) {
      if (it->is_null()) {
        target.erase(it.key());
      } else if (target.contains(it.key())) {
        merge_overrides(target[it.key()], *it);
      } else {
        target[it.key()] = *it;
      }
    }
  } else if (patch.is_array() && target.is_array() && patch.size() == target.size()) {
    for (std::size_t i = 0; i < patch.size(); ++i) merge_overrides(target[i], patch[i]);
  } else {
    target = patch;
  }
}

PlantParams plant_params_with_overrides(const nlohmann::json& patch, const std::string& source) {
  nlohmann::json j = default_plant_json();
  if (!patch.is_null()) {
    if (!patch.is_object()) field_error(source, "(plant overrides)", "must be a JSON object");
    merge_overrides(j, patch);
  }
  return plant_params_from_json(j, source);
}

nlohmann::ordered_json to_json(const PlantParams& p) { return write_struct(p); }

int hydraulic_substeps(const IntegrationParams& p) {
  return integer_ratio(p.rigid_body_step_s, p.hydraulic_step_s);
}
int rigid_substeps(const IntegrationParams& p) {
  return integer_ratio(p.control_period_s, p.rigid_body_step_s);
}

}  // namespace hydroarm::model
