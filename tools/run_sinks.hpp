#pragma once
// hydroarm-sim's sinks of a run (run::SampleSink, driven by run::Runner): samples.csv, the
// progress line and summary.json. Files are written as NAME.partial and renamed into place only
// at a run that ended completed or diverged (AtomicFile): a stop or a failure leaves nothing.

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "interop/run_mcap.hpp"
#include "run/runner.hpp"
#include "tools/openloop.hpp"
#include "tools/output_files.hpp"

namespace hydroarm::tools {

using McapFields = interop::mcap::StringMap;

// True when a run ended with results worth writing (completed or diverged).
bool run_has_results(const std::string& status);

// DIR/samples.csv: every `every`-th sample (seq 0 first) and the run's last one; with
// `gzip_level` > 0 gzip'd at that zlib level (a sweep's samples.csv.gz).
class CsvSink : public run::SampleSink {
 public:
  CsvSink(const std::filesystem::path& path, int every, int gzip_level = 0);
  void begin(const std::vector<std::string>& columns) override;
  bool sample(std::int64_t seq, const std::vector<double>& row) override;
  void end(const std::string& status, const std::string& error, const nlohmann::ordered_json& summary) override;

 private:
  AtomicFile file_;
  std::optional<GzipWriter> gzip_;
  std::optional<CsvWriter> csv_;
  int every_, gzip_level_;
  std::vector<double> last_;      // the newest sample not written yet
  bool last_written_ = true;
};

// `hydroarm-sim run --mcap FILE`: the run as MCAP (interop::RunMcap) as it goes, the samples
// samples.csv has (every `every`-th and the last), its events, the config and summary as
// metadata. Memory: one chunk. Committed like the other files (FILE.partial until then).
class McapSink : public run::SampleSink {
 public:
  McapSink(const std::filesystem::path& path, int every, std::string config_json, McapFields fields);
  void begin(const std::vector<std::string>& columns) override;
  bool sample(std::int64_t seq, const std::vector<double>& row) override;
  void event(double t_s, const std::string& kind, const nlohmann::json& data) override;
  void end(const std::string& status, const std::string& error, const nlohmann::ordered_json& summary) override;

 private:
  AtomicFile file_;
  int every_;
  std::string config_json_;
  McapFields fields_;
  std::optional<interop::RunMcap> mcap_;
  std::int64_t last_seq_ = -1;
  std::vector<double> last_;  // the newest sample not written yet
  bool last_written_ = true;
};

// DIR/summary.json (the summary, indented by 2, a newline after).
class SummaryFileSink : public run::SampleSink {
 public:
  explicit SummaryFileSink(const std::filesystem::path& path) : file_(path) {}
  bool sample(std::int64_t, const std::vector<double>&) override { return true; }
  void end(const std::string& status, const std::string& error, const nlohmann::ordered_json& summary) override;

 private:
  AtomicFile file_;
};

// The progress line on a terminal (Progress), from the samples' t_s (column 0).
class ProgressSink : public run::SampleSink {
 public:
  ProgressSink(std::string label, double total_s, bool enabled) : progress_(std::move(label), total_s, enabled) {}
  bool sample(std::int64_t, const std::vector<double>& row) override {
    progress_.update(row[0]);
    return true;
  }
  void end(const std::string& status, const std::string&, const nlohmann::ordered_json&) override {
    if (run_has_results(status)) progress_.done();
  }

 private:
  Progress progress_;
};

}  // namespace hydroarm::tools
