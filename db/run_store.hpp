#pragma once
// The SQLite run store: one row per experiment run (config and summary as JSON), its samples at
// the control rate (or a stated decimation), and its events. Schema migrations by
// PRAGMA user_version. Samples are stored one row each: (run_id, seq, t_s, data), data being the
// sample's values as a BLOB of native doubles in the order of the run's `columns`.
//
// A RunStore is one connection: use one per thread. StoreWriter (below) owns a connection on
// its own thread and batches the writes of running experiments.

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <span>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <variant>
#include <vector>

#include <nlohmann/json.hpp>

#include "db/sqlite.hpp"

namespace hydroarm::db {

inline constexpr int kSchemaVersion = 4;  // 2: runs.sample_count; 3: settings; 4: sweeps, runs.sweep_*

struct RunRecord {
  std::int64_t id = 0;
  std::string kind;    // realtime | batch
  std::string status;  // running | completed | diverged | stopped | interrupted | error
  std::string name, controller, estimator;
  std::string started_at, finished_at;  // ISO 8601 UTC
  nlohmann::json config, summary;       // summary: null until finished
  std::vector<std::string> columns;
  int sample_every = 1;
  std::string error;
  std::int64_t sample_count = 0;
  // A member of a sweep (kind "sweep"): its sweep's id, its index and axis values ({field: value}).
  std::string sweep_id;        // empty: not a sweep member
  std::int64_t sweep_index = -1;
  nlohmann::json sweep_axes;   // null unless a sweep member
};

// A sweep the store has members of (sweep/spec.hpp): its spec with the base inline.
struct SweepRecord {
  std::string id, name;
  nlohmann::json spec;
  std::int64_t members = 0;
  std::vector<std::string> axes;  // the axis fields, in order
  std::string created_at;
};

// A finished run written whole (a sweep member imported from its files): every field given.
struct ImportedRun {
  std::string kind = "sweep", status, started_at, finished_at, estimator, error;
  nlohmann::json config, summary;
  std::vector<std::string> columns;
  int sample_every = 1;
  std::string sweep_id;
  std::int64_t sweep_index = -1;
  nlohmann::json sweep_axes;
};

struct RunFilter {
  std::string status, controller, estimator;  // empty: any
  std::string sweep;                          // a sweep id: only its members (empty: any)
  bool exclude_sweeps = false;                // leave every sweep's members out (trends, health)
  std::string order = "id";                   // id | started_at
  bool descending = true;
  int limit = 50, offset = 0;
};

struct EventRecord {
  double t_s;
  std::string kind;
  nlohmann::json data;
};

std::string utc_now_iso8601();

class RunStore {
 public:
  explicit RunStore(const std::string& path);  // opens and migrates

  // `estimator`: the estimator the run really uses (control::effective_estimator: "none" for the
  // baseline); empty: the config's.
  std::int64_t create_run(const std::string& kind, const nlohmann::json& config, const std::vector<std::string>& columns,
                          int sample_every, const std::string& estimator = "");
  // Appends rows (n_rows x columns, row-major) with sequence numbers first_seq, first_seq +
  // seq_step, ... (a run stored every N-th tick: step N), and adds n_rows to the run's
  // sample_count, atomically (in the caller's transaction if one is open).
  // Returns the number of sample rows written.
  std::size_t append_samples(std::int64_t run_id, std::int64_t first_seq, const std::vector<double>& rows,
                             std::int64_t seq_step = 1);
  // The same with each row's sequence number (decimated rows: 0, 10, 20, ..., the last tick).
  std::size_t append_samples(std::int64_t run_id, const std::vector<std::int64_t>& seqs, const std::vector<double>& rows);
  void add_event(std::int64_t run_id, double t_s, const std::string& kind, const nlohmann::json& data);
  void finish_run(std::int64_t run_id, const std::string& status, const nlohmann::json& summary,
                  const std::string& error = "");

  std::optional<RunRecord> get_run(std::int64_t id);
  std::vector<RunRecord> list_runs(const RunFilter& f, std::int64_t* total = nullptr);
  // The number of runs per status (only statuses some run has).
  std::map<std::string, std::int64_t> count_by_status();
  std::vector<EventRecord> events(std::int64_t run_id);
  // Calls row(seq, values) for every stored sample with seq % every == 0, in order.
  void for_each_sample(std::int64_t run_id, int every, const std::function<void(std::int64_t, std::span<const double>)>& row);
  bool delete_run(std::int64_t id);
  // At start-up: runs left `running` by a crash become `interrupted`. Returns how many.
  int mark_interrupted();
  std::string integrity_check();
  // A settings document by name (null when never set) and its replacement.
  nlohmann::json setting(const std::string& name);
  void set_setting(const std::string& name, const nlohmann::json& value);
  // Sweeps: the sweep's record is added once (the first call wins; a later one with the same id
  // changes nothing), and a member run is keyed by (sweep id, index): import_run returns nullopt,
  // writing nothing, when that member is in the store already.
  void add_sweep(const SweepRecord& s);
  std::optional<SweepRecord> get_sweep(const std::string& id);
  std::vector<SweepRecord> list_sweeps();
  // The run ids of a sweep's members by index (only those in the store).
  std::map<std::int64_t, std::int64_t> sweep_member_runs(const std::string& sweep_id);
  std::optional<std::int64_t> import_run(const ImportedRun& r);
  Database& database() { return db_; }

