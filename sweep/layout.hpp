#pragma once
// A sweep directory: everything a sweep writes, so a sweep is resumable, inspectable and
// importable from its files alone (on a laptop or a cluster's shared file system).
//
//   DIR/sweep.json                    the spec, base inline (to_json(SweepSpec)); its id is sweep_id
//   DIR/members/NNNNNN/experiment.json  member i's experiment file (hydroarm-sim run --config takes it)
//   DIR/members/NNNNNN/summary.json     its summary (completed or diverged runs)
//   DIR/members/NNNNNN/samples.csv.gz   its kept samples, gzip'd CSV (keep decimated or full)
//   DIR/members/NNNNNN/result.json      written last: status, error, times, host, Slurm ids
//   DIR/sweep.csv                     the sweep table: one row per member, axis values, summary figures
//   DIR/slurm/                        sweep.sbatch, jobs.json (submitted job ids), logs/%A_%a.out
//
// A member is done when its result.json says completed or diverged; a member whose result.json
// says error failed (a rerun tries it again); without result.json it is not done. Every file is
// written as NAME.partial and renamed, so a killed member leaves nothing that looks done.

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "sweep/spec.hpp"

namespace hydroarm::sweep {

namespace fs = std::filesystem;

fs::path member_dir(const fs::path& dir, const SweepSpec& s, std::int64_t i);

// Creates DIR and DIR/sweep.json for the spec, or checks that DIR already holds this sweep
// (a different sweep.json: std::runtime_error naming both ids).
void prepare_dir(const fs::path& dir, const SweepSpec& s);
// The spec of a sweep directory (DIR/sweep.json).
SweepSpec load_dir_spec(const fs::path& dir, bool validate_members = false);

struct MemberResult {
  std::int64_t index = 0;
  std::string status;          // completed | diverged | error
  std::string error;
  std::string started_at, finished_at;  // ISO 8601 UTC
  double wall_s = 0.0;
  std::string host;
  std::string slurm_job_id;    // SLURM_ARRAY_JOB_ID_SLURM_ARRAY_TASK_ID when run by an array task
  int sample_every = 0;        // 0: no samples kept
  bool done() const { return status == "completed" || status == "diverged"; }
};
nlohmann::ordered_json to_json(const MemberResult& r);
// Member i's result.json, if any (a file that does not parse is reported as an error result).
std::optional<MemberResult> read_member_result(const fs::path& dir, const SweepSpec& s, std::int64_t i);

// Member i's lock (DIR/members/NNNNNN/.lock, flock): held while a process runs the member, so
// two processes on one directory (a second local sweep, a local run beside array tasks) never run
// one member at once. Moves only; released when destroyed.
class MemberLock {
 public:
  // Takes the lock if it is free; locked() says whether it did.
  MemberLock(const fs::path& dir, const SweepSpec& s, std::int64_t i);
  ~MemberLock();
  MemberLock(MemberLock&& o) noexcept : fd_(o.fd_) { o.fd_ = -1; }
  MemberLock& operator=(MemberLock&&) = delete;
  MemberLock(const MemberLock&) = delete;
  bool locked() const { return fd_ >= 0; }

 private:
  int fd_ = -1;
};
// True when some process holds member i's lock (it is running there now).
bool member_running(const fs::path& dir, const SweepSpec& s, std::int64_t i);

// The sweep table DIR/sweep.csv from the members' files: index, the axis fields, status, error,
// wall_s, then every numeric summary figure (arrays as NAME[k]) of the done members, in the
// order of the first done member's summary. Returns the number of rows.
std::int64_t write_table(const fs::path& dir, const SweepSpec& s);
// The numeric figures of a summary as (NAME, value), arrays as NAME[k], nested objects as A.B.
std::vector<std::pair<std::string, double>> summary_figures(const nlohmann::json& summary);

}  // namespace hydroarm::sweep
