#pragma once
// A sweep directory into the run store (hydroarm-sim import, the server's sweeps): each done
// member becomes a run of kind "sweep" keyed by (sweep id, index), with its axis values, config,
// summary, status and kept samples. Idempotent: a member already in the store is not added again.

#include <cstdint>
#include <string>
#include <vector>

#include "db/run_store.hpp"
#include "sweep/layout.hpp"

namespace hydroarm::sweep {

struct ImportResult {
  std::int64_t imported = 0;   // runs added now
  std::int64_t already = 0;    // members that were in the store before
  std::int64_t not_done = 0;   // members without a done result (failed or not run)
  std::int64_t failed = 0;     // done members whose files could not be imported (damaged, missing)
  std::vector<std::string> errors;  // the first kKeptImportErrors of those, each naming its file
};
inline constexpr std::size_t kKeptImportErrors = 20;

// Records the sweep itself (db::SweepRecord) and imports its done members; a member whose files
// cannot be read is counted in `failed` (nothing of it stored) and the others go on.
ImportResult import_dir(const fs::path& dir, const SweepSpec& s, db::RunStore& store);
// The same for one member (false: already in the store or not done).
bool import_member(const fs::path& dir, const SweepSpec& s, std::int64_t i, db::RunStore& store);
// The same with the member's result.json already read (its index is result.index).
bool import_member(const fs::path& dir, const SweepSpec& s, const MemberResult& result, db::RunStore& store);

}  // namespace hydroarm::sweep