 private:
  template <class SeqOf>
  std::size_t append_rows(std::int64_t run_id, const std::vector<double>& rows, SeqOf seq_of);
  Statement& cached(std::optional<Statement>& s, const char* sql);
  Database db_;
  // The append path's statements, prepared once per connection (after db_: finalized first).
  std::optional<Statement> columns_of_, insert_sample_, add_count_;
};

// Batches the writes of running experiments on its own thread. Producers never block: try_*
// returns false when the bounded queue is full (the caller then ends its run with an error:
// stored samples are never dropped silently). Write failures are kept per run and reported by
// error_of(): a run's own failure (its row deleted, a constraint) fails that run only; a failure
// of the batch's transaction (disk full, locked) every run in the batch. A failed run's later
// samples and events are dropped and its finish is stored as "error".
// What the writer did with one drained batch (its transaction), reported on the writer's thread
// after it (monitoring: the server's /metrics; db knows no metrics library).
struct CommitReport {
  double seconds = 0.0;         // BEGIN to COMMIT (or to the failure)
  bool committed = false;       // false: the transaction was refused or rolled back, nothing written
  std::size_t samples = 0;      // sample rows the batch wrote
  std::size_t failed_runs = 0;  // runs this batch failed (a refused transaction fails every run in it)
};
using CommitObserver = std::function<void(const CommitReport&)>;

class StoreWriter {
 public:
  // `observer`, when given, is called after each batch's transaction (on the writer's thread; it
  // must be quick and must outlive the writer).
  StoreWriter(const std::string& path, std::size_t capacity_values, CommitObserver observer = {});
  ~StoreWriter();  // drains the queue, then stops
  StoreWriter(const StoreWriter&) = delete;
  StoreWriter& operator=(const StoreWriter&) = delete;

  // On success `rows` is handed over and replaced by an empty buffer recycled from an earlier
  // append (its capacity kept): a producer at the control rate then never allocates, and never
  // frees memory another thread allocated (glibc arena locks stalled the real-time loop).
  // The rows' sequence numbers are first_seq, first_seq + seq_step, ... (every N-th tick stored: N).
  // Refused (false) when the lock is busy or the queue is full. `realtime`: the queue keeps a
  // reserve of a quarter of its capacity beyond the others' limit for the real-time run, so batch
  // runs and sweeps filling the queue never make the rig's backlog grow (and allocate on its
  // thread); the queue holds at most 1.25 x capacity_values.
  bool try_append(std::int64_t run_id, std::int64_t first_seq, std::vector<double>& rows, std::int64_t seq_step = 1,
                  bool realtime = false);
  bool try_event(std::int64_t run_id, double t_s, std::string kind, nlohmann::json data);
  // Finishing always enqueues (a run ends once): it may exceed the capacity by one item.
  void finish(std::int64_t run_id, std::string status, nlohmann::json summary, std::string error = "");
  // Blocks until everything queued so far is written (tests, shutdown).
  void flush();
  std::optional<std::string> error_of(std::int64_t run_id);
  bool any_error() const { return any_error_.load(std::memory_order_relaxed); }  // lock-free fast path
  std::size_t queued_values() const;

 private:
  struct Append {
    std::int64_t run_id, first_seq, seq_step;
    std::vector<double> rows;
  };
  struct Event {
    std::int64_t run_id;
    double t_s;
    std::string kind;
    nlohmann::json data;
  };
  struct Finish {
    std::int64_t run_id;
    std::string status;
    nlohmann::json summary;
    std::string error;
  };
  using Item = std::variant<Append, Event, Finish>;
  void loop();
  void died(const std::string& what);  // the writer thread after loop() threw: drains, ends runs "error"
  std::string dead_;                   // set once by died(), under m_

  std::string path_;
  std::size_t capacity_;
  CommitObserver observer_;
  mutable std::mutex m_;
  std::condition_variable cv_, idle_cv_;
  std::vector<Item> q_;  // swapped with the writer's batch; both keep their capacity
  std::size_t queued_ = 0;
  bool busy_ = false, stop_ = false;
  std::atomic<bool> any_error_{false};
  std::map<std::int64_t, std::string> errors_;
  std::vector<std::vector<double>> spare_;  // written appends' buffers, for reuse by producers
  std::thread thread_;
};

// One run's samples in order, a row at a time, on a connection of its own (a WAL reader: the
// writer goes on meanwhile), so a download of any size holds one row in memory. The rows are
// those of the read transaction it opens at its first row.
class SampleReader {
 public:
  SampleReader(const std::string& path, std::int64_t run_id, int every);
  // The next row with seq % every == 0; `values` stays valid until the next call.
  bool next(std::int64_t& seq, std::span<const double>& values);

 private:
  Database db_;
  Statement s_;
};

}  // namespace hydroarm::db
