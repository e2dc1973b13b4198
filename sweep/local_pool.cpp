#include "sweep/local_pool.hpp"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <mutex>
#include <thread>

#include "db/run_store.hpp"
#include "run/closed_loop.hpp"
#include "run/runner.hpp"
#include "tools/openloop.hpp"
#include "tools/output_files.hpp"
#include "tools/run_sinks.hpp"

namespace hydroarm::sweep {

namespace {

// zlib level 1: on a 61 s run's 45 MB samples.csv, 20.6 MB in 1.5 s, against 19.0 MB in 6.4 s at level 6
// (gzip -1/-6, measured): a full-keep member would otherwise spend most of its time compressing.
constexpr int kSamplesGzipLevel = 1;

std::string host_name() {
  char h[256] = {};
  if (gethostname(h, sizeof h - 1) != 0) return "";
  return h;
}

// Slurm's array task ids when an array task runs this member (sbatch sets them).
std::string slurm_task() {
  const char* job = std::getenv("SLURM_ARRAY_JOB_ID");
  const char* task = std::getenv("SLURM_ARRAY_TASK_ID");
  if (!job || !task) return "";
  return std::string(job) + "_" + task;
}

void write_result(const fs::path& mdir, const MemberResult& r) {
  tools::AtomicFile f(mdir / "result.json");
  f.write(to_json(r).dump(2) + "\n");
  f.commit();
}

}  // namespace

MemberResult run_member(const fs::path& dir, const SweepSpec& s, std::int64_t i, const std::atomic<bool>* stop) {
  if (i < 0 || i >= s.members)
    throw std::out_of_range("--index " + std::to_string(i) + " is out of range; the sweep has members 0 to " + std::to_string(s.members - 1));
  const fs::path mdir = member_dir(dir, s, i);
  MemberResult r;
  r.index = i;
  const MemberLock lock(dir, s, i);
  if (!lock.locked()) {
    r.status = "busy";
    return r;
  }
  // Done while we waited for it (another process finished it): nothing to do.
  if (const auto before = read_member_result(dir, s, i); before && before->done()) return *before;
  std::error_code ec;
  // A rerun starts clean: an earlier attempt's result must not outlive the files it describes.
  fs::remove(mdir / "result.json", ec);

  r.host = host_name();
  r.slurm_job_id = slurm_task();
  r.started_at = db::utc_now_iso8601();
  const auto t0 = std::chrono::steady_clock::now();
  std::string status;
  try {
    const run::Experiment e = member_experiment(s, i);
    {
      tools::AtomicFile f(mdir / "experiment.json");
      f.write(member_json(s, i).dump(2) + "\n");
      f.commit();
    }
    run::ClosedLoop loop(e, "sweep member " + std::to_string(i));
    tools::SummaryFileSink summary(mdir / "summary.json");
    std::optional<tools::CsvSink> samples;
    std::vector<run::SampleSink*> sinks = {&summary};
    const int every = s.keep.sample_every();
    if (every > 0) {  // samples on the 1 ms grid of samples.csv: the control period must divide it
      const int per_sample = tools::control_periods_per_sample(loop.plant_params().integration.control_period_s);
      samples.emplace(mdir / "samples.csv.gz", every * per_sample, kSamplesGzipLevel);
      sinks.insert(sinks.begin(), &*samples);
      r.sample_every = every * per_sample;
    }
    const std::atomic<bool> never{false};
    run::StopFlag flag(stop ? *stop : never);
    const run::Pacing as_fast_as_possible;
    run::Runner runner(loop, sinks, as_fast_as_possible, &flag);
    const run::RunResult rr = runner.run();
    status = rr.status;
    r.error = rr.error;
  } catch (const std::exception& x) {
    status = "error";
    r.error = x.what();
  }
  r.finished_at = db::utc_now_iso8601();
  r.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (status == "stopped") {  // interrupted: nothing that looks done; a rerun starts it again
    r.status = "stopped";
    return r;
  }
  r.status = status == "completed" || status == "diverged" ? status : "error";
  if (r.status == "error" && r.error.empty()) r.error = "the run ended " + status;
  if (r.status == "error") r.sample_every = 0;
  write_result(mdir, r);
  return r;
}

Progress run_local(const fs::path& dir, const SweepSpec& s, const LocalOptions& opts) {
  std::vector<std::int64_t> todo;
  Progress p;
  auto consider = [&](std::int64_t i) {
    if (i < 0 || i >= s.members)
      throw std::out_of_range("member " + std::to_string(i) + " is out of range; the sweep has members 0 to " + std::to_string(s.members - 1));
    ++p.total;
    const auto r = read_member_result(dir, s, i);
    if (r && r->done()) {
      ++p.skipped;
      ++p.done;
    } else {
      todo.push_back(i);
    }
  };
  if (opts.indices.empty()) {
    for (std::int64_t i = 0; i < s.members; ++i) consider(i);
  } else {
    std::vector<std::int64_t> once = opts.indices;  // a member listed twice must not run twice at once
    std::sort(once.begin(), once.end());
    once.erase(std::unique(once.begin(), once.end()), once.end());
    for (std::int64_t i : once) consider(i);
  }

  const int jobs = opts.jobs > 0 ? opts.jobs : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  const auto t0 = std::chrono::steady_clock::now();
  std::mutex m;
  std::size_t next = 0;
  std::int64_t ran = 0;
  if (opts.on_progress) opts.on_progress(p);
  auto worker = [&] {
    for (;;) {
      std::int64_t i;
      {
        std::lock_guard<std::mutex> l(m);
        if (next >= todo.size() || (opts.stop && opts.stop->load())) return;
        i = todo[next++];
      }
      MemberResult r;
      try {
        r = run_member(dir, s, i, opts.stop);
      } catch (const std::exception& x) {  // its files could not be written: a failure, not the pool's end
        r.index = i;
        r.status = "error";
        r.error = x.what();
      }
      if (opts.on_member && r.status != "stopped") opts.on_member(r);
      std::lock_guard<std::mutex> l(m);
      if (r.status == "stopped") continue;
      ++ran;
      if (r.status == "busy") {
        ++p.busy;
      } else if (r.done()) {
        ++p.done;
      } else {
        ++p.failed;
        if (p.first_error.empty()) p.first_error = "member " + std::to_string(i) + ": " + r.error;
      }
      p.elapsed_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      // ETA from this call's own members (the skipped ones took no time).
      const auto left = static_cast<double>(todo.size()) - static_cast<double>(ran);
      p.eta_s = p.elapsed_s / static_cast<double>(ran) * left;
      if (opts.on_progress) opts.on_progress(p);
    }
  };
  std::vector<std::thread> pool;
  const int n = static_cast<int>(std::min<std::size_t>(static_cast<std::size_t>(jobs), std::max<std::size_t>(todo.size(), 1)));
  for (int k = 0; k < n; ++k) pool.emplace_back(worker);
  for (auto& t : pool) t.join();
  p.elapsed_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (p.done + p.failed + p.busy == p.total) p.eta_s = 0.0;
  return p;
}

}  // namespace hydroarm::sweep
