#include "server/settings_schema.hpp"

#include <regex>

#include "server/rig.hpp"
#include "server/rig_patch.hpp"

namespace hydroarm::server {

using nlohmann::ordered_json;

namespace {

constexpr const char* kJointNames[] = {"swing", "boom", "stick"};

std::string joint_label(int i) { return "joint " + std::to_string(i + 1) + " (" + kJointNames[i] + ")"; }

const nlohmann::json& descriptions() {  // never destroyed (threads may outlive static destruction)
  static const auto* d = new nlohmann::json(nlohmann::json::parse(settings_descriptions_json_text()));
  return *d;
}

// "trajectory.joints[1].move" -> "trajectory.joints[].move" and joint 1; other paths as they are.
std::string generic_path(const std::string& path, int& joint) {
  static const std::regex index(R"(\[(\d+)\])");
  std::smatch m;
  joint = -1;
  if (!std::regex_search(path, m, index)) return path;
  joint = std::stoi(m[1]);
  return m.prefix().str() + "[]" + m.suffix().str();
}

// The top-level setting a path belongs to ("gains" of "gains.k1_1_s").
std::string top_key(const std::string& path) { return path.substr(0, path.find_first_of(".[")); }

void describe(const std::string& path, ordered_json& entry) {
  int joint = -1;
  const std::string key = generic_path(path, joint);
  const nlohmann::json& d = descriptions().contains(key) ? descriptions()[key] : nlohmann::json::object();
  const std::string label = d.value("label", "");
  entry["label"] = joint >= 0 && !label.empty() ? joint_label(joint) + " " + label : label;
  entry["symbol"] = d.value("symbol", "");
  entry["description"] = d.value("description", "");
  entry["when"] = live_settings().count(top_key(path)) ? "live" : "next run";
  if (entry["type"] == "vector" && entry["size"] == 3) entry["entries"] = {joint_label(0), joint_label(1), joint_label(2)};
}

}  // namespace

ordered_json settings_schema_json(const run::Experiment& settings) {
  ordered_json schema = run::settings_schema(settings);
  // Not an experiment field: the rig's pacing (0, or [kMinRealtimeFactor, kMaxRealtimeFactor]).
  schema["target_realtime_factor"] = {{"type", "number"}, {"min", 0.0}, {"max", kMaxRealtimeFactor},
                                      {"min_nonzero", kMinRealtimeFactor}, {"unit", ""}};
  for (auto it = schema.begin(); it != schema.end(); ++it) describe(it.key(), it.value());
  return schema;
}

}  // namespace hydroarm::server
