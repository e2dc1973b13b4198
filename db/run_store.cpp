#include "db/run_store.hpp"

#include <chrono>
#include <ctime>
#include <optional>

namespace hydroarm::db {

namespace {

constexpr std::size_t kSpareBuffers = 64;  // recycled append buffers kept by the writer
constexpr std::size_t kQueueItems = 1024;  // reserved queue slots: producers do not allocate
constexpr auto kFinishRetry = std::chrono::seconds(1);  // retry period of a refused finish

// Migrations: index i upgrades user_version i to i + 1.
const char* const kMigrations[] = {
    R"sql(
CREATE TABLE runs (
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  kind TEXT NOT NULL,
  status TEXT NOT NULL,
  name TEXT NOT NULL,
  controller TEXT NOT NULL,
  estimator TEXT NOT NULL,
  started_at TEXT NOT NULL,
  finished_at TEXT,
  config TEXT NOT NULL,
  summary TEXT,
  columns TEXT NOT NULL,
  sample_every INTEGER NOT NULL,
  error TEXT
);
CREATE INDEX runs_status ON runs(status);
CREATE TABLE samples (
  run_id INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
  seq INTEGER NOT NULL,
  t_s REAL NOT NULL,
  data BLOB NOT NULL,
  PRIMARY KEY (run_id, seq)
) WITHOUT ROWID;
CREATE TABLE events (
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  run_id INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
  t_s REAL NOT NULL,
  kind TEXT NOT NULL,
  data TEXT NOT NULL
);
CREATE INDEX events_run ON events(run_id);
)sql",
    // Counting a run's samples read all its rows (blobs included: the table has no rowid):
    // listing runs took seconds on a big store. append_samples keeps the count from here on.
    R"sql(
ALTER TABLE runs ADD COLUMN sample_count INTEGER NOT NULL DEFAULT 0;
UPDATE runs SET sample_count = (SELECT COUNT(*) FROM samples WHERE samples.run_id = runs.id);
)sql",
    // Documents of settings the users keep in the store (health monitoring's baselines and
    // thresholds), one JSON text per name.
    R"sql(
CREATE TABLE settings (
  name TEXT PRIMARY KEY,
  value TEXT NOT NULL
);
)sql",
    // Sweeps (issue 14): a member run carries its sweep's id, its index and axis values; one run
    // per (sweep, index), which makes importing a sweep directory idempotent.
    R"sql(
ALTER TABLE runs ADD COLUMN sweep_id TEXT;
ALTER TABLE runs ADD COLUMN sweep_index INTEGER;
ALTER TABLE runs ADD COLUMN sweep_axes TEXT;
CREATE UNIQUE INDEX runs_sweep_member ON runs(sweep_id, sweep_index) WHERE sweep_id IS NOT NULL;
CREATE TABLE sweeps (
  id TEXT PRIMARY KEY,
  name TEXT NOT NULL,
  spec TEXT NOT NULL,
  members INTEGER NOT NULL,
  axes TEXT NOT NULL,
  created_at TEXT NOT NULL
);
)sql",
};
static_assert(sizeof(kMigrations) / sizeof(kMigrations[0]) == kSchemaVersion);

// Each step re-reads the version inside BEGIN IMMEDIATE, so concurrent openers (the writer
// thread and the readers) migrate once, in order.
void migrate(Database& db) {
  for (;;) {
    Transaction t(db);
    const int v = db.user_version();
    if (v > kSchemaVersion)
      throw DbError("database schema version " + std::to_string(v) + " is newer than this build's " +
                        std::to_string(kSchemaVersion),
                    0);
    if (v == kSchemaVersion) {
      t.commit();
      return;
    }
    db.exec(kMigrations[v]);
    db.set_user_version(v + 1);
    t.commit();
  }
}

