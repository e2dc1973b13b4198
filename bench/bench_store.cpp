// bench_store: the run store's ingest rate, bytes per stored sample and sample export rate,
// through the real code paths (not a test; run on purpose, figures in db/README.md).
//
//   build/bench/bench_store [--dir DIR] [--samples N] [--batch-runs K] [--members M]
//                           [--member-samples S] [--rt-seconds T] [--export-samples E] [--cols C]
//
// 1. single: one batch-mode StoreSink (server/run_sinks.hpp) into a StoreWriter, as fast as it
//    takes them (N samples).
// 2. concurrent: into one StoreWriter a real-time StoreSink paced at 1 kHz (the rig) and K
//    batch-mode StoreSinks (batch runs, N samples each) as fast as possible, and beside them, on
//    a connection of its own, a sweep import (M members of S samples, sweep/import.cpp's
//    transaction: import_run + append_samples with each row's tick). Ingest = the samples stored
//    when the batch runs and the import are written (the real-time run's so far included) / that
//    time; the real-time run goes on until then (at most T s) and must not fail.
// 3. bytes per stored sample: the store file after PRAGMA wal_checkpoint(TRUNCATE) / samples.
// 4. export: GET /api/runs/{id}/samples?format=csv|json through server::Service::handle and its
//    streamed body (the code the HTTP server calls), MB/s of body; and the raw read
//    (db::SampleReader) alone.
// Each line: "name: key=value ...". The machine is shared: run it a few times.

#include <CLI/CLI.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "db/run_store.hpp"
#include "run/runner.hpp"
#include "server/run_sinks.hpp"
#include "server/service.hpp"

namespace fs = std::filesystem;
using namespace hydroarm;
using clk = std::chrono::steady_clock;

