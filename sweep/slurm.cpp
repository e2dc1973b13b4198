// Placeholder until the Slurm executor lands (being written on branch slurm): refuses clearly.
#include "sweep/slurm.hpp"

#include <stdexcept>

namespace hydroarm::sweep {
SlurmSubmission submit_slurm(const fs::path&, const SweepSpec&, const SlurmOptions&) {
  throw std::runtime_error("the Slurm executor is not in this build yet");
}
SweepStatus sweep_status(const fs::path& dir, const SweepSpec& s) {
  SweepStatus st;
  st.total = s.members;
  for (std::int64_t i = 0; i < s.members; ++i) {
    const auto r = read_member_result(dir, s, i);
    if (r && r->done()) { ++st.done; continue; }
    MemberState m;
    m.index = i;
    m.state = r ? "failed" : "not_run";
    if (r) { m.error = r->error; ++st.failed; } else ++st.not_run;
    st.members.push_back(m);
  }
  return st;
}
nlohmann::ordered_json to_json(const SweepStatus& st) {
  nlohmann::ordered_json j = {{"total", st.total}, {"done", st.done}, {"failed", st.failed}, {"running", st.running}, {"pending", st.pending}, {"not_run", st.not_run}};
  nlohmann::ordered_json m = nlohmann::ordered_json::array();
  for (const auto& x : st.members) m.push_back({{"index", x.index}, {"state", x.state}, {"error", x.error}, {"slurm_job_id", x.slurm_job_id}});
  j["members"] = m;
  return j;
}
}  // namespace hydroarm::sweep