RunRecord read_run(Statement& s) {
  RunRecord r;
  r.id = s.column_int(0);
  r.kind = s.column_text(1);
  r.status = s.column_text(2);
  r.name = s.column_text(3);
  r.controller = s.column_text(4);
  r.estimator = s.column_text(5);
  r.started_at = s.column_text(6);
  r.finished_at = s.column_text_or_null(7).value_or("");
  r.config = nlohmann::json::parse(s.column_text(8));
  const auto summary = s.column_text_or_null(9);
  r.summary = summary ? nlohmann::json::parse(*summary) : nlohmann::json(nullptr);
  r.columns = nlohmann::json::parse(s.column_text(10)).get<std::vector<std::string>>();
  r.sample_every = static_cast<int>(s.column_int(11));
  r.error = s.column_text_or_null(12).value_or("");
  r.sample_count = s.column_int(13);
  if (const auto sid = s.column_text_or_null(14)) {
    r.sweep_id = *sid;
    r.sweep_index = s.column_int(15);
    r.sweep_axes = nlohmann::json::parse(s.column_text_or_null(16).value_or("null"));
  }
  return r;
}

constexpr const char* kRunColumns =
    "id, kind, status, name, controller, estimator, started_at, finished_at, config, summary, columns, "
    "sample_every, error, sample_count, sweep_id, sweep_index, sweep_axes";

}  // namespace

std::string utc_now_iso8601() {
  const auto now = std::chrono::system_clock::now();
  const std::time_t t = std::chrono::system_clock::to_time_t(now);
  const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(now.time_since_epoch()).count() % 1000;
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[40];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%S", &tm);
  char out[48];
  std::snprintf(out, sizeof out, "%s.%03dZ", buf, static_cast<int>(ms));
  return out;
}

RunStore::RunStore(const std::string& path) : db_(path) { migrate(db_); }

nlohmann::json RunStore::setting(const std::string& name) {
  Statement st = db_.prepare("SELECT value FROM settings WHERE name = ?");
  st.bind(1, name);
  if (!st.step()) return nullptr;
  return nlohmann::json::parse(st.column_text(0));
}

void RunStore::set_setting(const std::string& name, const nlohmann::json& value) {
  Statement st = db_.prepare("INSERT INTO settings (name, value) VALUES (?, ?) ON CONFLICT(name) DO UPDATE SET value = excluded.value");
  st.bind(1, name).bind(2, value.dump());
  st.step();
}

std::int64_t RunStore::create_run(const std::string& kind, const nlohmann::json& config,
                                  const std::vector<std::string>& columns, int sample_every,
                                  const std::string& estimator) {
  auto s = db_.prepare(
      "INSERT INTO runs (kind, status, name, controller, estimator, started_at, config, columns, sample_every) "
      "VALUES (?, 'running', ?, ?, ?, ?, ?, ?, ?)");
  s.bind(1, kind)
      .bind(2, config.value("name", std::string("experiment")))
      .bind(3, config.value("controller", std::string()))
      .bind(4, estimator.empty() ? config.value("estimator", std::string("ls")) : estimator)
      .bind(5, utc_now_iso8601())
      .bind(6, config.dump())
      .bind(7, nlohmann::json(columns).dump())
      .bind(8, sample_every);
  s.step();
  return db_.last_insert_id();
}

void RunStore::add_sweep(const SweepRecord& r) {
  auto s = db_.prepare("INSERT INTO sweeps (id, name, spec, members, axes, created_at) VALUES (?, ?, ?, ?, ?, ?) ON CONFLICT(id) DO NOTHING");
  s.bind(1, r.id).bind(2, r.name).bind(3, r.spec.dump()).bind(4, r.members).bind(5, nlohmann::json(r.axes).dump())
      .bind(6, r.created_at.empty() ? utc_now_iso8601() : r.created_at);
  s.step();
}

namespace {
SweepRecord read_sweep(Statement& s) {
  SweepRecord r;
  r.id = s.column_text(0);
  r.name = s.column_text(1);
  r.spec = nlohmann::json::parse(s.column_text(2));
  r.members = s.column_int(3);
  r.axes = nlohmann::json::parse(s.column_text(4)).get<std::vector<std::string>>();
  r.created_at = s.column_text(5);
  return r;
}
}  // namespace

std::optional<SweepRecord> RunStore::get_sweep(const std::string& id) {
  auto s = db_.prepare("SELECT id, name, spec, members, axes, created_at FROM sweeps WHERE id = ?");
  s.bind(1, id);
  if (!s.step()) return std::nullopt;
  return read_sweep(s);
}