namespace {

struct Options {
  std::string dir = "/tmp/bench_store";
  std::int64_t samples = 200000;
  int batch_runs = 2;
  int members = 20;
  std::int64_t member_samples = 10000;
  double rt_seconds = 120.0;  // at most: the real-time run ends when the others are done
  std::int64_t export_samples = 100000;
  int cols = 45;
};

double secs(clk::time_point a, clk::time_point b) { return std::chrono::duration<double>(b - a).count(); }

std::vector<std::string> columns(int n) {
  std::vector<std::string> c{"t_s"};
  for (int i = 1; i < n; ++i) c.push_back(std::string("c").append(std::to_string(i)));  // not "c" + ...: GCC 12's false -Wrestrict
  return c;
}

// A sample's values: t_s first, then values with full mantissas (as a simulation's are), cheap
// to make (the producers' cost must not be what is measured).
void fill_row(std::vector<double>& row, std::int64_t seq) {
  row[0] = static_cast<double>(seq) * 1e-3;
  const double t = static_cast<double>(seq) * 1.000000123e-3;
  for (std::size_t i = 1; i < row.size(); ++i) row[i] = (t + 0.1234567891 * static_cast<double>(i)) * (1.0 + 1e-7 * static_cast<double>(i)) - 3.3;
}

nlohmann::json config(const std::string& name) { return {{"name", name}, {"controller", "diarc"}, {"estimator", "ls"}}; }

// A run through StoreSink as the Runner drives it: begin, sample per tick, drain, end.
// rt: paced at 1 kHz (the rig, real-time mode); else as fast as possible (batch mode). n ticks,
// or fewer once *stop is set; *done counts the ticks fed.
bool feed(db::StoreWriter& w, std::int64_t run_id, int ncols, std::int64_t n, bool rt, const std::atomic<bool>* stop = nullptr,
          std::atomic<std::int64_t>* done = nullptr) {
  const int store_every = 1;
  run::Pacing pacing;
  pacing.target_rtf = rt ? 1.0 : 0.0;
  server::StoreSink sink(w, run_id, store_every, pacing, rt ? server::StoreSink::Mode::RealTime : server::StoreSink::Mode::Batch);
  const auto cols = columns(ncols);
  sink.begin(cols);
  std::vector<double> row(static_cast<std::size_t>(ncols));
  const auto t0 = clk::now();
  bool ok = true;
  for (std::int64_t seq = 0; seq < n && ok && !(stop && stop->load()); ++seq) {
    fill_row(row, seq);
    ok = sink.sample(seq, row);
    if (done) done->store(seq + 1);
    if (rt) std::this_thread::sleep_until(t0 + std::chrono::microseconds(1000 * (seq + 1)));
  }
  sink.drain();
  sink.end(ok ? "completed" : "error", sink.error(), nlohmann::ordered_json::object());
  if (!ok) std::fprintf(stderr, "run %lld: %s\n", static_cast<long long>(run_id), sink.error().c_str());
  return ok;
}

std::uintmax_t store_bytes(const std::string& path) {
  std::uintmax_t b = 0;
  for (const char* sfx : {"", "-wal", "-shm"}) {
    std::error_code ec;
    const auto s = fs::file_size(path + sfx, ec);
    if (!ec) b += s;
  }
  return b;
}

void checkpoint(const std::string& path) {
  db::RunStore s(path);
  s.database().exec("PRAGMA wal_checkpoint(TRUNCATE)");
}

std::string fresh(const Options& o, const std::string& name) {
  fs::create_directories(o.dir);
  const std::string p = (fs::path(o.dir) / (name + ".db")).string();
  for (const char* sfx : {"", "-wal", "-shm"}) fs::remove(p + sfx);
  return p;
}

void bench_single(const Options& o) {
  const std::string path = fresh(o, "single");
  std::int64_t id = 0;
  {
    db::RunStore s(path);
    id = s.create_run("batch", config("single"), columns(o.cols), 1);
  }
  const auto t0 = clk::now();
  {
    db::StoreWriter w(path, 2'000'000);
    feed(w, id, o.cols, o.samples, false);
    w.flush();
  }
  const double dt = secs(t0, clk::now());
  const auto wal = store_bytes(path);
  checkpoint(path);
  const auto bytes = store_bytes(path);
  std::printf("single: samples=%lld seconds=%.3f samples_per_s=%.0f bytes_before_checkpoint=%ju file_bytes=%ju bytes_per_sample=%.1f\n",
              static_cast<long long>(o.samples), dt, static_cast<double>(o.samples) / dt, wal, bytes,
              static_cast<double>(bytes) / static_cast<double>(o.samples));
}

void bench_concurrent(const Options& o) {
  const std::string path = fresh(o, "concurrent");
  std::int64_t rt_id = 0;
  std::vector<std::int64_t> batch_ids;
  const auto rt_n = static_cast<std::int64_t>(o.rt_seconds * 1000.0);
  {
    db::RunStore s(path);
    rt_id = s.create_run("realtime", config("rt"), columns(o.cols), 1);
    for (int k = 0; k < o.batch_runs; ++k) batch_ids.push_back(s.create_run("batch", config("batch"), columns(o.cols), 1));
  }
  const std::int64_t others = static_cast<std::int64_t>(o.batch_runs) * o.samples + static_cast<std::int64_t>(o.members) * o.member_samples;
  // The import's rows are read from files in the real thing: made before the clock starts.
  std::vector<std::int64_t> mseqs;
  std::vector<double> mrows;
  {
    std::vector<double> row(static_cast<std::size_t>(o.cols));
    for (std::int64_t i = 0; i < o.member_samples; ++i) {
      fill_row(row, i);
      mseqs.push_back(i);
      mrows.insert(mrows.end(), row.begin(), row.end());
    }
  }
  bool rt_ok = true;
  double import_s = 0.0, batch_s = 0.0, others_s = 0.0;
  std::atomic<bool> others_done{false};
  std::atomic<std::int64_t> rt_fed{0};
  std::int64_t rt_at_others_done = 0;
  const auto t0 = clk::now();
  {
    db::StoreWriter w(path, 2'000'000);
    std::vector<std::thread> th;
    // The real-time run writes until the others are done (at most --rt-seconds).
    th.emplace_back([&] { rt_ok = feed(w, rt_id, o.cols, rt_n, true, &others_done, &rt_fed); });
    for (auto id : batch_ids) th.emplace_back([&, id] { feed(w, id, o.cols, o.samples, false); });
    th.emplace_back([&] {
      db::RunStore s(path);
      for (int m = 0; m < o.members; ++m) {
        db::ImportedRun r;
        r.status = "completed";
        r.config = config("member");
        r.summary = nlohmann::json::object();
        r.columns = columns(o.cols);
        r.sweep_id = "benchsweep000000";
        r.sweep_index = m;
        r.sweep_axes = {{"payload_kg", m}};
        db::Transaction t(s.database());
        const auto id = s.import_run(r);
        if (id) s.append_samples(*id, mseqs, mrows);
        t.commit();
      }
      import_s = secs(t0, clk::now());
    });
    for (std::size_t i = 1; i + 1 < th.size(); ++i) th[i].join();
    batch_s = secs(t0, clk::now());
    th.back().join();
    w.flush();  // what the batch runs and the import handed over is written (and the rt run's so far)
    others_s = secs(t0, clk::now());
    rt_at_others_done = rt_fed.load();
    others_done = true;
    th.front().join();
    w.flush();
  }
  const std::int64_t total = rt_at_others_done + others;
  const double dt = others_s;
  checkpoint(path);
  const auto bytes = store_bytes(path);
  std::printf("concurrent: realtime_samples=%lld realtime_ok=%d batch_runs=%d x %lld members=%d x %lld total=%lld seconds=%.3f "
              "samples_per_s=%.0f batch_done_s=%.3f import_done_s=%.3f file_bytes=%ju bytes_per_sample=%.1f\n",
              static_cast<long long>(rt_at_others_done), rt_ok ? 1 : 0, o.batch_runs, static_cast<long long>(o.samples), o.members,
              static_cast<long long>(o.member_samples), static_cast<long long>(total), dt, static_cast<double>(total) / dt,
              batch_s, import_s, bytes, static_cast<double>(bytes) / static_cast<double>(total + (rt_fed.load() - rt_at_others_done)));
}

void bench_export(const Options& o) {
  const fs::path dir = fs::path(o.dir) / "export";
  fs::remove_all(dir);
  fs::create_directories(dir / "web");
  std::ofstream(dir / "web" / "index.html") << "<html></html>";
  server::ServiceConfig cfg;
  cfg.db_path = (dir / "store.db").string();
  cfg.web_root = (dir / "web").string();
  cfg.experiment_path = std::string(HYDROARM_SOURCE_DIR) + "/experiments/swing_diarc_ls.json";
  std::int64_t id = 0;
  {
    db::RunStore s(cfg.db_path);
    id = s.create_run("batch", config("export"), columns(o.cols), 1);
  }
  {
    db::StoreWriter w(cfg.db_path, 2'000'000);
    feed(w, id, o.cols, o.export_samples, false);
    w.flush();
    w.finish(id, "completed", nlohmann::json::object());
    w.flush();
  }
  checkpoint(cfg.db_path);
  {
    const auto t0 = clk::now();
    db::SampleReader r(cfg.db_path, id, 1);
    std::int64_t seq = 0, n = 0;
    std::span<const double> v;
    double sum = 0.0;
    while (r.next(seq, v)) {
      sum += v[1];
      ++n;
    }
    const double dt = secs(t0, clk::now());
    std::printf("read: rows=%lld seconds=%.3f rows_per_s=%.0f MB_per_s_of_doubles=%.1f (checksum %.3f)\n", static_cast<long long>(n), dt,
                static_cast<double>(n) / dt, static_cast<double>(n) * o.cols * 8 / dt / 1e6, sum);
  }
  server::Service svc(cfg);
  for (const char* format : {"csv", "json"}) {
    const auto t0 = clk::now();
    server::HttpResponse res = svc.handle(server::HttpRequest{"GET", "/api/runs/" + std::to_string(id) + "/samples?format=" + format, "", {}});
    std::size_t bytes = res.body.size();
    std::string part;
    bool more = static_cast<bool>(res.stream);
    while (more) {  // as the HTTP server sends it: a part at a time
      part.clear();
      more = res.stream(part);
      bytes += part.size();
    }
    const double dt = secs(t0, clk::now());
    std::printf("export_%s: status=%d rows=%lld bytes=%zu seconds=%.3f MB_per_s=%.1f\n", format, res.status,
                static_cast<long long>(o.export_samples), bytes, dt, static_cast<double>(bytes) / dt / 1e6);
  }
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  std::vector<std::string> only;
  CLI::App app{"bench_store: the run store's ingest rate, bytes per stored sample and sample export rate"};
  app.add_option("parts", only, "which parts to run (default: all)")->check(CLI::IsMember({"single", "concurrent", "export"}));
  app.add_option("--dir", o.dir, "where the stores are made")->capture_default_str();
  app.add_option("--samples", o.samples, "samples of each batch run")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--batch-runs", o.batch_runs, "batch runs beside the real-time one")->check(CLI::NonNegativeNumber)->capture_default_str();
  app.add_option("--members", o.members, "sweep members imported")->check(CLI::NonNegativeNumber)->capture_default_str();
  app.add_option("--member-samples", o.member_samples, "samples of each member")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--rt-seconds", o.rt_seconds, "the real-time run's longest duration [s]")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--export-samples", o.export_samples, "samples of the exported run")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--cols", o.cols, "columns of a sample")->check(CLI::Range(2, 1000))->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  auto want = [&](const char* s) { return only.empty() || std::find(only.begin(), only.end(), s) != only.end(); };
  if (want("single")) bench_single(o);
  if (want("concurrent")) bench_concurrent(o);
  if (want("export")) bench_export(o);
  return 0;
}
