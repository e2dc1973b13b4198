#pragma once
// `hydroarm-sim openloop`: applies a valve-command profile to the plant and writes
// DIR/samples.csv at 1 kHz (true values). Everything is validated before DIR is touched;
// on any failure (or Ctrl-C) no partial output is left behind.

#include <atomic>
#include <string>

#include "model/arm_kinematics.hpp"

namespace hydroarm::tools {

inline constexpr double kSamplePeriodS = 1e-3;  // samples.csv rate: 1 kHz

struct OpenLoopOptions {
  std::string valves_csv;
  std::string out_dir;
  std::string params_json;  // empty: the shipped defaults
  double duration_s = 0.0;
  double payload_kg = 0.0;
  model::Vec3 q0_rad{0.0, 0.3, -1.2};
};

// Throws on bad input (hydroarm::FieldError / std::invalid_argument / std::runtime_error).
// `stop` is polled between control periods (set by a signal handler).
void run_openloop(const OpenLoopOptions& opt, const std::atomic<bool>& stop);

// Number of control periods per output sample; throws if 1 ms is not a multiple of the period.
int control_periods_per_sample(double control_period_s);

// Prints "\r<label>: t = 3.20 / 10.00 s" at most every 0.25 s wall time, on a terminal only.
class Progress {
 public:
  Progress(std::string label, double total_s, bool enabled);
  void update(double t_s);
  void done();

 private:
  std::string label_;
  double total_s_;
  bool enabled_;
  double last_wall_s_ = -1.0;
};

}  // namespace hydroarm::tools
