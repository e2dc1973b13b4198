#include "server/trends.hpp"

#include <cmath>
#include <map>

namespace hydroarm::server {

using nlohmann::json;

namespace {

// Indicator name -> value from a summary (NaN when absent).
std::vector<std::pair<std::string, double>> indicators(const json& s) {
  std::vector<std::pair<std::string, double>> out;
  auto scalar = [&](const char* key) {
    const auto it = s.find(key);
    out.emplace_back(key, it != s.end() && it->is_number() ? it->get<double>() : NAN);
  };
  auto per_joint = [&](const char* key) {
    const auto it = s.find(key);
    for (int j = 0; j < 3; ++j)
      out.emplace_back(std::string(key) + "_" + std::to_string(j + 1),
                       it != s.end() && it->is_array() && (*it)[j].is_number() ? (*it)[j].get<double>() : NAN);
  };
  scalar("payload_estimate_kg");
  scalar("payload_error_pct");
  scalar("payload_convergence_s");
  per_joint("disturbance_estimate_nm");
  per_joint("friction_estimate_n_s_m");
  per_joint("coulomb_estimate_n");
  per_joint("rms_error_mm");
  per_joint("endpoint_abs_error_mm");
  per_joint("rms_valve_command");
  return out;
}

}  // namespace

json health_trends(const std::vector<db::RunRecord>& runs, const TrendOptions& o) {
  std::map<std::string, std::vector<std::pair<std::int64_t, double>>> series;
  std::vector<std::string> order;
  // The estimator that produced each run's final estimates (the summary's: the last one it ran,
  // after any live switch; the run's `estimator` is the one it started with), and whether it
  // switched during the run (its estimates then mix two estimators).
  json produced_by = json::object();
  for (const auto& r : runs) {
    if (!r.summary.is_object()) continue;
    const auto est = r.summary.find("estimator");
    const auto hist = r.summary.find("estimator_history");
    produced_by[std::to_string(r.id)] = {
        {"estimator", est != r.summary.end() && est->is_string() ? *est : json(r.estimator)},
        {"switched_live", hist != r.summary.end() && hist->is_array() && hist->size() > 1}};
    for (const auto& [name, v] : indicators(r.summary)) {
      if (!series.count(name)) order.push_back(name);
      if (std::isfinite(v)) series[name].emplace_back(r.id, v);
    }
  }
  json out = json::array();
  for (const auto& name : order) {
    const auto& s = series[name];
    json ind = {{"indicator", name}, {"runs", json::array()}, {"values", json::array()}};
    for (const auto& [id, v] : s) {
      ind["runs"].push_back(id);
      ind["values"].push_back(v);
    }
    if (static_cast<int>(s.size()) <= o.n_baseline) {
      ind["status"] = "insufficient_baseline";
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
          {"indicators", out}};
}

}  // namespace hydroarm::server