std::vector<SweepRecord> RunStore::list_sweeps() {
  auto s = db_.prepare("SELECT id, name, spec, members, axes, created_at FROM sweeps ORDER BY created_at DESC, id");
  std::vector<SweepRecord> out;
  while (s.step()) out.push_back(read_sweep(s));
  return out;
}

std::map<std::int64_t, std::int64_t> RunStore::sweep_member_runs(const std::string& sweep_id) {
  auto s = db_.prepare("SELECT sweep_index, id FROM runs WHERE sweep_id = ?");
  s.bind(1, sweep_id);
  std::map<std::int64_t, std::int64_t> out;
  while (s.step()) out[s.column_int(0)] = s.column_int(1);
  return out;
}

std::optional<std::int64_t> RunStore::import_run(const ImportedRun& r) {
  // ON CONFLICT on the (sweep_id, sweep_index) index: a member imported before is left as it is.
  auto s = db_.prepare(
      "INSERT INTO runs (kind, status, name, controller, estimator, started_at, finished_at, config, summary, columns, "
      "sample_every, error, sweep_id, sweep_index, sweep_axes) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) "
      "ON CONFLICT DO NOTHING");
  s.bind(1, r.kind)
      .bind(2, r.status)
      .bind(3, r.config.value("name", std::string("experiment")))
      .bind(4, r.config.value("controller", std::string()))
      .bind(5, r.estimator.empty() ? r.config.value("estimator", std::string("ls")) : r.estimator)
      .bind(6, r.started_at.empty() ? utc_now_iso8601() : r.started_at)
      .bind(7, r.finished_at.empty() ? utc_now_iso8601() : r.finished_at)
      .bind(8, r.config.dump())
      .bind(9, r.summary.dump())
      .bind(10, nlohmann::json(r.columns).dump())
      .bind(11, r.sample_every)
      .bind(12, r.error);
  if (r.sweep_id.empty()) s.bind_null(13).bind_null(14).bind_null(15);
  else s.bind(13, r.sweep_id).bind(14, r.sweep_index).bind(15, r.sweep_axes.dump());
  s.step();
  if (db_.changes() == 0) return std::nullopt;
  return db_.last_insert_id();
}

std::size_t RunStore::append_samples(std::int64_t run_id, std::int64_t first_seq, const std::vector<double>& rows,
                                     std::int64_t seq_step) {
  return append_rows(run_id, rows, [first_seq, seq_step](std::size_t k) { return first_seq + seq_step * static_cast<std::int64_t>(k); });
}

std::size_t RunStore::append_samples(std::int64_t run_id, const std::vector<std::int64_t>& seqs, const std::vector<double>& rows) {
  if (!seqs.empty() && rows.size() % seqs.size() != 0)
    throw DbError("run " + std::to_string(run_id) + ": " + std::to_string(rows.size()) + " values are not " + std::to_string(seqs.size()) + " whole rows", 0);
  if (seqs.empty() && !rows.empty()) throw DbError("run " + std::to_string(run_id) + ": rows without sequence numbers", 0);
  return append_rows(run_id, rows, [&seqs](std::size_t k) { return seqs[k]; });
}

namespace {
// Steps a write statement kept for reuse, then resets it (also when the step throws: a statement
// left active would hold its transaction's state).
void step_and_reset(Statement& s) {
  try {
    s.step();
  } catch (...) {
    s.reset();
    throw;
  }
  s.reset();
}
}  // namespace

Statement& RunStore::cached(std::optional<Statement>& s, const char* sql) {
  if (!s) s.emplace(db_, sql);
  return *s;
}

