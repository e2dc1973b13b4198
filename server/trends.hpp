#pragma once
// Health trends across runs (GET /api/trends). Per indicator (final estimates and their error,
// tracking RMS and end-point error, convergence time, control effort; per joint where it
// applies) the series over runs, an EWMA chart and a two-sided CUSUM chart against a baseline
// of the first runs, and the runs that are out of control:
//   baseline: mean mu and standard deviation sigma of the first n_baseline values, with sigma
//             floored at sigma_floor_rel * |mu| (identical runs would otherwise give sigma = 0);
//   EWMA:     z_i = lambda x_i + (1 - lambda) z_{i-1}, z_0 = mu; limits mu +- L sigma sqrt(lambda / (2 - lambda));
//   CUSUM:    S+_i = max(0, S+_{i-1} + (x_i - mu)/sigma - k), S-_i = max(0, S-_{i-1} - (x_i - mu)/sigma - k),
//             out of control when S+ or S- > h.
// A run is flagged for an indicator when either chart is out of control at it. `estimator_of_run`
// names the estimator that produced each run's final estimates (after live switches). Each
// indicator has a human `label` and its `unit`, and `truth` (aligned with `values`) where the
// summary knows the plant's value; `runs` gives each run's name and the experiment settings its
// config changed from the previous run's (`config_changes`: top-level keys, seed and name aside).
// Until an indicator has more than n_baseline values its baseline says how many it `have`.

#include <vector>

#include <nlohmann/json.hpp>

#include "db/run_store.hpp"

namespace hydroarm::server {

struct TrendOptions {
  int n_baseline = 5;
  double lambda = 0.2;
  double limit_sigmas = 3.0;  // L
  double cusum_k = 0.5;
  double cusum_h = 5.0;
  double sigma_floor_rel = 0.01;
};

// Runs in chronological order (by id); runs without a summary are skipped.
nlohmann::json health_trends(const std::vector<db::RunRecord>& runs, const TrendOptions& opt);

}  // namespace hydroarm::server
