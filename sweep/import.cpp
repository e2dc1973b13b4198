#include "sweep/import.hpp"

#include <charconv>
#include <cmath>
#include <fstream>
#include <memory>
#include <stdexcept>

#include <zlib.h>

#include "control/registry.hpp"
#include "run/closed_loop.hpp"

namespace hydroarm::sweep {

using nlohmann::json;

namespace {

constexpr std::size_t kLineBuffer = 1 << 20;  // a CSV row of samples is ~1 KB; 1 MiB bounds any row we wrote

struct GzClose {
  void operator()(gzFile f) const { gzclose(f); }
};
using GzFile = std::unique_ptr<std::remove_pointer_t<gzFile>, GzClose>;

std::vector<std::string> split_header(const std::string& line) {
  std::vector<std::string> out(1);
  for (char c : line) {
    if (c == ',') out.emplace_back();
    else if (c != '\n' && c != '\r') out.back() += c;
  }
  return out;
}

// The member's samples.csv.gz as rows of doubles, each row's tick (seq) from its t_s.
void read_samples(const fs::path& path, double control_period_s, std::vector<std::string>& columns, std::vector<std::int64_t>& seqs,
                  std::vector<double>& rows) {
  GzFile f(gzopen(path.c_str(), "rb"));
  if (!f) throw std::runtime_error(path.string() + ": cannot open");
  std::vector<char> buf(kLineBuffer);
  if (!gzgets(f.get(), buf.data(), static_cast<int>(buf.size()))) throw std::runtime_error(path.string() + ": no header");
  columns = split_header(buf.data());
  for (std::size_t line = 2; gzgets(f.get(), buf.data(), static_cast<int>(buf.size())); ++line) {
    const char* p = buf.data();
    const char* end = p + std::strlen(p);
    if (end > p && end[-1] != '\n' && !gzeof(f.get())) throw std::runtime_error(path.string() + ": line " + std::to_string(line) + " is too long");
    std::size_t n = 0;
    while (p < end && *p != '\n' && *p != '\r') {
      double v = 0;
      const auto r = std::from_chars(p, end, v);
      if (r.ec != std::errc()) throw std::runtime_error(path.string() + ": line " + std::to_string(line) + ", value " + std::to_string(n + 1) + " is not a number");
      rows.push_back(v);
      ++n;
      p = r.ptr;
      if (p < end && *p == ',') ++p;
    }
    if (n != columns.size())
      throw std::runtime_error(path.string() + ": line " + std::to_string(line) + " has " + std::to_string(n) + " values; the header has " +
                               std::to_string(columns.size()));
    seqs.push_back(std::llround(rows[rows.size() - n] / control_period_s));
  }
  int err = 0;
  gzerror(f.get(), &err);
  if (err != Z_OK && err != Z_STREAM_END) throw std::runtime_error(path.string() + ": " + gzerror(f.get(), &err));
}

json read_json(const fs::path& p) {
  std::ifstream f(p);
  if (!f) throw std::runtime_error(p.string() + ": cannot open");
  try {
    return json::parse(f);
  } catch (const json::exception& x) {
    throw std::runtime_error(p.string() + ": " + x.what());
  }
}

}  // namespace

bool import_member(const fs::path& dir, const SweepSpec& s, std::int64_t i, db::RunStore& store) {
  const auto r = read_member_result(dir, s, i);
  return r && import_member(dir, s, *r, store);
}

bool import_member(const fs::path& dir, const SweepSpec& s, const MemberResult& result, db::RunStore& store) {
  if (!result.done()) return false;
  const MemberResult* r = &result;
  const std::int64_t i = result.index;
  const std::string id = sweep_id(s);
  const run::Experiment e = member_experiment(s, i);
  const fs::path mdir = member_dir(dir, s, i);
  db::ImportedRun run;
  run.status = r->status;
  run.started_at = r->started_at;
  run.finished_at = r->finished_at;
  run.estimator = control::effective_estimator(e.controller, e.estimator);
  run.config = json::parse(run::to_json(e).dump());
  run.summary = read_json(mdir / "summary.json");
  run.columns = run::sample_columns(e);
  run.sweep_id = id;
  run.sweep_index = i;
  run.sweep_axes = json::parse(member_axes(s, i).dump());
  std::vector<std::int64_t> seqs;
  std::vector<double> rows;
  if (r->sample_every > 0) {
    std::vector<std::string> columns;
    read_samples(mdir / "samples.csv.gz", run::plant_params_for(e, "member").integration.control_period_s, columns, seqs, rows);
    if (columns != run.columns) throw std::runtime_error((mdir / "samples.csv.gz").string() + ": its columns are not the member's");
    run.sample_every = r->sample_every;
  }
  // One transaction per member: a run is in the store with all its samples, or not at all.
  db::Transaction t(store.database());
  const auto run_id = store.import_run(run);
  if (!run_id) return false;  // imported before
  if (!rows.empty()) store.append_samples(*run_id, seqs, rows);
  t.commit();
  return true;
}

ImportResult import_dir(const fs::path& dir, const SweepSpec& s, db::RunStore& store) {
  db::SweepRecord rec;
  rec.id = sweep_id(s);
  rec.name = s.name;
  rec.spec = json::parse(to_json(s).dump());
  rec.members = s.members;
  for (const Axis& a : s.axes) rec.axes.push_back(a.field);
  store.add_sweep(rec);
  ImportResult out;
  const auto in_store = store.sweep_member_runs(rec.id);
  for (std::int64_t i = 0; i < s.members; ++i) {
    if (in_store.count(i)) {
      ++out.already;
      continue;
    }
    const auto r = read_member_result(dir, s, i);
    if (!r || !r->done()) {
      ++out.not_done;
      continue;
    }
    try {
      if (import_member(dir, s, *r, store)) ++out.imported;
      else ++out.already;  // a concurrent importer got there first
    } catch (const std::exception& x) {  // this member's files; the store's own failures end the import
      if (dynamic_cast<const db::DbError*>(&x)) throw;
      ++out.failed;
      if (out.errors.size() < kKeptImportErrors) out.errors.push_back("member " + std::to_string(i) + ": " + x.what());
    }
  }
  return out;
}

}  // namespace hydroarm::sweep