template <class SeqOf>
std::size_t RunStore::append_rows(std::int64_t run_id, const std::vector<double>& rows, SeqOf seq_of) {
  // The rows and runs.sample_count change together: in the caller's transaction (the writer's
  // batch), else in one of their own.
  std::optional<Transaction> own;
  if (!db_.in_transaction()) own.emplace(db_);
  Statement& cols = cached(columns_of_, "SELECT json_array_length(columns) FROM runs WHERE id = ?");
  cols.bind(1, run_id);
  bool exists = false;
  try {
    exists = cols.step();
  } catch (...) {
    cols.reset();
    throw;
  }
  const auto n = exists ? static_cast<std::size_t>(cols.column_int(0)) : 0;
  cols.reset();
  if (!exists) throw DbError("run " + std::to_string(run_id) + " does not exist", 0);
  if (n == 0 || rows.size() % n != 0)  // a partial last row would be read beyond the buffer
    throw DbError("run " + std::to_string(run_id) + ": " + std::to_string(rows.size()) +
                      " values are not whole rows of " + std::to_string(n) + " columns",
                  0);
  const std::size_t n_rows = rows.size() / n;
  // Prepared once; the row is bound in place (not copied): it lives until the reset below.
  Statement& s = cached(insert_sample_, "INSERT INTO samples (run_id, seq, t_s, data) VALUES (?, ?, ?, ?)");
  for (std::size_t k = 0; k < n_rows; ++k) {
    const std::span<const double> row(rows.data() + k * n, n);
    s.bind(1, run_id).bind(2, seq_of(k)).bind(3, row[0]).bind_blob_static(4, row);
    step_and_reset(s);
  }
  Statement& count = cached(add_count_, "UPDATE runs SET sample_count = sample_count + ? WHERE id = ?");
  count.bind(1, static_cast<std::int64_t>(n_rows)).bind(2, run_id);
  step_and_reset(count);
  if (own) own->commit();
  return n_rows;
}

std::map<std::string, std::int64_t> RunStore::count_by_status() {
  std::map<std::string, std::int64_t> out;
  auto s = db_.prepare("SELECT status, COUNT(*) FROM runs GROUP BY status");
  while (s.step()) out[s.column_text(0)] = s.column_int(1);
  return out;
}

void RunStore::add_event(std::int64_t run_id, double t_s, const std::string& kind, const nlohmann::json& data) {
  auto s = db_.prepare("INSERT INTO events (run_id, t_s, kind, data) VALUES (?, ?, ?, ?)");
  s.bind(1, run_id).bind(2, t_s).bind(3, kind).bind(4, data.dump());
  s.step();
}

void RunStore::finish_run(std::int64_t run_id, const std::string& status, const nlohmann::json& summary,
                          const std::string& error) {
  auto s = db_.prepare("UPDATE runs SET status = ?, finished_at = ?, summary = ?, error = ? WHERE id = ?");
  s.bind(1, status).bind(2, utc_now_iso8601()).bind(3, summary.dump());
  if (error.empty()) {
    s.bind_null(4);
  } else {
    s.bind(4, error);
  }
  s.bind(5, run_id);
  s.step();
}

std::optional<RunRecord> RunStore::get_run(std::int64_t id) {
  auto s = db_.prepare(std::string("SELECT ") + kRunColumns + " FROM runs WHERE id = ?");
  s.bind(1, id);
  if (!s.step()) return std::nullopt;
  return read_run(s);
}

std::vector<RunRecord> RunStore::list_runs(const RunFilter& f, std::int64_t* total) {
  std::string where = " WHERE 1 = 1";
  std::vector<std::string> args;
  if (!f.status.empty()) {
    where += " AND status = ?";
    args.push_back(f.status);
  }
  // A controller or estimator matches the one a run started with and any it switched to live
  // (the summary's controller_history / estimator_history, ClosedLoop).
  for (const auto& [col, val] : {std::pair{"controller", &f.controller}, {"estimator", &f.estimator}})
    if (!val->empty()) {
      where += std::string(" AND (") + col + " = ? OR EXISTS (SELECT 1 FROM json_each(runs.summary, '$." + col +
               "_history') WHERE json_extract(value, '$." + col + "') = ?))";
      args.push_back(*val);
      args.push_back(*val);
    }
  if (!f.sweep.empty()) {
    where += " AND sweep_id = ?";
    args.push_back(f.sweep);
  }
  if (f.exclude_sweeps) where += " AND sweep_id IS NULL";
  const std::string order = (f.order == "started_at" ? "started_at" : "id") + std::string(f.descending ? " DESC" : " ASC");
  if (total) {
    auto c = db_.prepare("SELECT COUNT(*) FROM runs" + where);
    for (std::size_t i = 0; i < args.size(); ++i) c.bind(static_cast<int>(i + 1), args[i]);
    c.step();
    *total = c.column_int(0);
  }
  auto s = db_.prepare(std::string("SELECT ") + kRunColumns + " FROM runs" + where + " ORDER BY " + order +
                       " LIMIT ? OFFSET ?");
  int i = 1;
  for (const auto& a : args) s.bind(i++, a);
  s.bind(i, f.limit);
  s.bind(i + 1, f.offset);
  std::vector<RunRecord> out;
  while (s.step()) out.push_back(read_run(s));
  return out;
}

