#pragma once
// hydroarm-sim's sinks of a run (run::SampleSink, driven by run::Runner): samples.csv, the
// progress line and summary.json. Files are written as NAME.partial and renamed into place only
// at a run that ended completed or diverged (AtomicFile): a stop or a failure leaves nothing.

#include <cstdint>
#include <filesystem>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "interop/run_mcap.hpp"
#include "run/runner.hpp"
#include "tools/openloop.hpp"
#include "tools/output_files.hpp"
#include "tools/row_pipe.hpp"

namespace hydroarm::tools {

using McapFields = interop::mcap::StringMap;

// True when a run ended with results worth writing (completed or diverged).
bool run_has_results(const std::string& status);

// Every `every`-th sample (seq 0 first) and the run's last one, also when it is off that grid:
// what samples.csv, samples.npy and --mcap hold. A subclass writes a row in write() and calls
// write_last() at a run with results.
class DecimatedSink : public run::SampleSink {
 public:
  explicit DecimatedSink(int every) : every_(every < 1 ? 1 : every) {}
  bool sample(std::int64_t seq, const std::vector<double>& row) final;

 protected:
  virtual void write(std::int64_t seq, std::span<const double> row) = 0;  // throws on an I/O error
  void reserve(std::size_t columns) { last_.reserve(columns); }
  void write_last();

 private:
  int every_;
  std::int64_t last_seq_ = -1;
  std::vector<double> last_;  // the newest sample not written yet
  bool last_written_ = true;
};

// The file format of a run's samples: samples.csv (text, shortest round-trip numbers) or
// samples.npy (binary, NpyWriter).
enum class SamplesFormat { Csv, Npy };
SamplesFormat parse_samples_format(const std::string& name);  // "csv" | "npy"; throws naming the allowed
const char* samples_file_name(SamplesFormat f);                // "samples.csv" | "samples.npy"

// Where a sink formats and writes its rows: on the run's thread, or on a writer thread of its
// own (RowPipe) so that the text formatting overlaps the simulation. A sweep's pool already keeps
// every core busy with members, so its members write inline.
enum class SinkThread { Inline, Background };

// DIR/samples.csv; with `gzip_level` > 0 gzip'd at that zlib level (a sweep's samples.csv.gz).
// Background: the rows are formatted on a writer thread; drain() waits for it (the run's wall
// time includes the writing left when the simulation ends), and a write error ends the run
// "error" (at the next hand-over of 256 rows) or, found while draining, is thrown by end().
class CsvSink : public DecimatedSink {
 public:
  CsvSink(const std::filesystem::path& path, int every, int gzip_level = 0, SinkThread thread = SinkThread::Inline);
  void begin(const std::vector<std::string>& columns) override;
  void drain() override;
  void end(const std::string& status, const std::string& error, const nlohmann::ordered_json& summary) override;

 private:
  void write(std::int64_t seq, std::span<const double> row) override;
  AtomicFile file_;
  std::optional<GzipWriter> gzip_;
  std::optional<CsvWriter> csv_;
  int gzip_level_;
  SinkThread thread_;
  std::optional<RowPipe> pipe_;
  std::string drain_error_;  // the writer's failure found by drain()
};

// DIR/samples.npy (`hydroarm-sim run --samples-format npy`).
class NpySink : public DecimatedSink {
 public:
  NpySink(const std::filesystem::path& path, int every) : DecimatedSink(every), file_(path) {}
  void begin(const std::vector<std::string>& columns) override;
  void end(const std::string& status, const std::string& error, const nlohmann::ordered_json& summary) override;

 private:
  void write(std::int64_t, std::span<const double> row) override { npy_->row(row); }
  AtomicFile file_;
  std::optional<NpyWriter> npy_;
};

// `hydroarm-sim run --mcap FILE`: the run as MCAP (interop::RunMcap) as it goes, the samples
// samples.csv has, its events, the config and summary as metadata. Memory: one chunk.
// Committed like the other files (FILE.partial until then).
class McapSink : public DecimatedSink {
 public:
  McapSink(const std::filesystem::path& path, int every, std::string config_json, McapFields fields);
  void begin(const std::vector<std::string>& columns) override;
  void event(double t_s, const std::string& kind, const nlohmann::json& data) override;
  void end(const std::string& status, const std::string& error, const nlohmann::ordered_json& summary) override;

 private:
  void write(std::int64_t seq, std::span<const double> row) override;
  AtomicFile file_;
  std::string config_json_;
  McapFields fields_;
  std::optional<interop::RunMcap> mcap_;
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
