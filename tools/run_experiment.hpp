#pragma once
// `hydroarm-sim run --config E.json --out DIR`: one closed-loop experiment as fast as possible,
// writing DIR/samples.csv (or samples.npy) at 1 kHz and DIR/summary.json (and with --mcap FILE the run as MCAP). Same guarantees as openloop: inputs
// are validated first; no partial output is left behind on failure.

#include <atomic>
#include <string>

#include <nlohmann/json.hpp>

namespace hydroarm::tools {

struct RunOptions {
  std::string config_json;
  std::string out_dir;
  std::string mcap_file;  // empty: none
  std::string samples_format = "csv";  // "csv": DIR/samples.csv; "npy": DIR/samples.npy (binary)
};

// Returns the summary written to summary.json.
nlohmann::ordered_json run_experiment(const RunOptions& opt, const std::atomic<bool>& stop);

}  // namespace hydroarm::tools