std::vector<EventRecord> RunStore::events(std::int64_t run_id) {
  auto s = db_.prepare("SELECT t_s, kind, data FROM events WHERE run_id = ? ORDER BY id");
  s.bind(1, run_id);
  std::vector<EventRecord> out;
  while (s.step()) out.push_back({s.column_double(0), s.column_text(1), nlohmann::json::parse(s.column_text(2))});
  return out;
}

void RunStore::for_each_sample(std::int64_t run_id, int every,
                               const std::function<void(std::int64_t, std::span<const double>)>& row) {
  auto s = db_.prepare("SELECT seq, data FROM samples WHERE run_id = ? AND seq % ? = 0 ORDER BY seq");
  s.bind(1, run_id).bind(2, every < 1 ? 1 : every);
  while (s.step()) row(s.column_int(0), s.column_blob_doubles(1));
}

bool RunStore::delete_run(std::int64_t id) {
  auto s = db_.prepare("DELETE FROM runs WHERE id = ?");
  s.bind(1, id);
  s.step();
  return db_.changes() > 0;
}

int RunStore::mark_interrupted() {
  db_.exec("UPDATE runs SET status = 'interrupted', finished_at = COALESCE(finished_at, '" + utc_now_iso8601() +
           "'), error = COALESCE(NULLIF(error, ''), 'the server process ended while the run was running "
           "(found at the next start)') WHERE status = 'running'");
  return db_.changes();
}

std::string RunStore::integrity_check() {
  auto s = db_.prepare("PRAGMA integrity_check");
  s.step();
  return s.column_text(0);
}

StoreWriter::StoreWriter(const std::string& path, std::size_t capacity_values, CommitObserver observer)
    : path_(path), capacity_(capacity_values), observer_(std::move(observer)) {
  q_.reserve(kQueueItems);
  // The thread boundary: an exception that leaves loop() (the store cannot be opened, memory)
  // must not end the process; every run then ends "error" (died).
  thread_ = std::thread([this] {
    try {
      loop();
    } catch (const std::exception& ex) {
      died(ex.what());
    } catch (...) {
      died("unknown exception");
    }
  });
}

void StoreWriter::died(const std::string& what) {
  std::unique_lock<std::mutex> l(m_);
  dead_ = "the store writer stopped: " + what;
  any_error_ = true;
  // From now on nothing is written: appends are refused (try_append), queued work is dropped,
  // and each finish is tried once on a fresh connection as "error" (the run's row must not stay
  // "running"; if that fails too, the next start marks it interrupted).
  for (;;) {
    std::vector<Item> batch;
    batch.swap(q_);
    queued_ = 0;
    busy_ = !batch.empty();
    l.unlock();
    for (auto& item : batch)
      if (auto* f = std::get_if<Finish>(&item)) try {
          RunStore(path_).finish_run(f->run_id, "error", f->summary, dead_);
        } catch (const std::exception&) {
        }
    l.lock();
    busy_ = false;
    idle_cv_.notify_all();
    if (stop_ && q_.empty()) return;
    cv_.wait(l, [this] { return stop_ || !q_.empty(); });
  }
}

StoreWriter::~StoreWriter() {
  {
    std::lock_guard<std::mutex> l(m_);
    stop_ = true;
  }
  cv_.notify_all();
  thread_.join();
}

