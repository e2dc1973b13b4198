#include "tools/run_experiment.hpp"

#include <chrono>
#include <stdexcept>

#include "control/closed_loop.hpp"
#include "tools/openloop.hpp"
#include "tools/output_files.hpp"
#include "tools/plant_columns.hpp"

namespace hydroarm::tools {

nlohmann::ordered_json run_experiment(const RunOptions& opt, const std::atomic<bool>& stop) {
  const control::Experiment exp = control::load_experiment_file(opt.config_json);
  control::ClosedLoop loop(exp, opt.config_json);
  const int per_sample = control_periods_per_sample(loop.plant_params().integration.control_period_s);
  const bool friction = exp.parameters.friction && exp.controller != "baseline";

  OutputDir dir(opt.out_dir);
  AtomicFile samples(dir.path() / "samples.csv");
  std::vector<std::string> cols = plant_columns();
  for (const char* c : {"q1_ref_rad", "q2_ref_rad", "q3_ref_rad", "e1_mm", "e2_mm", "e3_mm", "payload_hat_kg",
                        "tn1_hat_nm", "tn2_hat_nm", "tn3_hat_nm"})
    cols.emplace_back(c);
  const bool coulomb = exp.parameters.coulomb && exp.controller != "baseline";
  if (friction)
    for (const char* c : {"b1_hat_n_s_m", "b2_hat_n_s_m", "b3_hat_n_s_m"}) cols.emplace_back(c);
  if (coulomb)
    for (const char* c : {"f1_hat_n", "f2_hat_n", "f3_hat_n"}) cols.emplace_back(c);
  cols.emplace_back("payload_true_kg");
  CsvWriter csv(samples, cols);
  std::vector<double> row;
  row.reserve(cols.size());
  auto write_row = [&] {
    const auto& s = loop.sample();
    row.clear();
    append_plant_values(*s.truth, row);
    for (int i = 0; i < 3; ++i) row.push_back(s.ref.q[i]);
    for (int i = 0; i < 3; ++i) row.push_back(s.error_mm[i]);
    const int p = static_cast<int>(s.theta_hat.size());
    for (int j = 0; j < 4; ++j) row.push_back(p > 0 ? s.theta_hat[j] : NAN);
    if (friction)
      for (int j = 4; j < 7; ++j) row.push_back(s.theta_hat[j]);
    if (coulomb)
      for (int j = 7; j < 10; ++j) row.push_back(s.theta_hat[j]);
    row.push_back(s.truth->payload_kg);
    csv.row(row);
  };

  Progress progress("run", exp.duration_s, exp.duration_s > 3.0);
  const auto t0 = std::chrono::steady_clock::now();
  write_row();
  long k = 0;
  while (!loop.finished()) {
    loop.step();
    if (++k % per_sample == 0 || loop.finished()) write_row();  // every 1 ms, and the last sample
    progress.update(loop.sample().t_s);
    if (stop.load(std::memory_order_relaxed)) throw std::runtime_error("interrupted; no output written");
  }
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  progress.done();
  nlohmann::ordered_json summary = loop.summary(wall);
  AtomicFile sj(dir.path() / "summary.json");
  sj.write(summary.dump(2) + "\n");
  samples.commit();
  sj.commit();
  dir.keep();
  return summary;
}

}  // namespace hydroarm::tools
