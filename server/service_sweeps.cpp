// Parameter sweeps (issue 14) on the server: POST/GET/DELETE /api/sweeps and GET /api/sweeps/{id},
// the sweep's directory (sweep/layout.hpp) under ServiceConfig::sweep_dir, the local executor (a
// thread running the members one after another, or `batch_workers` at a time, each imported into
// the store as it ends) and the Slurm one (sbatch, then a poller importing what is done), and the
// sweep_progress messages for the WebSocket's JSON clients.
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <optional>

#include <spdlog/spdlog.h>

#include "model/json_fields.hpp"
#include "server/routes.hpp"
#include "server/service.hpp"
#include "sweep/import.hpp"
#include "sweep/local_pool.hpp"
#include "sweep/slurm.hpp"

extern char** environ;

namespace hydroarm::server {

namespace fs = std::filesystem;
using nlohmann::json;
using steady = std::chrono::steady_clock;

// Bounds by construction: a sweep's members (what one request may make the server run and the
// store hold), its simulated time (ServiceConfig::max_sweep_seconds) and the members' table page.
constexpr std::int64_t kMaxSweepMembers = 10000;
// A page of 1000 rows is ~2.3 MB of JSON, built under the store's lock in ~0.2 s; 10 000 took
// 4.9 s and ~400 MB of the server's memory per request (a review measured it).
constexpr int kDefaultMemberPage = 1000, kMaxMemberPage = 1000;
constexpr std::size_t kKeptFailures = 100;  // failed members (index, error) a sweep's state lists
constexpr auto kProgressPeriod = std::chrono::milliseconds(500);  // <= 2 sweep_progress per second
constexpr auto kSlurmPollPeriod = std::chrono::seconds(2);        // squeue/sacct are cluster-wide queries
constexpr std::size_t kKeptSweepJobs = 100;            // finished jobs whose state stays in memory
constexpr const char* kRetryAfterSeconds = "30";       // a sweep of small members takes about that

struct SweepJob {
  std::string id, executor;
  fs::path dir;
  sweep::SweepSpec spec;
  std::atomic<bool> stop{false};
  bool server_stopping = false;  // under sweep_m_: the stop is the server's (state stays resumable)
  // Under Service::sweep_m_:
  std::string state = "running";  // running | done | cancelled | failed | stopped
  std::string error;
  std::int64_t total = 0, done = 0, failed = 0, done_at_start = 0;
  std::int64_t busy = 0;  // members another process was running (their lock held): left to it
  double eta_s = -1.0;
  steady::time_point started = steady::now();
  steady::time_point last_sent{};
  bool progress_due = false;  // a sweep_progress not yet drained
  std::vector<std::string> job_ids;  // Slurm
  std::vector<std::pair<std::int64_t, std::string>> failures;  // the first kKeptFailures failed members
};

namespace {

// "spec: field 'axes[0].field' ..." names "axes[0].field"; the body's field is "spec.axes[0].field".
std::string body_field(const std::string& what) {
  const std::string f = field_of(what);
  return f.empty() ? "spec" : f.rfind("spec", 0) == 0 ? f : "spec." + f;
}

HttpResponse spec_problem(const std::string& what) { return problem(422, "Invalid field", what, body_field(what)); }

// The absolute path of an executable named `name` on $PATH, if any (no shell).
std::optional<std::string> on_path(const std::string& name) {
  const char* path = std::getenv("PATH");
  std::string dirs = path ? path : "/usr/bin:/bin";
  for (std::size_t at = 0; at <= dirs.size();) {
    const auto colon = std::min(dirs.find(':', at), dirs.size());
    const fs::path candidate = fs::path(dirs.substr(at, colon - at)) / name;
    if (::access(candidate.c_str(), X_OK) == 0) return candidate.string();
    at = colon + 1;
  }
  return std::nullopt;
}

// hydroarm-sim beside this executable: build/tools/hydroarm-sim for build/server/hydroarm-server
// (and build/tests/...), or the same directory once installed.
std::string default_sim_executable() {
  std::error_code ec;
  const fs::path self = fs::read_symlink("/proc/self/exe", ec);
  if (ec) return "hydroarm-sim";
  for (const fs::path& p : {self.parent_path().parent_path() / "tools" / "hydroarm-sim", self.parent_path() / "hydroarm-sim"})
    if (fs::exists(p, ec)) return p.string();
  return (self.parent_path() / "hydroarm-sim").string();
}

// Runs argv (no shell) and waits; its exit status, -1 if it could not start.
int run_command(const std::vector<std::string>& argv) {
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  pid_t pid = 0;
  if (posix_spawnp(&pid, args[0], nullptr, nullptr, args.data(), environ) != 0) return -1;
  int status = 0;
  if (waitpid(pid, &status, 0) < 0) return -1;
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

// Whether an axis sets duration_s (then each member's duration counts, else the base's).
bool duration_varies(const sweep::SweepSpec& s) {
  return std::any_of(s.axes.begin(), s.axes.end(), [](const sweep::Axis& a) { return a.field == "duration_s"; });
}

// The remaining time from the members ended by this run of the sweep (-1: none yet).
double eta(const SweepJob& j) {
  const std::int64_t ended = j.done + j.failed - j.done_at_start;
  const std::int64_t left = j.total - j.done - j.failed;
  if (ended <= 0) return -1.0;
  const double elapsed = std::chrono::duration<double>(steady::now() - j.started).count();
  return left <= 0 ? 0.0 : elapsed / static_cast<double>(ended) * static_cast<double>(left);
}

json eta_json(double eta_s) { return eta_s < 0 ? json(nullptr) : json(eta_s); }

json progress_json(const SweepJob& j) {
  return {{"type", "sweep_progress"}, {"id", j.id},     {"state", j.state}, {"done", j.done},
          {"failed", j.failed},        {"total", j.total}, {"eta_s", eta_json(j.eta_s)}};
}

// A sweep as GET /api/sweeps lists it: the store's record, and this process's state of it if it
// ran it (else "stored": done counts the members in the store; failed is unknown there).
json sweep_json(const db::SweepRecord& r, std::int64_t in_store, const SweepJob* job) {
  json j = {{"id", r.id},           {"name", r.name},     {"members", r.members}, {"axes", r.axes},
            {"created_at", r.created_at}, {"state", "stored"}, {"done", in_store},   {"failed", nullptr},
            {"total", r.members},   {"eta_s", nullptr},   {"executor", nullptr},  {"in_store", in_store},
            {"error", nullptr}};
  if (job) {
    j["state"] = job->state;
    j["done"] = job->done;
    j["failed"] = job->failed;
    j["total"] = job->total;
    j["eta_s"] = eta_json(job->state == "running" ? job->eta_s : -1.0);
    j["executor"] = job->executor;
    if (!job->error.empty()) j["error"] = job->error;
    if (!job->job_ids.empty()) j["slurm_job_ids"] = job->job_ids;
    json f = json::array();
    for (const auto& [index, error] : job->failures) f.push_back({{"index", index}, {"error", error}});
    j["failures"] = std::move(f);
  }
  return j;
}

db::SweepRecord sweep_record(const sweep::SweepSpec& s, const std::string& id) {
  db::SweepRecord r;
  r.id = id;
  r.name = s.name;
  r.spec = sweep::to_json(s);
  r.members = s.members;
  for (const auto& a : s.axes) r.axes.push_back(a.field);
  r.created_at = db::utc_now_iso8601();
  return r;
}

// Imports member i, logging a store failure (the member's files stay: a later import takes it).
void import_logged(const SweepJob& job, std::int64_t i, db::RunStore& store) {
  try {
    sweep::import_member(job.dir, job.spec, i, store);
  } catch (const std::exception& e) {
    spdlog::error("sweep {}: member {} not imported: {}", job.id, i, e.what());
  }
}

struct SweepRequest {
  std::string executor = "local";
  sweep::SlurmOptions slurm;
};

// The body's fields other than spec, strictly: unknown fields and bad types are named.
std::optional<HttpResponse> read_request(const json& j, SweepRequest& out) {
  for (auto it = j.begin(); it != j.end(); ++it)
    if (it.key() != "spec" && it.key() != "executor" && it.key() != "slurm")
      return problem(422, "Invalid field", "\"" + it.key() + "\" is not a field; allowed: spec, executor, slurm", it.key());
  if (!j.contains("spec") || !j["spec"].is_object())
    return problem(422, "Missing field", "expected {\"spec\": {...}} (a sweep spec, its base experiment inline)", "spec");
  if (j.contains("executor")) {
    if (!j["executor"].is_string() || (j["executor"] != "local" && j["executor"] != "slurm"))
      return problem(422, "Not allowed", "executor = " + dump_safe(j["executor"]) + " is not allowed; allowed: \"local\", \"slurm\"", "executor");
    out.executor = j["executor"];
  }
  if (!j.contains("slurm")) return std::nullopt;
  if (out.executor != "slurm") return problem(422, "Not allowed", "slurm options need \"executor\": \"slurm\"", "slurm");
  const json& s = j["slurm"];
  if (!s.is_object()) return problem(422, "Invalid field", "slurm must be an object {partition, time, max_parallel}", "slurm");
  for (auto it = s.begin(); it != s.end(); ++it) {
    const std::string field = "slurm." + it.key();
    if (it.key() == "partition" || it.key() == "time") {
      if (!it->is_string() || it->get<std::string>().size() > 64)
        return problem(422, "Invalid field", field + " must be a string of at most 64 characters", field);
      (it.key() == "partition" ? out.slurm.partition : out.slurm.time_limit) = it->get<std::string>();
    } else if (it.key() == "max_parallel") {
      if (!it->is_number_integer() || *it < 0 || *it > kMaxSweepMembers)
        return problem(422, "Out of range", field + " = " + dump_safe(*it) + " is out of range; allowed: an integer in [0, " +
                                                std::to_string(kMaxSweepMembers) + "] (0: no throttle)", field);
      out.slurm.max_parallel = *it;
    } else {
      return problem(422, "Invalid field", "\"" + field + "\" is not a field; allowed: partition, time, max_parallel", field);
    }
  }
  return std::nullopt;
}

}  // namespace

HttpResponse Service::post_sweep(const std::string& body) {
  json j;
  HttpResponse err;
  if (!parse_body(body, j, err, false)) return err;
  if (!j.is_object()) return problem(422, "Invalid field", "the body must be a JSON object", "");
  SweepRequest req;
  if (auto bad = read_request(j, req)) return *bad;
  sweep::SweepSpec spec;
  double seconds = 0.0;
  try {
    spec = sweep::sweep_from_json(j["spec"], "spec", "", false);  // no base_dir: a base path is refused
    if (spec.members < 1 || spec.members > kMaxSweepMembers)
      return problem(422, "Out of range", "spec.members = " + std::to_string(spec.members) + " is out of range; allowed [1, " +
                                              std::to_string(kMaxSweepMembers) + "] per sweep on the server (hydroarm-sim sweep runs larger ones)",
                     "spec.members");
    // The bound first when it is members x the base's duration (reading 10 000 members takes ~2 s).
    seconds = static_cast<double>(spec.members) * spec.base.duration_s;
    if (duration_varies(spec) || seconds <= cfg_.max_sweep_seconds) seconds = sweep::check_members(spec, "spec");
  } catch (const FieldError& e) {
    return spec_problem(e.what());
  } catch (const std::invalid_argument& e) {
    return spec_problem(e.what());
  }
  if (seconds > cfg_.max_sweep_seconds)
    return problem(422, "Out of range",
                   "the sweep's " + std::to_string(spec.members) + " members add up to " + format_number(seconds) +
                       " s of simulated time; at most " + format_number(cfg_.max_sweep_seconds) + " s per sweep (--max-sweep-seconds)",
                   "spec.members");
  if (req.executor == "slurm") {
    req.slurm.sim_executable = cfg_.sim_executable.empty() ? default_sim_executable() : cfg_.sim_executable;
    try {  // before the directory is made: a refused option leaves nothing behind
      sweep::check_slurm_options(req.slurm);
    } catch (const std::invalid_argument& e) {
      const std::string what = e.what();
      const char* field = what.rfind("--partition", 0) == 0 ? "slurm.partition" : what.rfind("--time", 0) == 0 ? "slurm.time"
                          : what.rfind("--max-parallel", 0) == 0 ? "slurm.max_parallel" : "executor";
      return problem(field[0] == 'e' ? 503 : 422, field[0] == 'e' ? "Executor unavailable" : "Invalid field", what, field);
    }
    if (!on_path("sbatch"))
      return problem(503, "Executor unavailable", "executor \"slurm\": sbatch is not on this server's PATH (no Slurm client here); use \"local\"", "executor");
    if (::access(req.slurm.sim_executable.c_str(), X_OK) != 0)
      return problem(503, "Executor unavailable", "executor \"slurm\": hydroarm-sim is not at " + req.slurm.sim_executable + " (--sim-exe)", "executor");
  }
  const std::string id = sweep::sweep_id(spec);
  auto job = std::make_shared<SweepJob>();
  job->id = id;
  job->executor = req.executor;
  job->dir = fs::path(cfg_.sweep_dir) / id;
  job->total = spec.members;
  {
    // The one active slot is taken before the directory and the submission (which may take a
    // while: sbatch), so the lock is never held across them (the broadcaster drains progress).
    std::lock_guard<std::mutex> l(sweep_m_);
    if (sweep_active_) {
      HttpResponse r = problem(429, "", "sweep " + sweep_active_->id + " (" + sweep_active_->spec.name + ") is active: " +
                                            std::to_string(sweep_active_->done) + " of " + std::to_string(sweep_active_->total) +
                                            " members done; one sweep runs at a time (DELETE /api/sweeps/" + sweep_active_->id + " cancels it)",
                               "spec");
      r.headers.emplace_back("Retry-After", kRetryAfterSeconds);
      return r;
    }
    job->spec = spec;
    sweep_active_ = job;
  }
  std::optional<HttpResponse> refused;
  try {
    refused = start_sweep_files(*job, req.slurm);
  } catch (...) {  // the store (503): the slot is given back whatever failed
    std::lock_guard<std::mutex> l(sweep_m_);
    sweep_active_.reset();
    throw;
  }
  if (refused) {
    std::lock_guard<std::mutex> l(sweep_m_);
    sweep_active_.reset();
    return *refused;
  }
  if (sweep_thread_.joinable()) sweep_thread_.join();  // the previous sweep's, finished (this one holds the slot)
  std::lock_guard<std::mutex> l(sweep_m_);
  sweep_jobs_[id] = job;
  if (sweep_jobs_.size() > kKeptSweepJobs)
    for (auto it = sweep_jobs_.begin(); it != sweep_jobs_.end(); ++it)
      if (it->second != job) {
        sweep_jobs_.erase(it);
        break;
      }
  sweep_thread_ = std::thread([this, job] { job->executor == "slurm" ? poll_sweep_slurm(job) : run_sweep_local(job); });
  return json_response(202, {{"id", id}, {"members", job->total}, {"executor", job->executor},
                             {"status_url", "/api/sweeps/" + id}, {"directory", job->dir.string()}});
}

std::optional<HttpResponse> Service::start_sweep_files(SweepJob& job, const sweep::SlurmOptions& slurm) {
  try {
    sweep::prepare_dir(job.dir, job.spec);
  } catch (const std::exception& e) {
    // Another sweep's files there (a hash collision, or a directory edited by hand): a conflict;
    // anything else is this server's --sweep-dir, not the request.
    const bool other_sweep = std::string(e.what()).find(" holds sweep ") != std::string::npos;
    return problem(other_sweep ? 409 : 503, other_sweep ? "" : "Sweep directory unavailable",
                   std::string("the sweep's directory cannot be used: ") + e.what(), other_sweep ? "spec" : "");
  }
  if (job.executor == "slurm") try {
      // Members the store has already (imported from elsewhere) are not submitted again, nor
      // those whose files say done.
      sweep::SlurmOptions opts = slurm;
      std::map<std::int64_t, std::int64_t> in_store;
      {
        std::lock_guard<std::mutex> sl(store_m_);
        in_store = store_.sweep_member_runs(job.id);
      }
      for (std::int64_t i = 0; i < job.spec.members; ++i)
        if (!in_store.count(i))
          if (const auto r = sweep::read_member_result(job.dir, job.spec, i); !r || !r->done()) opts.indices.push_back(i);
      if (!opts.indices.empty()) job.job_ids = sweep::submit_slurm(job.dir, job.spec, opts).job_ids;
    } catch (const std::exception& e) {  // nothing runs; the directory stays (the same spec again uses it)
      return problem(503, "Executor unavailable", std::string("executor \"slurm\": the submission failed: ") + e.what(), "executor");
    }
  std::lock_guard<std::mutex> sl(store_m_);
  store_.add_sweep(sweep_record(job.spec, job.id));  // a sweep seen before keeps its first record
  return std::nullopt;
}

void Service::sweep_member_ended(SweepJob& job, bool done, bool failed) {
  std::lock_guard<std::mutex> l(sweep_m_);
  job.done += done;
  job.failed += failed;
  job.eta_s = eta(job);
  job.progress_due = true;
}

void Service::sweep_finished(SweepJob& job) {
  {
    std::lock_guard<std::mutex> l(sweep_m_);
    if (job.stop.load())
      job.state = job.server_stopping ? "stopped" : "cancelled";
    else
      job.state = job.failed > 0 || job.done < job.total ? "failed" : "done";
    if (job.busy > 0 && job.error.empty())
      job.error = std::to_string(job.busy) + " member(s) were running in another process (hydroarm-sim sweep on the same directory): left to it";
    job.eta_s = -1.0;
    job.progress_due = true;  // the final message: drained at once whatever the throttle
    if (sweep_active_.get() == &job) sweep_active_.reset();
  }
  sweep_cv_.notify_all();
  spdlog::info("sweep {}: {} ({} of {} done, {} failed)", job.id, job.state, job.done, job.total, job.failed);
}

void Service::run_sweep_local(const std::shared_ptr<SweepJob>& job) {
  try {
    db::RunStore store(cfg_.db_path);  // this thread's connection (a RunStore is one per thread)
    // Resume: what is done is imported (idempotent) and skipped; the rest runs, failed ones again.
    std::vector<std::int64_t> todo;
    std::int64_t done = 0;
    // Members the store has (imported from a hydroarm-sim sweep of the same spec, or an earlier
    // run of it here) are done: running them again would add nothing.
    const auto in_store = store.sweep_member_runs(job->id);
    for (std::int64_t i = 0; i < job->spec.members; ++i) {
      if (in_store.count(i)) {
        ++done;
        continue;
      }
      const auto r = sweep::read_member_result(job->dir, job->spec, i);
      if (r && r->done()) {
        import_logged(*job, i, store);
        ++done;
      } else {
        todo.push_back(i);
      }
    }
    {
      std::lock_guard<std::mutex> l(sweep_m_);
      job->done = job->done_at_start = done;
      job->progress_due = true;
    }
    // batch_workers members at once (default 1: the real-time rig keeps a core), by the pool
    // hydroarm-sim sweep runs; each member imported as it ends.
    std::mutex import_m;
    sweep::LocalOptions opts;
    opts.jobs = std::max(1, cfg_.batch_workers);
    opts.indices = std::move(todo);
    opts.stop = &job->stop;
    opts.on_member = [&](const sweep::MemberResult& r) {
      if (r.done()) {
        std::lock_guard<std::mutex> il(import_m);
        import_logged(*job, r.index, store);
      } else if (r.status == "error") {
        spdlog::warn("sweep {}: member {} failed: {}", job->id, r.index, r.error);
        std::lock_guard<std::mutex> l(sweep_m_);
        if (job->failures.size() < kKeptFailures) job->failures.emplace_back(r.index, r.error);
        if (job->error.empty()) job->error = "member " + std::to_string(r.index) + " failed: " + r.error + " (every failed member: \"failures\")";
      }
      if (r.done() || r.status == "error") sweep_member_ended(*job, r.done(), r.status == "error");
      if (r.status == "busy") {
        std::lock_guard<std::mutex> l(sweep_m_);
        ++job->busy;
      }
    };
    if (!opts.indices.empty()) sweep::run_local(job->dir, job->spec, opts);
  } catch (const std::exception& e) {  // the store or the directory failed: the sweep ends failed
    std::lock_guard<std::mutex> l(sweep_m_);
    job->error = e.what();
    spdlog::error("sweep {}: {}", job->id, e.what());
  }
  sweep_finished(*job);
}

void Service::poll_sweep_slurm(const std::shared_ptr<SweepJob>& job) {
  try {
    db::RunStore store(cfg_.db_path);
    std::vector<bool> imported(static_cast<std::size_t>(job->spec.members), false);
    // Members the store had before (not submitted: start_sweep_files) count as done.
    const auto in_store = store.sweep_member_runs(job->id);
    for (const auto& [i, run] : in_store)
      if (i >= 0 && i < job->spec.members) imported[static_cast<std::size_t>(i)] = true;
    bool first = true;
    int idle_polls = 0;  // polls with nothing queued or running (sbatch's jobs may show late)
    for (;;) {
      // Imported members are not read again: 10 000 result.json files every poll otherwise.
      sweep::SweepStatus st = sweep::sweep_status(job->dir, job->spec, &imported);
      std::vector<bool> not_done(imported.size(), false);
      for (const auto& m : st.members) {
        if (m.index < 0 || m.index >= job->spec.members) continue;
        if (m.state == "not_run" && in_store.count(m.index)) {  // in the store, not in these files
          ++st.done;
          --st.not_run;
          continue;
        }
        not_done[static_cast<std::size_t>(m.index)] = true;
      }
      for (std::size_t i = 0; i < imported.size(); ++i)
        if (!imported[i] && !not_done[i]) {
          import_logged(*job, static_cast<std::int64_t>(i), store);
          imported[i] = true;
        }
      {
        std::lock_guard<std::mutex> l(sweep_m_);
        if (first) job->done_at_start = st.done;
        first = false;
        if (st.done != job->done || st.failed != job->failed) job->progress_due = true;
        job->done = st.done;
        job->failed = st.failed;
        job->eta_s = eta(*job);
        if (!st.job_ids.empty()) job->job_ids = st.job_ids;
        job->failures.clear();
        for (const auto& m : st.members)
          if (m.state == "failed" && job->failures.size() < kKeptFailures) job->failures.emplace_back(m.index, m.error);
        if (!job->failures.empty())
          job->error = "member " + std::to_string(job->failures.front().first) + " failed: " + job->failures.front().second +
                       " (every failed member: \"failures\")";
      }
      idle_polls = st.running + st.pending == 0 ? idle_polls + 1 : 0;
      if (st.done + st.failed >= st.total || idle_polls >= 2) break;
      std::unique_lock<std::mutex> l(sweep_m_);
      if (sweep_cv_.wait_for(l, kSlurmPollPeriod, [&] { return job->stop.load(); })) break;
    }
  } catch (const std::exception& e) {
    std::lock_guard<std::mutex> l(sweep_m_);
    job->error = e.what();
    spdlog::error("sweep {}: {}", job->id, e.what());
  }
  sweep_finished(*job);
}

HttpResponse Service::list_sweeps() {
  std::vector<db::SweepRecord> records;
  std::vector<std::int64_t> in_store;
  {
    std::lock_guard<std::mutex> l(store_m_);
    records = store_.list_sweeps();
    for (const auto& r : records) in_store.push_back(static_cast<std::int64_t>(store_.sweep_member_runs(r.id).size()));
  }
  json items = json::array();
  std::lock_guard<std::mutex> l(sweep_m_);
  for (std::size_t k = 0; k < records.size(); ++k) {
    const auto job = sweep_jobs_.find(records[k].id);
    items.push_back(sweep_json(records[k], in_store[k], job == sweep_jobs_.end() ? nullptr : job->second.get()));
  }
  return json_response(200, {{"sweeps", items}, {"active", sweep_active_ ? json(sweep_active_->id) : json(nullptr)},
                             {"max_members", kMaxSweepMembers}, {"max_sweep_seconds", cfg_.max_sweep_seconds}});
}

HttpResponse Service::get_sweep(const std::string& id, const Query& q) {
  int limit = kDefaultMemberPage, offset = 0;
  HttpResponse err;
  if (!query_int(q, "limit", 1, kMaxMemberPage, limit, err) || !query_int(q, "offset", 0, 1 << 30, offset, err)) return err;
  std::optional<db::SweepRecord> rec;
  std::map<std::int64_t, std::int64_t> runs;
  std::vector<db::RunRecord> page;
  {
    std::lock_guard<std::mutex> l(store_m_);
    rec = store_.get_sweep(id);
    if (!rec) return problem(404, "", "no sweep " + id);
    runs = store_.sweep_member_runs(id);
    auto it = runs.begin();
    std::advance(it, std::min<std::size_t>(static_cast<std::size_t>(offset), runs.size()));
    for (int n = 0; it != runs.end() && n < limit; ++it, ++n)
      if (auto r = store_.get_run(it->second)) page.push_back(std::move(*r));
  }
  json members = json::array(), figures = json::array();
  std::set<std::string> seen;
  for (const auto& r : page) {
    json fig = json::object();
    for (const auto& [name, v] : sweep::summary_figures(r.summary)) {
      fig[name] = v;
      if (seen.insert(name).second) figures.push_back(name);
    }
    members.push_back({{"index", r.sweep_index}, {"axes", r.sweep_axes}, {"status", r.status}, {"run_id", r.id},
                       {"figures", fig}});
  }
  json out;
  {
    std::lock_guard<std::mutex> l(sweep_m_);
    const auto job = sweep_jobs_.find(id);
    out = sweep_json(*rec, static_cast<std::int64_t>(runs.size()), job == sweep_jobs_.end() ? nullptr : job->second.get());
  }
  out["spec"] = rec->spec;
  out["directory"] = (fs::path(cfg_.sweep_dir) / id).string();
  out["limit"] = limit;
  out["offset"] = offset;
  out["members_in_store"] = runs.size();
  out["rows"] = members;
  out["figures"] = figures;
  return json_response(200, out);
}

HttpResponse Service::cancel_sweep(const std::string& id) {
  std::shared_ptr<SweepJob> job;
  {
    std::lock_guard<std::mutex> l(sweep_m_);
    if (!sweep_active_ || sweep_active_->id != id) {
      const bool known = sweep_jobs_.count(id) > 0;
      if (!known) {
        std::lock_guard<std::mutex> sl(store_m_);
        if (!store_.get_sweep(id)) return problem(404, "", "no sweep " + id);
      }
      return problem(409, "", "sweep " + id + " is not active" +
                                  (sweep_active_ ? " (the active one is " + sweep_active_->id + ")" : std::string(" (none is)")));
    }
    job = sweep_active_;
    job->stop = true;
  }
  sweep_cv_.notify_all();
  json cancelled = json::array();
  if (job->executor == "slurm") {
    std::vector<std::string> ids;
    try {
      ids = sweep::sweep_status(job->dir, job->spec).job_ids;  // DIR/slurm/jobs.json
    } catch (const std::exception& e) {
      spdlog::warn("sweep {}: job ids not read: {}", id, e.what());
    }
    {
      std::lock_guard<std::mutex> l(sweep_m_);
      for (const auto& j : job->job_ids)
        if (std::find(ids.begin(), ids.end(), j) == ids.end()) ids.push_back(j);
    }
    for (const auto& j : ids) {
      const int rc = run_command({"scancel", j});
      if (rc == 0) cancelled.push_back(j);
      else spdlog::warn("sweep {}: scancel {} exited {}", id, j, rc);
    }
  }
  return json_response(202, {{"id", id}, {"state", "cancelling"}, {"scancelled", cancelled}});
}

void Service::stop_sweeps() {
  {
    std::lock_guard<std::mutex> l(sweep_m_);
    if (sweep_active_) {
      sweep_active_->server_stopping = true;
      sweep_active_->stop = true;
    }
  }
  sweep_cv_.notify_all();
  if (sweep_thread_.joinable()) sweep_thread_.join();
}

void Service::wait_sweeps() {
  std::unique_lock<std::mutex> l(sweep_m_);
  sweep_cv_.wait(l, [this] { return !sweep_active_; });
}

std::vector<json> Service::drain_sweep_progress() {
  std::vector<json> out;
  const auto now = steady::now();
  std::lock_guard<std::mutex> l(sweep_m_);
  for (auto& [id, job] : sweep_jobs_) {
    if (!job->progress_due) continue;
    const bool final = job->state != "running";
    if (!final && now - job->last_sent < kProgressPeriod) continue;  // coalesced: the latest goes next
    job->progress_due = false;
    job->last_sent = now;
    out.push_back(progress_json(*job));
  }
  return out;
}

}  // namespace hydroarm::server