bool StoreWriter::try_append(std::int64_t run_id, std::int64_t first_seq, std::vector<double>& rows, std::int64_t seq_step,
                             bool realtime) {
  std::unique_lock<std::mutex> l(m_, std::try_to_lock);
  const std::size_t limit = realtime ? capacity_ + capacity_ / 4 : capacity_;
  if (!l.owns_lock() || queued_ + rows.size() > limit || !dead_.empty()) return false;
  queued_ += rows.size();
  const std::size_t capacity = rows.capacity();
  q_.emplace_back(Append{run_id, first_seq, seq_step, std::move(rows)});
  rows = std::vector<double>();  // a moved-from vector is valid but unspecified
  // Only a spare at least as large: the producer must not reallocate (free) it later.
  for (auto it = spare_.rbegin(); it != spare_.rend(); ++it)
    if (it->capacity() >= capacity) {
      rows.swap(*it);
      spare_.erase(std::next(it).base());
      break;
    }
  l.unlock();
  cv_.notify_one();
  return true;
}

bool StoreWriter::try_event(std::int64_t run_id, double t_s, std::string kind, nlohmann::json data) {
  std::unique_lock<std::mutex> l(m_, std::try_to_lock);
  if (!l.owns_lock()) return false;
  q_.emplace_back(Event{run_id, t_s, std::move(kind), std::move(data)});
  l.unlock();
  cv_.notify_one();
  return true;
}

void StoreWriter::finish(std::int64_t run_id, std::string status, nlohmann::json summary, std::string error) {
  {
    std::lock_guard<std::mutex> l(m_);
    q_.emplace_back(Finish{run_id, std::move(status), std::move(summary), std::move(error)});
  }
  cv_.notify_one();
}

void StoreWriter::flush() {
  std::unique_lock<std::mutex> l(m_);
  idle_cv_.wait(l, [this] { return q_.empty() && !busy_; });
}

std::optional<std::string> StoreWriter::error_of(std::int64_t run_id) {
  std::lock_guard<std::mutex> l(m_);
  if (!dead_.empty()) return dead_;
  auto it = errors_.find(run_id);
  if (it == errors_.end()) return std::nullopt;
  return it->second;
}

std::size_t StoreWriter::queued_values() const {
  std::lock_guard<std::mutex> l(m_);
  return queued_;
}

