#include "tools/run_sinks.hpp"

#include <stdexcept>

namespace hydroarm::tools {

bool run_has_results(const std::string& status) { return status == "completed" || status == "diverged"; }

bool DecimatedSink::sample(std::int64_t seq, const std::vector<double>& row) {
  if (seq % every_ == 0) {
    write(seq, row);  // throws on an I/O error: the run ends "error" with its message
    last_written_ = true;
  } else {
    last_.assign(row.begin(), row.end());  // capacity reserved in begin(): no allocation
    last_seq_ = seq;
    last_written_ = false;
  }
  return true;
}

void DecimatedSink::write_last() {
  if (!last_written_) write(last_seq_, last_);
}

SamplesFormat parse_samples_format(const std::string& name) {
  if (name == "csv") return SamplesFormat::Csv;
  if (name == "npy") return SamplesFormat::Npy;
  throw std::invalid_argument("samples format '" + name + "' is not known; allowed: csv, npy");
}

const char* samples_file_name(SamplesFormat f) { return f == SamplesFormat::Csv ? "samples.csv" : "samples.npy"; }

CsvSink::CsvSink(const std::filesystem::path& path, int every, int gzip_level, SinkThread thread)
    : DecimatedSink(every), file_(path), gzip_level_(gzip_level), thread_(thread) {}

void CsvSink::begin(const std::vector<std::string>& columns) {
  if (gzip_level_ > 0) {
    gzip_.emplace(file_, gzip_level_);
    csv_.emplace([this](std::string_view s) { gzip_->write(s); }, columns);
  } else {
    csv_.emplace(file_, columns);
  }
  reserve(columns.size());
  if (thread_ == SinkThread::Background) pipe_.emplace(columns.size(), [this](std::span<const double> row) { csv_->row(row); });
}

void CsvSink::write(std::int64_t, std::span<const double> row) {
  if (pipe_)
    pipe_->push(row);
  else
    csv_->row(row);
}

void CsvSink::drain() {
  if (!pipe_) return;
  try {
    pipe_->finish();
  } catch (const std::exception& ex) {
    drain_error_ = ex.what();
  }
  pipe_.reset();  // joined: the rest (write_last) is written on this thread
}

void CsvSink::end(const std::string& status, const std::string&, const nlohmann::ordered_json&) {
  drain();  // in case the Runner did not (it always does)
  if (!run_has_results(status)) return;  // uncommitted: the partial file is removed
  if (!drain_error_.empty()) throw std::runtime_error(drain_error_);  // names the file
  write_last();
  if (gzip_) gzip_->finish();
  file_.commit();
}

void NpySink::begin(const std::vector<std::string>& columns) {
  npy_.emplace(file_, columns);
  reserve(columns.size());
}

void NpySink::end(const std::string& status, const std::string&, const nlohmann::ordered_json&) {
  if (!run_has_results(status)) return;
  write_last();
  npy_->finish();
  file_.commit();
}

McapSink::McapSink(const std::filesystem::path& path, int every, std::string config_json, McapFields fields)
    : DecimatedSink(every), file_(path), config_json_(std::move(config_json)), fields_(std::move(fields)) {}

void McapSink::begin(const std::vector<std::string>& columns) {
  mcap_.emplace([this](std::string_view b) { file_.write(b); }, columns);  // throws on an I/O error
  mcap_->config(std::move(config_json_), fields_);
  reserve(columns.size());
}

void McapSink::write(std::int64_t seq, std::span<const double> row) { mcap_->sample(seq, row); }

void McapSink::event(double t_s, const std::string& kind, const nlohmann::json& data) {
  // Before its tick's sample (Runner): in time order with the samples already written.
  mcap_->event(t_s, kind, data);
}

void McapSink::end(const std::string& status, const std::string&, const nlohmann::ordered_json& summary) {
  if (!run_has_results(status)) return;  // uncommitted: the partial file is removed
  write_last();  // as samples.csv: the run's last sample
  mcap_->summary(summary.dump(), status, fields_);
  mcap_->close();
  file_.commit();
}

void SummaryFileSink::end(const std::string& status, const std::string&, const nlohmann::ordered_json& summary) {
  if (!run_has_results(status)) return;
  file_.write(summary.dump(2) + "\n");
  file_.commit();
}

}  // namespace hydroarm::tools
