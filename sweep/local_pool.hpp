#pragma once
// Running a sweep's members on this machine: a pool of threads, each member a closed loop as
// fast as possible (run::Runner), its files written as sweep/layout.hpp says. Members already
// done are skipped (resume); failed ones are run again.

#include <atomic>
#include <cstdint>
#include <functional>
#include <vector>

#include "sweep/layout.hpp"

namespace hydroarm::sweep {

struct Progress {
  std::int64_t total = 0;      // members this call is responsible for (incl. skipped)
  std::int64_t done = 0;       // done members (skipped ones count as done)
  std::int64_t failed = 0;
  std::int64_t skipped = 0;    // done before this call
  std::int64_t busy = 0;       // running in another process (its lock held): left to it
  std::string first_error;     // the first failed member's "member I: error"
  double elapsed_s = 0.0;
  double eta_s = -1.0;         // -1: unknown yet
};

struct LocalOptions {
  int jobs = 0;                          // 0: the cores
  std::vector<std::int64_t> indices;     // empty: every member
  const std::atomic<bool>* stop = nullptr;  // set: no new member starts; running ones end "stopped" (no files)
  std::function<void(const Progress&)> on_progress;  // after each member (any thread; serialised)
  // After each member that ran (done, error or busy; not a stopped one), on the worker's thread
  // before its next member, concurrently with the other workers: what the server imports.
  std::function<void(const MemberResult&)> on_member;
};

// Runs one member into DIR (std::out_of_range if the index is out of range) under its MemberLock.
// Returns its result: status "busy" (nothing done) when another process holds the member,
// "stopped" (nothing written) when `stop` ended it.
MemberResult run_member(const fs::path& dir, const SweepSpec& s, std::int64_t i, const std::atomic<bool>* stop = nullptr);
// Runs the members (all, or opts.indices, each once) that are not done; returns the final progress.
// A member whose files cannot be written (disk full) counts as failed; the pool goes on.
Progress run_local(const fs::path& dir, const SweepSpec& s, const LocalOptions& opts);

}  // namespace hydroarm::sweep
