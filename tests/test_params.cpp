// The plant parameter file: the shipped defaults load, round-trip, and every bad field fails
// with a message naming the file, the field, the value and the allowed range.

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>

#include <nlohmann/json.hpp>

#include "model/json_fields.hpp"
#include "model/params.hpp"

namespace hydroarm {
namespace {

using nlohmann::json;

json defaults_json() { return json::parse(model::default_plant_json_text()); }

// Expects plant_params_from_json to fail with every fragment in the message.
void expect_error(const json& j, std::initializer_list<std::string> fragments) {
  try {
    model::plant_params_from_json(j, "bad.json");
    FAIL() << "accepted";
  } catch (const FieldError& e) {
    const std::string msg = e.what();
    EXPECT_EQ(msg.rfind("bad.json: ", 0), 0u) << msg;
    for (const auto& f : fragments) EXPECT_NE(msg.find(f), std::string::npos) << "missing '" << f << "' in: " << msg;
  }
}

TEST(PlantParams, ShippedFileMatchesDesignReference) {
  const auto p = model::default_plant_params();
  EXPECT_DOUBLE_EQ(p.arm.boom.length_m, 0.80);
  EXPECT_DOUBLE_EQ(p.arm.hydraulics.supply_pressure_pa, 7.0e6);
  EXPECT_DOUBLE_EQ(p.arm.hydraulics.bulk_modulus_pa, 4.0e8);
  EXPECT_DOUBLE_EQ(p.arm.actuators[2].cylinder.bore_m, 0.0445);
  EXPECT_EQ(model::hydraulic_substeps(p.integration), 1);
  EXPECT_EQ(model::rigid_substeps(p.integration), 4);
  // The on-disk file and the compiled-in copy are the same document.
  std::ifstream f(std::string(HYDROARM_SOURCE_DIR) + "/model/params/default_plant.json");
  ASSERT_TRUE(f);
  EXPECT_EQ(json::parse(f), defaults_json());
}

TEST(PlantParams, RoundTripsThroughJson) {
  const auto p = model::default_plant_params();
  const json out = json::parse(model::to_json(p).dump());
  EXPECT_EQ(out, defaults_json());  // same keys, same values
  const auto back = model::plant_params_from_json(out, "roundtrip");
  EXPECT_EQ(json::parse(model::to_json(back).dump()), out);
}

TEST(PlantParams, MissingField) {
  json j = defaults_json();
  j["arm"]["boom"].erase("mass_kg");
  expect_error(j, {"arm.boom.mass_kg", "is missing", "[0.1, 10000] kg"});
}

TEST(PlantParams, WrongType) {
  json j = defaults_json();
  j["arm"]["actuators"][1]["cylinder"]["stroke_m"] = "0.3";
  expect_error(j, {"arm.actuators[1].cylinder.stroke_m", "\"0.3\"", "wrong type", "[0.01, 3] m"});
  json k = defaults_json();
  k["sensors"]["enabled"] = 1;
  expect_error(k, {"sensors.enabled", "true or false"});
  json l = defaults_json();
  l["arm"]["actuators"][0]["cylinder"]["direction"] = 1.5;
  expect_error(l, {"direction", "1.5", "integer"});
}

TEST(PlantParams, NonFinite) {
  for (double bad : {std::nan(""), double(INFINITY), -double(INFINITY)}) {
    json j = defaults_json();
    j["arm"]["hydraulics"]["bulk_modulus_pa"] = bad;
    expect_error(j, {"arm.hydraulics.bulk_modulus_pa", "not finite", "Pa"});
  }
  // JSON text has no NaN; an overflowing literal must not sneak through as infinity.
  std::string text = model::default_plant_json_text();
  const auto at = text.find("4.0e8");
  ASSERT_NE(at, std::string::npos);
  text.replace(at, 5, "1e999");
  EXPECT_THROW(model::plant_params_from_json(parse_json_text(text, "bad.json"), "bad.json"), FieldError);
}

TEST(PlantParams, OutOfRange) {
  json j = defaults_json();
  j["arm"]["hydraulics"]["supply_pressure_pa"] = -1.0;
  expect_error(j, {"arm.hydraulics.supply_pressure_pa", "= -1", "out of range", "[100000, 50000000] Pa"});
}

TEST(PlantParams, UnknownFieldIsRejected) {
  json j = defaults_json();
  j["arm"]["boom"]["mas_kg"] = 20.0;
  expect_error(j, {"arm.boom.mas_kg", "not a known field"});
}

TEST(PlantParams, CrossFieldChecks) {
  json a = defaults_json();
  a["arm"]["actuators"][0]["cylinder"]["rod_m"] = 0.06;
  expect_error(a, {"arm.actuators[0].cylinder.rod_m", "bore_m"});
  json b = defaults_json();
  b["integration"]["rigid_body_step_s"] = 3e-4;
  expect_error(b, {"integration.rigid_body_step_s", "integer multiple", "hydraulic_step_s"});
  json c = defaults_json();
  c["arm"]["actuators"][2]["cylinder"]["stroke_m"] = 0.45;
  expect_error(c, {"arm.actuators[2].cylinder.stroke_m", "179 deg"});
  json d = defaults_json();
  d["arm"]["actuators"][1]["joint"] = "stick";
  expect_error(d, {"arm.actuators[1].joint", "\"boom\""});
  json e = defaults_json();
  e["arm"]["hydraulics"]["relief_crack_pa"] = 6.0e6;
  expect_error(e, {"arm.hydraulics.relief_crack_pa", "supply_pressure_pa"});
  json f = defaults_json();
  f["arm"]["actuators"][0]["cylinder"]["direction"] = 0;
  expect_error(f, {"direction", "+1 or -1"});
}

TEST(PlantParams, OverridesMergeOntoDefaults) {
  const auto p = model::plant_params_with_overrides(json{{"arm", {{"hydraulics", {{"bulk_modulus_pa", 2e8}}}}}}, "exp.json");
  EXPECT_DOUBLE_EQ(p.arm.hydraulics.bulk_modulus_pa, 2e8);
  EXPECT_DOUBLE_EQ(p.arm.hydraulics.supply_pressure_pa, 7e6);
  EXPECT_THROW(model::plant_params_with_overrides(json{{"arm", {{"typo", 1}}}}, "exp.json"), FieldError);
}

TEST(PlantParams, FileErrors) {
  EXPECT_THROW(model::load_plant_params_file("/nonexistent/p.json"), FieldError);
  const std::string path = ::testing::TempDir() + "/broken.json";
  std::ofstream(path) << "{ not json";
  try {
    model::load_plant_params_file(path);
    FAIL();
  } catch (const FieldError& e) {
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("not valid JSON"), std::string::npos);
  }
}

}  // namespace
}  // namespace hydroarm
