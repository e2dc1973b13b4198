#include "server/trends.hpp"

#include <algorithm>
#include <cmath>
#include <map>

namespace hydroarm::server {

using nlohmann::json;

namespace {

struct Indicator {
  std::string name, label, unit;
  double value = NAN;  // NaN when the summary lacks it
  double truth = NAN;  // the plant's value where the summary knows it (payload, friction)
};

const char* const kJoint[] = {"joint 1 (swing)", "joint 2 (boom)", "joint 3 (stick)"};

// The indicators of a summary, with human names and units (1-based joints).
std::vector<Indicator> indicators(const json& s) {
  std::vector<Indicator> out;
  auto num = [&](const char* key, int j) -> double {
    const auto it = s.find(key);
    if (it == s.end()) return NAN;
    if (j < 0) return it->is_number() ? it->get<double>() : NAN;
    return it->is_array() && it->size() > static_cast<std::size_t>(j) && (*it)[j].is_number() ? (*it)[j].get<double>() : NAN;
  };
  auto scalar = [&](const char* key, const char* label, const char* unit, const char* truth = nullptr) {
    out.push_back({key, label, unit, num(key, -1), truth ? num(truth, -1) : NAN});
  };
  auto per_joint = [&](const char* key, const char* label, const char* unit, const char* truth = nullptr) {
    for (int j = 0; j < 3; ++j)
      out.push_back({std::string(key) + "_" + std::to_string(j + 1), std::string(label) + ", " + kJoint[j], unit,
                     num(key, j), truth ? num(truth, j) : NAN});
  };
  scalar("payload_estimate_kg", "payload estimate", "kg", "payload_true_kg");
  scalar("payload_error_pct", "payload estimate error", "%");
  scalar("payload_convergence_s", "payload convergence time", "s");
  per_joint("disturbance_estimate_nm", "disturbance estimate", "N·m");
  per_joint("friction_estimate_n_s_m", "viscous friction estimate", "N·s/m", "friction_true_n_s_m");
  per_joint("coulomb_estimate_n", "Coulomb friction estimate", "N", "coulomb_true_n");
  per_joint("rms_error_mm", "RMS tracking error", "mm");
  per_joint("endpoint_abs_error_mm", "end-point error", "mm");
  per_joint("rms_valve_command", "RMS valve command", "−1…1");
  return out;
}

// The experiment settings a run's config differs in from the previous run's (its seed and
// name aside): a change of experiment, not of health, explains a step in a series.
json config_changes(const json& prev, const json& cur) {
  json keys = json::array();
  if (!prev.is_object() || !cur.is_object()) return keys;
  for (auto it = cur.begin(); it != cur.end(); ++it) {
    if (it.key() == "seed" || it.key() == "name") continue;
    const auto p = prev.find(it.key());
    if (p == prev.end() || *p != *it) keys.push_back(it.key());
  }
  for (auto it = prev.begin(); it != prev.end(); ++it)
    if (!cur.contains(it.key())) keys.push_back(it.key());
  return keys;
}

}  // namespace

json health_trends(const std::vector<db::RunRecord>& runs, const TrendOptions& o) {
  std::map<std::string, std::vector<std::pair<std::int64_t, double>>> series;
  std::vector<std::string> order;
  // The estimator that produced each run's final estimates (the summary's: the last one it ran,
  // after any live switch; the run's `estimator` is the one it started with), and whether it
  // switched during the run (its estimates then mix two estimators).
  json produced_by = json::object();
  json runs_info = json::object();
  std::map<std::string, std::string> labels, units;
  std::map<std::string, std::vector<double>> truths;
  const json* prev_config = nullptr;
  for (const auto& r : runs) {
    if (!r.summary.is_object()) continue;
    const auto est = r.summary.find("estimator");
    const auto hist = r.summary.find("estimator_history");
    produced_by[std::to_string(r.id)] = {
        {"estimator", est != r.summary.end() && est->is_string() ? *est : json(r.estimator)},
        {"switched_live", hist != r.summary.end() && hist->is_array() && hist->size() > 1}};
    runs_info[std::to_string(r.id)] = {{"name", r.name},
                                       {"controller", r.controller},
                                       {"config_changes", prev_config ? config_changes(*prev_config, r.config) : json::array()}};
    prev_config = &r.config;
    for (const auto& ind : indicators(r.summary)) {
      if (!labels.count(ind.name)) {  // first seen (a value may be missing: series has no entry yet)
        order.push_back(ind.name);
        labels[ind.name] = ind.label;
        units[ind.name] = ind.unit;
      }
      if (!std::isfinite(ind.value)) continue;
      series[ind.name].emplace_back(r.id, ind.value);
      truths[ind.name].push_back(ind.truth);
    }
  }
  json out = json::array();
  for (const auto& name : order) {
    const auto& s = series[name];
    json ind = {{"indicator", name}, {"label", labels[name]}, {"unit", units[name]},
                {"runs", json::array()}, {"values", json::array()}};
    for (const auto& [id, v] : s) {
      ind["runs"].push_back(id);
      ind["values"].push_back(v);
    }
    const auto& tr = truths[name];
    if (std::any_of(tr.begin(), tr.end(), [](double t) { return std::isfinite(t); })) {
      ind["truth"] = json::array();
      for (double t : tr) ind["truth"].push_back(std::isfinite(t) ? json(t) : json(nullptr));
    }
    if (static_cast<int>(s.size()) <= o.n_baseline) {
      ind["status"] = "insufficient_baseline";
      ind["baseline"] = {{"runs", o.n_baseline}, {"have", s.size()}};
      out.push_back(ind);
      continue;
    }
    double mu = 0.0, var = 0.0;
    for (int i = 0; i < o.n_baseline; ++i) mu += s[i].second;
    mu /= o.n_baseline;
    for (int i = 0; i < o.n_baseline; ++i) var += (s[i].second - mu) * (s[i].second - mu);
    double sigma = o.n_baseline > 1 ? std::sqrt(var / (o.n_baseline - 1)) : 0.0;
    sigma = std::max({sigma, o.sigma_floor_rel * std::abs(mu), 1e-12});
    const double half = o.limit_sigmas * sigma * std::sqrt(o.lambda / (2.0 - o.lambda));
    json ewma = json::array(), cup = json::array(), cdn = json::array(), flagged = json::array();
    double z = mu, sp = 0.0, sn = 0.0;
    for (const auto& [id, x] : s) {
      z = o.lambda * x + (1.0 - o.lambda) * z;
      const double u = (x - mu) / sigma;
      sp = std::max(0.0, sp + u - o.cusum_k);
      sn = std::max(0.0, sn - u - o.cusum_k);
      ewma.push_back(z);
      cup.push_back(sp);
      cdn.push_back(sn);
      if (std::abs(z - mu) > half || sp > o.cusum_h || sn > o.cusum_h) flagged.push_back(id);
    }
    ind["status"] = flagged.empty() ? "in_control" : "out_of_control";
    ind["baseline"] = {{"runs", o.n_baseline}, {"mean", mu}, {"sigma", sigma}};
    ind["ewma"] = {{"lambda", o.lambda}, {"values", ewma}, {"lower", mu - half}, {"upper", mu + half}};
    ind["cusum"] = {{"k", o.cusum_k}, {"h", o.cusum_h}, {"upper", cup}, {"lower", cdn}};
    ind["flagged_runs"] = flagged;
    out.push_back(ind);
  }
  return {{"options", {{"baseline", o.n_baseline}, {"lambda", o.lambda}, {"L", o.limit_sigmas}, {"k", o.cusum_k},
                       {"h", o.cusum_h}, {"sigma_floor_rel", o.sigma_floor_rel}}},
          {"run_count", runs.size()},
          {"estimator_of_run", produced_by},
          {"runs", runs_info},
          {"indicators", out}};
}

}  // namespace hydroarm::server
