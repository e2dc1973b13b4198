#pragma once
// A sweep on a Slurm cluster: an sbatch array script whose task k runs member offset + k with
// `hydroarm-sim sweep --spec DIR/sweep.json --out DIR --index I`, submitted with
// `sbatch --parsable --array=LIST[%K] DIR/slurm/sweep.sbatch OFFSET` (one array per block of the
// cluster's MaxArraySize members), and the members' states from their files plus `squeue` / `sacct`.
// hydroarm does no scheduling of its own: Slurm queues, places and limits (--max-parallel is the
// array's %K throttle).

#include <cstdint>
#include <map>
#include <string>
#include <string_view>
#include <vector>

#include "sweep/layout.hpp"

namespace hydroarm::sweep {

struct SlurmOptions {
  std::string partition;       // empty: the cluster's default
  std::string time_limit;      // empty: the partition's default; else Slurm's time format (e.g. 00:10:00)
  int max_parallel = 0;        // 0: no throttle; else %K
  std::string sim_executable;  // absolute path of hydroarm-sim as the nodes see it
  std::vector<std::int64_t> indices;  // empty: every member that is not done
};

struct SlurmSubmission {
  std::vector<std::string> job_ids;    // one per array (arrays are split at the cluster's MaxArraySize)
  std::vector<std::int64_t> indices;   // members submitted
};

// Refuses options no sbatch line may carry (std::invalid_argument, the message starting with the
// option: "--partition ...", "--time ...", "--max-parallel ...", or naming the executable): what
// submit_slurm checks first, for callers that check before they create anything.
void check_slurm_options(const SlurmOptions& opts);

// Writes DIR/slurm/sweep.sbatch and submits the members that are not done (or opts.indices);
// appends the job ids to DIR/slurm/jobs.json.
SlurmSubmission submit_slurm(const fs::path& dir, const SweepSpec& s, const SlurmOptions& opts);

struct MemberState {
  std::int64_t index = 0;
  std::string state;     // done | failed | running | pending | not_run
  std::string error;     // failed: the member's error, or Slurm's state and the log's last lines
  std::string slurm_job_id;
};
struct SweepStatus {
  std::int64_t total = 0, done = 0, failed = 0, running = 0, pending = 0, not_run = 0;
  std::vector<MemberState> members;  // every member that is not done
  std::vector<std::string> job_ids;  // from DIR/slurm/jobs.json
  std::string slurm_note;            // e.g. sacct unavailable
};
// From the members' files, and squeue/sacct for the job ids in DIR/slurm/jobs.json when there are any.
// `known_done` (size s.members, or null): members the caller knows are done (the server's poller:
// imported ones) are counted done without reading their files again.
SweepStatus sweep_status(const fs::path& dir, const SweepSpec& s, const std::vector<bool>* known_done = nullptr);
nlohmann::ordered_json to_json(const SweepStatus& st);

// Slurm's --array list syntax: "0-9,12,15-20" from sorted, distinct indices, and back (a %K
// throttle suffix is ignored; a malformed list: std::runtime_error). DIR/slurm/jobs.json keeps
// each array's members this way.
std::string compress_ranges(const std::vector<std::int64_t>& sorted);
std::vector<std::int64_t> expand_ranges(std::string_view list);

}  // namespace hydroarm::sweep
