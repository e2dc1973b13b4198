#include "tools/openloop.hpp"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <unistd.h>

#include "model/params.hpp"
#include "sim/plant.hpp"
#include "sim/valve_profile.hpp"
#include "tools/output_files.hpp"

namespace hydroarm::tools {

namespace {
double wall_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}
}  // namespace

int control_periods_per_sample(double control_period_s) {
  const double r = kSamplePeriodS / control_period_s;
  const double n = std::round(r);
  if (n < 1.0 || std::abs(r - n) > 1e-9 * n)
    throw std::invalid_argument("integration.control_period_s = " + std::to_string(control_period_s) +
                                " must divide the 1 ms sample period of samples.csv");
  return static_cast<int>(n);
}

Progress::Progress(std::string label, double total_s, bool enabled)
    : label_(std::move(label)), total_s_(total_s), enabled_(enabled && isatty(fileno(stderr))) {}

void Progress::update(double t_s) {
  if (!enabled_) return;
  const double now = wall_s();
  if (last_wall_s_ >= 0.0 && now - last_wall_s_ < 0.25) return;
  last_wall_s_ = now;
  std::fprintf(stderr, "\r%s: t = %.2f / %.2f s", label_.c_str(), t_s, total_s_);
  std::fflush(stderr);
}

void Progress::done() {
  if (enabled_ && last_wall_s_ >= 0.0) std::fprintf(stderr, "\n");
}

void run_openloop(const OpenLoopOptions& opt, const std::atomic<bool>& stop) {
  // 1. Validate every input before touching the output directory.
  if (!std::isfinite(opt.duration_s) || opt.duration_s <= 0.0 || opt.duration_s > 3600.0)
    throw std::invalid_argument("--duration = " + std::to_string(opt.duration_s) +
                                " is out of range; allowed (0, 3600] s");
  const model::PlantParams params =
      opt.params_json.empty() ? model::default_plant_params() : model::load_plant_params_file(opt.params_json);
  const sim::ValveProfile profile = sim::load_valve_profile(opt.valves_csv);
  const int per_sample = control_periods_per_sample(params.integration.control_period_s);
  sim::Plant plant(params, opt.q0_rad, opt.payload_kg);  // checks q0 and payload

  // 2. Run, writing to DIR/samples.csv.partial; renamed into place only when complete.
  OutputDir dir(opt.out_dir);
  AtomicFile file(dir.path() / "samples.csv");
  CsvWriter csv(file, sim::plant_state_columns());
  std::vector<double> row;
  row.reserve(csv.columns());
  const long n_samples = std::lround(std::floor(opt.duration_s / kSamplePeriodS + 1e-9));
  const double tc = params.integration.control_period_s;
  Progress progress("openloop", opt.duration_s, opt.duration_s > 3.0);
  auto write_row = [&] {
    row.clear();
    sim::append_plant_state(plant.truth().state, row);
    csv.row(row);
  };
  write_row();
  long period = 0;
  for (long k = 1; k <= n_samples; ++k) {
    for (int j = 0; j < per_sample; ++j, ++period) plant.step_control_period(profile.at(period * tc));
    write_row();
    progress.update(plant.truth().state.t_s);
    if (stop.load(std::memory_order_relaxed)) throw std::runtime_error("interrupted; no output written");
  }
  progress.done();
  file.commit();
  dir.keep();
}

}  // namespace hydroarm::tools
