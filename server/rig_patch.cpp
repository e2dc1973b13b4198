#include "server/rig_patch.hpp"

#include "model/json_fields.hpp"
#include "run/closed_loop.hpp"
#include "server/problem.hpp"
#include "server/rig.hpp"

namespace hydroarm::server {

const std::set<std::string>& live_settings() {
  static const auto* k = new std::set<std::string>{  // never destroyed (threads may outlive static destruction)
      "payload_kg", "estimator", "faults", "gains", "baseline_gains", "trajectory", "controller", "target_realtime_factor"};
  return *k;
}

namespace {

using nlohmann::json;

const std::string kSource = "PATCH /api/rig";

// The patch as single-leaf patches ({"gains": {"k1_1_s": [...]}}): objects recurse, anything else
// (a number, an array such as trajectory.joints or a per-joint gain, null, {}) is one leaf.
std::vector<json> leaf_patches(const json& patch) {
  std::vector<json> out;
  for (auto it = patch.begin(); it != patch.end(); ++it) {
    if (it->is_object() && !it->empty())
      for (json& sub : leaf_patches(*it)) out.push_back(json{{it.key(), std::move(sub)}});
    else
      out.push_back(json{{it.key(), *it}});
  }
  return out;
}

// Adds a single-leaf patch into `into` (the leaves of one patch never overlap).
void add_leaf(json& into, const json& leaf) {
  const auto it = leaf.begin();
  if (it->is_object() && !it->empty() && into.contains(it.key()) && into[it.key()].is_object())
    add_leaf(into[it.key()], *it);
  else
    into[it.key()] = *it;
}

RigPatch parse_whole(const json& patch, const run::Experiment& settings);

// Leaves of one PATCH checked one by one (the settings have about 90; plant_overrides may add a few).
constexpr std::size_t kMaxLeavesCheckedAlone = 256;

// The patch's error, if it has one (a controller's own check throws std::invalid_argument).
std::optional<FieldProblem> problem_of(const json& patch, const run::Experiment& settings) {
  try {
    parse_whole(patch, settings);
    return std::nullopt;
  } catch (const FieldError& e) {
    return FieldProblem{field_of(e.what()), e.what()};
  } catch (const std::invalid_argument& e) {
    return FieldProblem{field_of(e.what()), e.what()};
  }
}

void add_distinct(std::vector<FieldProblem>& to, const std::optional<FieldProblem>& p) {
  if (!p) return;
  for (const auto& q : to)
    if (q.detail == p->detail) return;
  to.push_back(*p);
}

std::string summary_of(const std::vector<FieldProblem>& errors) {
  const std::size_t more = errors.size() - 1;
  if (more == 0) return errors.front().detail;
  return errors.front().detail + " (and " + std::to_string(more) + " more error" + (more == 1 ? "" : "s") + ")";
}

}  // namespace

FieldErrors::FieldErrors(std::vector<FieldProblem> errors) : FieldError(summary_of(errors)), errors_(std::move(errors)) {}

RigPatch parse_rig_patch(const json& patch, const run::Experiment& settings) {
  if (!patch.is_object()) field_error(kSource, "(top level)", "must be a JSON object");
  if (!problem_of(patch, settings)) return parse_whole(patch, settings);
  const std::vector<json> leaves = leaf_patches(patch);
  // Each leaf check parses the settings and builds a controller: a body of thousands of bad
  // leaves (64 KiB allows that) must not hold a handler thread for seconds. Beyond the bound,
  // larger than every setting together, only the whole patch's first error is reported.
  if (leaves.size() > kMaxLeavesCheckedAlone) {
    std::vector<FieldProblem> first;
    add_distinct(first, problem_of(patch, settings));
    throw FieldErrors(std::move(first));
  }
  // Which leaves fail on their own; then each of them beside the leaves that passed.
  std::vector<json> failed;
  json passed = json::object();
  for (const json& leaf : leaves) {
    if (problem_of(leaf, settings)) failed.push_back(leaf);
    else add_leaf(passed, leaf);
  }
  std::vector<FieldProblem> errors;
  for (const json& leaf : failed) {
    json with = passed;
    add_leaf(with, leaf);
    add_distinct(errors, problem_of(with, settings));
  }
  if (errors.empty()) add_distinct(errors, problem_of(patch, settings));  // only the whole fails: cross-field
  throw FieldErrors(std::move(errors));
}

namespace {

RigPatch parse_whole(const json& patch_in, const run::Experiment& settings) {
  const std::string& source = kSource;
  json patch = patch_in;
  RigPatch p;
  if (patch.contains("target_realtime_factor")) {
    const nlohmann::json& v = patch["target_realtime_factor"];
    if (!v.is_number() || !valid_realtime_factor(v.get<double>()))
      field_error(source, "target_realtime_factor",
                  "= " + v.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace) +
                      " must be 0 (as fast as possible) or a number in [" + format_number(kMinRealtimeFactor) + ", " +
                      format_number(kMaxRealtimeFactor) + "]");
    p.target_realtime_factor = v.get<double>();
    patch.erase("target_realtime_factor");
  }
  // The whole new settings, strictly, as an experiment file; then what a start would refuse.
  nlohmann::json j = nlohmann::json::parse(run::to_json(settings).dump());
  model::merge_overrides(j, patch);
  p.next = run::experiment_from_json(j, source);
  run::check_startable(p.next, source);

  const nlohmann::ordered_json n = run::to_json(p.next);
  for (const auto& key : live_settings())
    if (patch.contains(key)) p.live_echo[key] = nlohmann::json::parse(n[key].dump());
  if (p.target_realtime_factor) p.live_echo["target_realtime_factor"] = *p.target_realtime_factor;
  for (auto it = patch.begin(); it != patch.end(); ++it)
    if (!live_settings().count(it.key())) p.next_run_echo[it.key()] = *it;
  auto& c = p.live;
  if (patch.contains("payload_kg")) c.payload_kg = p.next.payload_kg;
  if (patch.contains("estimator")) c.estimator = p.next.estimator;
  if (patch.contains("faults")) c.faults = p.next.faults;
  if (patch.contains("controller")) c.controller = p.next.controller;
  if (patch.contains("trajectory")) c.trajectory = p.next.trajectory;
  if (patch.contains("gains") || patch.contains("baseline_gains")) {
    c.gains = p.next.arc;
    c.baseline_gains = p.next.baseline;
  }
  return p;
}

}  // namespace

}  // namespace hydroarm::server
