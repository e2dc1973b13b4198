#include "tools/run_experiment.hpp"

#include <chrono>
#include <stdexcept>

#include "run/closed_loop.hpp"
#include "tools/openloop.hpp"
#include "tools/output_files.hpp"

namespace hydroarm::tools {

nlohmann::ordered_json run_experiment(const RunOptions& opt, const std::atomic<bool>& stop) {
  const run::Experiment exp = run::load_experiment_file(opt.config_json);
  run::ClosedLoop loop(exp, opt.config_json);
  const int per_sample = control_periods_per_sample(loop.plant_params().integration.control_period_s);

  OutputDir dir(opt.out_dir);
  AtomicFile samples(dir.path() / "samples.csv");
  const std::vector<std::string> cols = run::sample_columns(exp);
  CsvWriter csv(samples, cols);
  std::vector<double> row;
  row.reserve(cols.size());
  auto write_row = [&] {
    run::flatten_sample(exp, loop.sample(), row);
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