void StoreWriter::loop() {
  // Open with retries: another connection may be creating the file (its WAL switch does not wait).
  std::unique_ptr<RunStore> opened;
  for (int attempt = 0; !opened; ++attempt) {
    try {
      opened = std::make_unique<RunStore>(path_);
    } catch (const DbError&) {
      if (attempt >= 100) throw;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }
  RunStore& store = *opened;
  std::vector<Item> batch;
  batch.reserve(kQueueItems);
  std::vector<Finish> unfinished;  // finishes the store refused (full, locked): retried
  auto retry_unfinished = [&] {
    std::erase_if(unfinished, [&](const Finish& f) {
      try {
        store.finish_run(f.run_id, f.status, f.summary, f.error);
        return true;
      } catch (const std::exception&) {
        return false;
      }
    });
  };
  for (;;) {
    batch.clear();
    bool stopping = false;
    {
      std::unique_lock<std::mutex> l(m_);
      auto ready = [this] { return stop_ || !q_.empty(); };
      if (unfinished.empty()) cv_.wait(l, ready);
      else cv_.wait_for(l, kFinishRetry, ready);
      if (q_.empty() && stop_ && unfinished.empty()) return;
      batch.swap(q_);
      busy_ = true;
      stopping = stop_;
    }
    if (!unfinished.empty()) retry_unfinished();
    if (stopping && batch.empty() && !unfinished.empty()) {  // shutting down: restart marks them interrupted
      std::lock_guard<std::mutex> l(m_);
      busy_ = false;
      idle_cv_.notify_all();
      return;
    }
    // One transaction per drained batch, one savepoint per item in it: a run's failure (its row
    // deleted meanwhile, a constraint) undoes that item and ends that run only. A failed run's
    // later items are dropped (its samples would have a hole) and its finish becomes "error".
    std::map<std::int64_t, std::string> failed;  // runs failing in this batch
    std::vector<Finish> refused;                 // this batch's finishes that did not land
    auto error_for = [&](std::int64_t run_id) -> const std::string* {
      if (auto it = failed.find(run_id); it != failed.end()) return &it->second;
      // Only this thread writes errors_: reading it here needs no lock.
      if (auto it = errors_.find(run_id); it != errors_.end()) return &it->second;
      return nullptr;
    };
    auto fail = [&](std::int64_t run_id, const char* what) {  // a run's first failure is its cause
      if (!error_for(run_id)) failed.emplace(run_id, what);
    };
    CommitReport report;
    const auto t0 = std::chrono::steady_clock::now();
    try {
      Database& db = store.database();
      Transaction t(db);
      for (auto& item : batch) {
        const std::int64_t run_id = std::visit([](auto& it) { return it.run_id; }, item);
        auto* f = std::get_if<Finish>(&item);
        if (const std::string* err = error_for(run_id)) {
          if (!f) continue;
          f->status = "error";  // samples were lost: never "completed"
          f->error = "store: " + *err;
        }
        db.exec("SAVEPOINT item");
        try {
          std::size_t rows = 0;
          if (auto* a = std::get_if<Append>(&item)) {
            rows = store.append_samples(a->run_id, a->first_seq, a->rows, a->seq_step);
          } else if (auto* e = std::get_if<Event>(&item)) {
            store.add_event(e->run_id, e->t_s, e->kind, e->data);
          } else {
            store.finish_run(f->run_id, f->status, f->summary, f->error);
          }
          db.exec("RELEASE item");
          report.samples += rows;
        } catch (const std::exception& ex) {
          if (!db.in_transaction()) throw;  // SQLite rolled the whole batch back (full, I/O error)
          db.exec("ROLLBACK TO item");
          db.exec("RELEASE item");
          fail(run_id, ex.what());
          if (f) refused.push_back(Finish{run_id, "error", f->summary, "store: " + *error_for(run_id)});
        }
      }
      t.commit();
      report.committed = true;
    } catch (const std::exception& ex) {
      report.samples = 0;
      // The transaction is gone (refused at BEGIN or COMMIT: locked, full; or rolled back by
      // SQLite): nothing of the batch is written, every run in it failed.
      refused.clear();
      for (auto& item : batch) std::visit([&](auto& it) { fail(it.run_id, ex.what()); }, item);
      for (auto& item : batch)
        if (auto* f = std::get_if<Finish>(&item))
          refused.push_back(Finish{f->run_id, "error", f->summary, "store: " + *error_for(f->run_id)});
    }
    report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    report.failed_runs = failed.size();
    if (observer_ && !batch.empty()) observer_(report);
    if (!refused.empty()) {  // finishing must land once the disk allows it: retried alone, now and on later wakes
      for (auto& f : refused) unfinished.push_back(std::move(f));
      retry_unfinished();
    }
    std::lock_guard<std::mutex> l(m_);
    std::size_t appended = 0;
    for (auto& item : batch)
      if (auto* a = std::get_if<Append>(&item)) {
        appended += a->rows.size();
        if (spare_.size() < kSpareBuffers) {
          a->rows.clear();
          spare_.push_back(std::move(a->rows));
        }
      }
    queued_ -= appended;
    for (auto& [id, msg] : failed) errors_[id] = msg;
    if (!failed.empty()) any_error_ = true;
    busy_ = false;
    idle_cv_.notify_all();
  }
}

SampleReader::SampleReader(const std::string& path, std::int64_t run_id, int every)
    : db_(path), s_(db_.prepare("SELECT seq, data FROM samples WHERE run_id = ? AND seq % ? = 0 ORDER BY seq")) {
  s_.bind(1, run_id).bind(2, every < 1 ? 1 : every);
}

bool SampleReader::next(std::int64_t& seq, std::span<const double>& values) {
  if (!s_.step()) return false;
  seq = s_.column_int(0);
  values = s_.column_blob_doubles(1);
  return true;
}

}  // namespace hydroarm::db
