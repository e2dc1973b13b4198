#include "tools/run_sinks.hpp"

namespace hydroarm::tools {

bool run_has_results(const std::string& status) { return status == "completed" || status == "diverged"; }

CsvSink::CsvSink(const std::filesystem::path& path, int every, int gzip_level)
    : file_(path), every_(every < 1 ? 1 : every), gzip_level_(gzip_level) {}

void CsvSink::begin(const std::vector<std::string>& columns) {
  if (gzip_level_ > 0) {
    gzip_.emplace(file_, gzip_level_);
    csv_.emplace([this](std::string_view s) { gzip_->write(s); }, columns);
  } else {
    csv_.emplace(file_, columns);
  }
  last_.reserve(columns.size());
}

bool CsvSink::sample(std::int64_t seq, const std::vector<double>& row) {
  if (seq % every_ == 0) {
    csv_->row(row);  // throws on an I/O error: the run ends "error" with its message
    last_written_ = true;
  } else {
    last_.assign(row.begin(), row.end());
    last_written_ = false;
  }
  return true;
}

void CsvSink::end(const std::string& status, const std::string&, const nlohmann::ordered_json&) {
  if (!run_has_results(status)) return;  // uncommitted: the partial file is removed
  if (!last_written_) csv_->row(last_);  // the run's last sample, also off the 1 ms grid
  if (gzip_) gzip_->finish();
  file_.commit();
}

McapSink::McapSink(const std::filesystem::path& path, int every, std::string config_json, McapFields fields)
    : file_(path), every_(every < 1 ? 1 : every), config_json_(std::move(config_json)), fields_(std::move(fields)) {}

void McapSink::begin(const std::vector<std::string>& columns) {
  mcap_.emplace([this](std::string_view b) { file_.write(b); }, columns);  // throws on an I/O error
  mcap_->config(std::move(config_json_), fields_);
  last_.reserve(columns.size());
}

bool McapSink::sample(std::int64_t seq, const std::vector<double>& row) {
  if (seq % every_ == 0) {
    mcap_->sample(seq, row);
    last_written_ = true;
  } else {
    last_.assign(row.begin(), row.end());
    last_seq_ = seq;
    last_written_ = false;
  }
  return true;
}

void McapSink::event(double t_s, const std::string& kind, const nlohmann::json& data) {
  // Before its tick's sample (Runner): in time order with the samples already written.
  mcap_->event(t_s, kind, data);
}

void McapSink::end(const std::string& status, const std::string&, const nlohmann::ordered_json& summary) {
  if (!run_has_results(status)) return;  // uncommitted: the partial file is removed
  if (!last_written_) mcap_->sample(last_seq_, last_);  // as samples.csv: the run's last sample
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
