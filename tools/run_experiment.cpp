#include "tools/run_experiment.hpp"

#include <filesystem>
#include <optional>
#include <stdexcept>
#include <vector>

#include "run/closed_loop.hpp"
#include "run/runner.hpp"
#include "tools/openloop.hpp"
#include "tools/output_files.hpp"
#include "tools/run_sinks.hpp"

namespace hydroarm::tools {

namespace {
// --mcap must name a file of its own: two files written to one path interleave and one commit
// fails after the whole run (found by a review: the user's samples.csv was lost).
void check_mcap_path(const std::filesystem::path& mcap, const std::filesystem::path& out_dir, const char* samples_file) {
  namespace fs = std::filesystem;
  const fs::path m = fs::weakly_canonical(fs::absolute(mcap)), d = fs::weakly_canonical(fs::absolute(out_dir));
  for (const fs::path& taken : {d, d / samples_file, d / "summary.json"})
    if (m == taken)
      throw std::invalid_argument("--mcap " + mcap.string() + " is " + (taken == d ? "the output directory" : "one of its files (" + taken.filename().string() + ")") +
                                  "; name a file of its own, e.g. " + (d / "run.mcap").string());
  if (fs::is_directory(m)) throw std::invalid_argument("--mcap " + mcap.string() + " is a directory; name a file");
}
}  // namespace

nlohmann::ordered_json run_experiment(const RunOptions& opt, const std::atomic<bool>& stop) {
  const SamplesFormat format = parse_samples_format(opt.samples_format);
  if (!opt.mcap_file.empty()) check_mcap_path(opt.mcap_file, opt.out_dir, samples_file_name(format));
  const run::Experiment exp = run::load_experiment_file(opt.config_json);
  run::ClosedLoop loop(exp, opt.config_json);
  const int per_sample = control_periods_per_sample(loop.plant_params().integration.control_period_s);

  OutputDir dir(opt.out_dir);
  // Commit order: the samples, then summary.json (each at the run's end, completed or diverged).
  // Every 1 ms, and the last sample.
  std::optional<CsvSink> csv;
  std::optional<NpySink> npy;
  run::SampleSink* samples = nullptr;
  if (format == SamplesFormat::Csv)
    samples = &csv.emplace(dir.path() / samples_file_name(format), per_sample, 0, SinkThread::Background);
  else
    samples = &npy.emplace(dir.path() / samples_file_name(format), per_sample);
  ProgressSink progress("run", exp.duration_s, exp.duration_s > 3.0);
  SummaryFileSink summary(dir.path() / "summary.json");
  std::optional<McapSink> mcap;
  std::vector<run::SampleSink*> sinks = {samples, &progress, &summary};
  if (!opt.mcap_file.empty()) {
    mcap.emplace(opt.mcap_file, per_sample, run::to_json(exp).dump(),
                 McapFields{{"name", exp.name}, {"written_by", "hydroarm-sim run"}, {"controller", exp.controller}, {"estimator", exp.estimator},
                               {"sample_every", std::to_string(per_sample)}});
    sinks.push_back(&*mcap);
  }
  run::StopFlag interrupt(stop);  // SIGINT
  const run::Pacing as_fast_as_possible;
  run::Runner runner(loop, sinks, as_fast_as_possible, &interrupt);
  const run::RunResult r = runner.run();
  if (r.status == "stopped") throw std::runtime_error("interrupted; no output written");
  if (r.status == "error") throw std::runtime_error(r.error);
  dir.keep();
  return r.summary;
}

}  // namespace hydroarm::tools
