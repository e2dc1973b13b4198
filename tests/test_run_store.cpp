// The SQLite run store: schema and its migration, round trips, filters, decimation, the batching
// writer and its bounded hand-off, write failures (isolated per run, or failing the whole batch
// when SQLite drops the transaction), and a kill -9 in the middle of writing.

#include <gtest/gtest.h>

#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <mutex>
#include <thread>

#include "db/run_store.hpp"
#include "run/runner.hpp"
#include "server/run_sinks.hpp"

namespace hydroarm {
namespace {

namespace fs = std::filesystem;

std::string fresh_db(const std::string& name) {
  const fs::path p = fs::path(::testing::TempDir()) / ("hydroarm_" + name + ".db");
  for (const char* ext : {"", "-wal", "-shm"}) fs::remove(p.string() + ext);
  return p.string();
}

const std::vector<std::string> kCols{"t_s", "q1_rad", "e1_mm"};
nlohmann::json config(const std::string& name, const std::string& controller = "diarc") {
  return {{"name", name}, {"controller", controller}, {"estimator", "ls"}};
}

std::vector<double> rows(std::int64_t first, int n) {
  std::vector<double> v;
  for (int k = 0; k < n; ++k) {
    const double t = 1e-3 * static_cast<double>(first + k);
    v.insert(v.end(), {t, 0.1 * t, -0.01 * t});
  }
  return v;
}

// A producer that may wait: try_append is refused only while the writer holds the queue's lock.
void append(db::StoreWriter& w, std::int64_t run_id, std::int64_t first, int n) {
  auto r = rows(first, n);
  while (!w.try_append(run_id, first, r)) std::this_thread::yield();
}

std::int64_t count_rows(db::RunStore& store, const std::string& sql, std::int64_t run_id) {
  auto s = store.database().prepare(sql);
  s.bind(1, run_id);
  s.step();
  return s.column_int(0);
}

TEST(RunStore, SchemaIsVersionedAndRunsRoundTrip) {
  const auto path = fresh_db("roundtrip");
  db::RunStore store(path);
  EXPECT_EQ(store.database().user_version(), db::kSchemaVersion);
  const auto id = store.create_run("batch", config("a"), kCols, 1);
  store.append_samples(id, 0, rows(0, 100));
  store.add_event(id, 0.05, "payload", {{"payload_kg", 10.0}});
  store.finish_run(id, "completed", {{"payload_estimate_kg", 22.4}});
  const auto r = store.get_run(id);
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, "completed");
  EXPECT_EQ(r->kind, "batch");
  EXPECT_EQ(r->name, "a");
  EXPECT_EQ(r->columns, kCols);
  EXPECT_EQ(r->sample_count, 100);
  EXPECT_DOUBLE_EQ(r->summary["payload_estimate_kg"].get<double>(), 22.4);
  EXPECT_FALSE(r->finished_at.empty());
  const auto ev = store.events(id);
  ASSERT_EQ(ev.size(), 1u);
  EXPECT_EQ(ev[0].kind, "payload");
  // Decimated read-back: every 10th sample, values exactly as written.
  std::vector<std::int64_t> seqs;
  store.for_each_sample(id, 10, [&](std::int64_t seq, std::span<const double> v) {
    seqs.push_back(seq);
    ASSERT_EQ(v.size(), 3u);
    EXPECT_EQ(v[1], 0.1 * (1e-3 * static_cast<double>(seq)));  // exactly as written
  });
  EXPECT_EQ(seqs.size(), 10u);
  EXPECT_EQ(seqs.back(), 90);
  // Reopening keeps the data and does not migrate again.
  db::RunStore again(path);
  EXPECT_EQ(again.get_run(id)->sample_count, 100);
  EXPECT_TRUE(again.delete_run(id));
  EXPECT_FALSE(again.get_run(id));
  EXPECT_FALSE(again.delete_run(id));
}

TEST(RunStore, SampleCountIsKeptWithTheSamples) {
  // runs.sample_count changes in the samples' transaction: a refused append changes neither.
  db::RunStore store(fresh_db("count"));
  const auto id = store.create_run("batch", config("c"), kCols, 1);
  const auto other = store.create_run("batch", config("o"), kCols, 1);
  store.append_samples(id, 0, rows(0, 100));
  store.append_samples(id, 120, rows(120, 20));
  store.append_samples(other, 0, rows(0, 7));
  // Seq 100..119 are new, 120..129 are there: refused as a whole, not after its first 20 rows.
  EXPECT_THROW(store.append_samples(id, 100, rows(100, 30)), db::DbError);
  const std::string stored = "SELECT COUNT(*) FROM samples WHERE run_id = ?";
  EXPECT_EQ(count_rows(store, stored, id), 120);
  EXPECT_EQ(count_rows(store, "SELECT sample_count FROM runs WHERE id = ?", id), 120);
  EXPECT_EQ(store.get_run(id)->sample_count, 120);
  EXPECT_EQ(store.get_run(other)->sample_count, 7);
  db::RunFilter f;
  f.descending = false;
  const auto listed = store.list_runs(f);
  ASSERT_EQ(listed.size(), 2u);
  EXPECT_EQ(listed[0].sample_count, 120);
  EXPECT_EQ(listed[1].sample_count, 7);
}

TEST(RunStore, MigratesAVersion1StoreAndBackfillsSampleCounts) {
  // A store written by schema version 1 (its SQL as it was), with samples.
  const auto path = fresh_db("v1");
  {
    db::Database v1(path);
    v1.exec(R"sql(
CREATE TABLE runs (
  id INTEGER PRIMARY KEY AUTOINCREMENT, kind TEXT NOT NULL, status TEXT NOT NULL, name TEXT NOT NULL,
  controller TEXT NOT NULL, estimator TEXT NOT NULL, started_at TEXT NOT NULL, finished_at TEXT,
  config TEXT NOT NULL, summary TEXT, columns TEXT NOT NULL, sample_every INTEGER NOT NULL, error TEXT
);
CREATE INDEX runs_status ON runs(status);
CREATE TABLE samples (
  run_id INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE, seq INTEGER NOT NULL,
  t_s REAL NOT NULL, data BLOB NOT NULL, PRIMARY KEY (run_id, seq)
) WITHOUT ROWID;
CREATE TABLE events (
  id INTEGER PRIMARY KEY AUTOINCREMENT, run_id INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
  t_s REAL NOT NULL, kind TEXT NOT NULL, data TEXT NOT NULL
);
CREATE INDEX events_run ON events(run_id);
INSERT INTO runs (kind, status, name, controller, estimator, started_at, config, columns, sample_every)
  VALUES ('batch', 'completed', 'a', 'diarc', 'ls', '2024-01-01T00:00:00.000Z', '{}', '["t_s","q1_rad","e1_mm"]', 1),
         ('batch', 'completed', 'b', 'darc', 'ls', '2024-01-01T00:00:01.000Z', '{}', '["t_s","q1_rad","e1_mm"]', 1),
         ('batch', 'completed', 'empty', 'darc', 'ls', '2024-01-01T00:00:02.000Z', '{}', '["t_s","q1_rad","e1_mm"]', 1);
)sql");
    auto ins = v1.prepare("INSERT INTO samples (run_id, seq, t_s, data) VALUES (?, ?, ?, ?)");
    for (const auto& [run_id, n] : {std::pair<std::int64_t, int>{1, 250}, {2, 40}})
      for (int k = 0; k < n; ++k) {
        const auto row = rows(k, 1);
        ins.bind(1, run_id).bind(2, k).bind(3, row[0]).bind_blob(4, row);
        ins.step();
        ins.reset();
      }
    v1.set_user_version(1);
  }
  db::RunStore store(path);
  EXPECT_EQ(store.database().user_version(), 4);  // migrated through every version
  EXPECT_EQ(db::kSchemaVersion, 4);
  // Version 4: the older runs are no sweep's members; the sweeps table is there, empty.
  EXPECT_TRUE(store.get_run(1)->sweep_id.empty());
  EXPECT_EQ(store.get_run(1)->sweep_index, -1);
  EXPECT_TRUE(store.get_run(1)->sweep_axes.is_null());
  EXPECT_TRUE(store.list_sweeps().empty());
  const std::string column = "SELECT sample_count FROM runs WHERE id = ?";
  EXPECT_EQ(count_rows(store, column, 1), 250);  // backfilled from the samples
  EXPECT_EQ(count_rows(store, column, 2), 40);
  EXPECT_EQ(count_rows(store, column, 3), 0);
  EXPECT_EQ(store.get_run(1)->sample_count, 250);
  // And kept from there on.
  store.append_samples(2, 40, rows(40, 10));
  EXPECT_EQ(store.get_run(2)->sample_count, 50);
  EXPECT_EQ(store.integrity_check(), "ok");
  db::RunStore again(path);  // migrated once
  EXPECT_EQ(again.get_run(2)->sample_count, 50);
}

TEST(RunStore, FilterOrderPaginate) {
  db::RunStore store(fresh_db("filter"));
  for (int i = 0; i < 7; ++i) {
    std::string name = "r";  // (not "r" + to_string: GCC 12 -Wrestrict false positive, PR105329)
    name += std::to_string(i);
    const auto id = store.create_run("batch", config(name, i % 2 ? "darc" : "diarc"), kCols, 1);
    store.finish_run(id, i == 3 ? "diverged" : "completed", nlohmann::json::object());
  }
  std::int64_t total = 0;
  db::RunFilter f;
  f.controller = "darc";
  auto darc = store.list_runs(f, &total);
  EXPECT_EQ(total, 3);
  EXPECT_EQ(darc.size(), 3u);
  EXPECT_GT(darc[0].id, darc[1].id);  // newest first
  f = {};
  f.status = "diverged";
  EXPECT_EQ(store.list_runs(f, &total).size(), 1u);
  f = {};
  f.limit = 3;
  f.offset = 3;
  f.descending = false;
  const auto page = store.list_runs(f, &total);
  EXPECT_EQ(total, 7);
  ASSERT_EQ(page.size(), 3u);
  EXPECT_EQ(page[0].name, "r3");
}

TEST(RunStore, RunningRunsBecomeInterruptedAtStart) {
  const auto path = fresh_db("interrupted");
  std::int64_t id;
  {
    db::RunStore store(path);
    id = store.create_run("realtime", config("rt"), kCols, 1);
  }
  db::RunStore store(path);
  EXPECT_EQ(store.mark_interrupted(), 1);
  EXPECT_EQ(store.get_run(id)->status, "interrupted");
  EXPECT_EQ(store.mark_interrupted(), 0);
}

TEST(StoreWriter, AnExceptionOnItsThreadEndsItsRunsAsErrorNotTheProcess) {
  // A store that cannot be opened (a directory where the file should be): the writer's thread
  // gives up after its retries and throws; before, that was std::terminate.
  const auto path = fresh_db("writer_dies");
  std::filesystem::create_directories(path);
  db::StoreWriter w(path, 1000);
  for (int i = 0; i < 1000 && !w.error_of(1); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  const auto err = w.error_of(1);
  ASSERT_TRUE(err.has_value());
  EXPECT_NE(err->find("the store writer stopped"), std::string::npos) << *err;
  EXPECT_TRUE(w.any_error());
  EXPECT_TRUE(w.error_of(42).has_value());  // every run: nothing is written any more
  auto r = rows(0, 5);
  EXPECT_FALSE(w.try_append(1, 0, r));
  w.finish(1, "completed", nlohmann::json::object());
  w.flush();  // returns: nothing waits forever on a dead writer
}

// The writer's report of each transaction (the server's /metrics): the samples it committed, its
// duration, and the runs it failed (here: appends to a run that does not exist).
TEST(StoreWriter, ReportsEachTransactionsSamplesDurationAndFailedRuns) {
  const auto path = fresh_db("report");
  std::int64_t id;
  {
    db::RunStore store(path);
    id = store.create_run("batch", config("r"), kCols, 1);
  }
  std::mutex m;
  std::size_t samples = 0, failed = 0, transactions = 0;
  double seconds = 0.0;
  {
    db::StoreWriter w(path, 100000, [&](const db::CommitReport& r) {
      std::lock_guard<std::mutex> l(m);
      EXPECT_TRUE(r.committed);
      samples += r.samples;
      failed += r.failed_runs;
      seconds += r.seconds;
      ++transactions;
    });
    for (int b = 0; b < 10; ++b) append(w, id, 50 * b, 50);
    w.flush();
    append(w, id + 1, 0, 50);  // no such run: its item fails, the transaction commits
    w.flush();
  }
  EXPECT_EQ(samples, 500u);
  EXPECT_EQ(failed, 1u);
  EXPECT_GE(transactions, 2u);
  EXPECT_GT(seconds, 0.0);
}

TEST(StoreWriter, BatchesOnItsThreadAndRefusesBeyondCapacity) {
  const auto path = fresh_db("writer");
  std::int64_t id;
  {
    db::RunStore store(path);
    id = store.create_run("batch", config("w"), kCols, 1);
  }
  {
    db::StoreWriter w(path, 3 * 5000);
    std::int64_t seq = 0;
    for (int b = 0; b < 20; ++b) {
      auto r = rows(seq, 50);
      while (!w.try_append(id, seq, r)) {
        w.flush();  // the test may wait; a real-time loop would end its run instead
        r = rows(seq, 50);
      }
      seq += 50;
    }
    EXPECT_TRUE(w.try_event(id, 0.5, "estimator", {{"estimator", "gradient"}}));
    // Beyond the capacity: refused, not queued.
    auto big = rows(seq, 6000);
    EXPECT_FALSE(w.try_append(id, seq, big));
    EXPECT_EQ(big.size(), 6000u * kCols.size());  // a refused buffer stays with the producer
    w.finish(id, "completed", {{"ok", true}});
    w.flush();
    EXPECT_FALSE(w.error_of(id));
    EXPECT_EQ(w.queued_values(), 0u);
  }
  db::RunStore store(path);
  const auto r = store.get_run(id);
  EXPECT_EQ(r->sample_count, 1000);
  EXPECT_EQ(r->status, "completed");
  EXPECT_EQ(store.events(id).size(), 1u);
}

// Batch runs and sweeps filling the queue must not refuse the real-time run's hand-offs (its
// backlog would grow, allocating on the loop's thread): a quarter of the capacity beyond their
// limit is the real-time run's; beyond that it is refused too (the queue stays bounded).
TEST(StoreWriter, KeepsAReserveForTheRealTimeRun) {
  const auto path = fresh_db("writer_reserve");
  std::int64_t id;
  {
    db::RunStore store(path);
    id = store.create_run("batch", config("w"), kCols, 1);
  }
  const std::size_t n = kCols.size();
  std::mutex m;
  std::condition_variable cv;
  bool entered = false, release = false;
  {
    // The observer holds the writer's thread after its first transaction: the queue only fills.
    db::StoreWriter w(path, 100 * n, [&](const db::CommitReport&) {
      std::unique_lock<std::mutex> l(m);
      entered = true;
      cv.notify_all();
      cv.wait(l, [&] { return release; });
    });
    auto first = rows(0, 1);
    ASSERT_TRUE(w.try_append(id, 0, first));
    {
      std::unique_lock<std::mutex> l(m);
      cv.wait(l, [&] { return entered; });
    }
    // The first row stays counted until its transaction is over (the observer holds it there).
    auto batch = rows(1, 99);
    EXPECT_TRUE(w.try_append(id, 1, batch));            // 1 + 99 rows: the capacity
    auto more = rows(100, 1);
    EXPECT_FALSE(w.try_append(id, 100, more));          // a batch producer: full
    auto rt = rows(100, 25);
    EXPECT_TRUE(w.try_append(id, 100, rt, 1, true));    // the real-time run: its reserve of 25 rows
    auto rt_more = rows(125, 1);
    EXPECT_FALSE(w.try_append(id, 125, rt_more, 1, true));  // past 1.25 x capacity: refused too
    EXPECT_EQ(w.queued_values(), 125 * n);
    {
      std::lock_guard<std::mutex> l(m);
      release = true;
    }
    cv.notify_all();
    w.finish(id, "completed", {{"ok", true}});
    w.flush();
    EXPECT_FALSE(w.error_of(id));
  }
  EXPECT_EQ(db::RunStore(path).get_run(id)->sample_count, 125);
}

TEST(StoreWriter, HandsWrittenBuffersBackToTheProducer) {
  // The real-time loop must not allocate per hand-off: after a write, the next successful append
  // returns a recycled buffer at least as large as the one handed over.
  const auto path = fresh_db("recycle");
  std::int64_t id;
  {
    db::RunStore store(path);
    id = store.create_run("batch", config("r"), kCols, 1);
  }
  db::StoreWriter w(path, 1 << 20);
  auto r = rows(0, 50);
  const std::size_t capacity = r.capacity();
  ASSERT_TRUE(w.try_append(id, 0, r));
  EXPECT_TRUE(r.empty());
  w.flush();
  r = rows(50, 50);
  ASSERT_TRUE(w.try_append(id, 50, r));
  EXPECT_TRUE(r.empty());
  EXPECT_GE(r.capacity(), capacity);
  w.flush();
  EXPECT_FALSE(w.error_of(id));
}

TEST(StoreWriter, WriteFailureIsReportedPerRun) {
  const auto path = fresh_db("failure");
  db::StoreWriter w(path, 1 << 20);
  w.flush();
  auto r = rows(0, 10);
  EXPECT_TRUE(w.try_append(4242, 0, r));  // no such run
  w.flush();
  const auto err = w.error_of(4242);
  ASSERT_TRUE(err);
  EXPECT_NE(err->find("4242"), std::string::npos) << *err;
}

TEST(StoreWriter, ADeletedRunFailsAloneNotTheRunsBesideIt) {
  // Run B is deleted (DELETE /api/runs/B) while the writer still has appends of B and of a
  // real-time run A. B's later items must fail B only, not A's batch-mates.
  const auto path = fresh_db("deleted");
  db::RunStore store(path);
  const auto a = store.create_run("realtime", config("a"), kCols, 1);
  const auto b = store.create_run("batch", config("b"), kCols, 1);
  db::StoreWriter w(path, 1 << 20);
  append(w, a, 0, 50);
  append(w, b, 0, 50);
  w.flush();
  // The delete holds the write lock while both runs enqueue: the writer then drains at most two
  // batches (what it took before blocking, and the rest), so B's appends share one with A's.
  store.database().exec("BEGIN IMMEDIATE");
  ASSERT_TRUE(store.delete_run(b));
  append(w, a, 50, 50);
  append(w, b, 50, 50);
  ASSERT_TRUE(w.try_event(a, 0.07, "payload", {{"payload_kg", 10.0}}));
  append(w, a, 100, 50);
  append(w, b, 100, 50);
  w.finish(a, "completed", {{"ok", true}});
  w.finish(b, "completed", {{"ok", true}});
  store.database().exec("COMMIT");
  w.flush();
  EXPECT_FALSE(w.error_of(a)) << *w.error_of(a);
  const auto ra = store.get_run(a);
  ASSERT_TRUE(ra);
  EXPECT_EQ(ra->status, "completed");
  EXPECT_TRUE(ra->error.empty()) << ra->error;
  EXPECT_EQ(ra->sample_count, 150);
  EXPECT_EQ(count_rows(store, "SELECT COUNT(*) FROM samples WHERE run_id = ?", a), 150);
  EXPECT_EQ(store.events(a).size(), 1u);
  EXPECT_FALSE(store.get_run(b));  // gone, and nothing of it written after the delete
  EXPECT_EQ(count_rows(store, "SELECT COUNT(*) FROM samples WHERE run_id = ?", b), 0);
  const auto eb = w.error_of(b);
  ASSERT_TRUE(eb);
  EXPECT_NE(eb->find("does not exist"), std::string::npos) << *eb;
}

TEST(StoreWriter, OneRunsFailureInABatchLeavesTheOthersWritten) {
  // Another connection holds the write lock while the writer opens (its migration check waits
  // for it) and both runs enqueue: everything is then deterministically one batch.
  const auto path = fresh_db("isolated");
  db::RunStore store(path);
  const auto a = store.create_run("realtime", config("a"), kCols, 1);
  const auto b = store.create_run("batch", config("b"), kCols, 1);
  store.database().exec("BEGIN IMMEDIATE");
  db::StoreWriter w(path, 1 << 20);
  append(w, a, 0, 100);
  append(w, b, 0, 10);
  ASSERT_TRUE(w.try_event(a, 0.05, "payload", {{"payload_kg", 10.0}}));
  append(w, b, 5, 10);  // seq 5..14: 5..9 are there, a constraint violation of B
  append(w, a, 100, 100);
  append(w, b, 15, 10);  // after B's failure: dropped (B's samples would have a hole)
  ASSERT_TRUE(w.try_event(b, 0.02, "payload", {{"payload_kg", 5.0}}));  // dropped too
  w.finish(a, "completed", {{"ok", true}});
  w.finish(b, "completed", {{"ok", true}});
  constexpr auto kHeld = std::chrono::milliseconds(200);  // the writer is blocked on the lock, not merely late
  std::this_thread::sleep_for(kHeld);
  store.database().exec("ROLLBACK");
  w.flush();
  EXPECT_FALSE(w.error_of(a)) << *w.error_of(a);
  const auto ra = store.get_run(a);
  EXPECT_EQ(ra->status, "completed");
  EXPECT_EQ(ra->sample_count, 200);
  EXPECT_EQ(store.events(a).size(), 1u);
  const auto eb = w.error_of(b);
  ASSERT_TRUE(eb);
  EXPECT_NE(eb->find("UNIQUE"), std::string::npos) << *eb;
  const auto rb = store.get_run(b);
  EXPECT_EQ(rb->status, "error");  // its finish said "completed": samples were refused
  EXPECT_NE(rb->error.find("UNIQUE"), std::string::npos) << rb->error;
  EXPECT_EQ(rb->sample_count, 10);  // its first append only
  EXPECT_EQ(count_rows(store, "SELECT COUNT(*) FROM samples WHERE run_id = ?", b), 10);
  EXPECT_TRUE(store.events(b).empty());
}

TEST(StoreWriter, AStorageFailureFailsEveryRunOfTheBatch) {
  // When SQLite drops the whole transaction (here an I/O error: a file size limit, as a full
  // disk would be), nothing of the batch is written and every run in it failed, also a run
  // whose items were written before the failing one.
  const auto path = fresh_db("ioerr");
  std::int64_t a, b;
  {
    db::RunStore store(path);
    a = store.create_run("realtime", config("a"), kCols, 1);
    b = store.create_run("batch", config("b"), kCols, 1);
  }
  constexpr off_t kFileLimitMargin = 256 * 1024;  // room for A's append, not for B's
  constexpr int kBigRows = 400000;                // ~10 MB with its b-tree: spills the page cache
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {  // the file size limit is the process's: only the child gets it
    signal(SIGXFSZ, SIG_IGN);  // a write beyond the limit then fails (EFBIG) instead of killing
    db::RunStore locker(path);
    locker.database().exec("BEGIN IMMEDIATE");  // one batch, as above
    db::StoreWriter w(path, 1 << 24);
    append(w, a, 0, 10);
    append(w, b, 0, kBigRows);
    w.finish(a, "completed", {{"ok", true}});
    w.finish(b, "completed", {{"ok", true}});
    auto size = [](const std::string& p) -> std::uintmax_t {
      std::error_code ec;
      const auto n = fs::file_size(p, ec);
      return ec ? 0 : n;
    };
    const auto biggest = std::max(size(path), size(path + "-wal"));
    const rlimit limit{static_cast<rlim_t>(biggest) + kFileLimitMargin, RLIM_INFINITY};
    if (setrlimit(RLIMIT_FSIZE, &limit) != 0) _exit(2);
    locker.database().exec("ROLLBACK");
    w.flush();
    const auto ea = w.error_of(a), eb = w.error_of(b);
    _exit(ea && eb && ea->find("I/O") != std::string::npos && *ea == *eb ? 0 : 1);  // no destructors
  }
  int status = 0;
  waitpid(child, &status, 0);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0) << "both runs fail with the I/O error";
  db::RunStore store(path);
  EXPECT_EQ(store.integrity_check(), "ok");
  EXPECT_EQ(count_rows(store, "SELECT COUNT(*) FROM samples WHERE run_id = ?", a), 0);
  EXPECT_EQ(count_rows(store, "SELECT COUNT(*) FROM samples WHERE run_id = ?", b), 0);
}

TEST(StoreWriter, SurvivesKillMinusNineWithEveryCommittedSample) {
  const auto path = fresh_db("kill9");
  std::int64_t id;
  {
    db::RunStore store(path);
    id = store.create_run("realtime", config("k"), kCols, 1);
  }
  int fds[2];
  ASSERT_EQ(pipe(fds), 0);
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {  // writer: reports every committed total, then keeps writing until killed
    close(fds[0]);
    db::StoreWriter w(path, 1 << 22);
    std::int64_t seq = 0;
    for (;;) {
      auto r = rows(seq, 100);
      while (!w.try_append(id, seq, r)) {
      }  // refused (busy or full): retry, as the rig does
      seq += 100;
      if (seq % 1000 == 0) {
        w.flush();
        const std::int64_t committed = seq;
        if (write(fds[1], &committed, sizeof committed) != sizeof committed) _exit(1);
      }
    }
  }
  close(fds[1]);
  std::int64_t committed = 0, v = 0;
  while (committed < 20000 && read(fds[0], &v, sizeof v) == sizeof v) committed = v;
  kill(child, SIGKILL);
  int status = 0;
  waitpid(child, &status, 0);
  close(fds[0]);
  ASSERT_TRUE(WIFSIGNALED(status));
  db::RunStore store(path);
  EXPECT_EQ(store.integrity_check(), "ok");
  const auto r = store.get_run(id);
  EXPECT_GE(r->sample_count, committed);  // nothing committed is lost
  EXPECT_EQ(r->sample_count % 100, 0);     // transactions are whole
  EXPECT_EQ(store.mark_interrupted(), 1);
}


// A run stored every N-th tick (--store-every N) keeps each row's own tick as its seq: 0, N, 2N,
// ... across the sink's hand-offs, not 0, 1, 2, ... from the first row of each batch (which
// gave rows wrong ticks, duplicate-free only by luck, and broke ?every=).
TEST(StoreWriter, ARunStoredEveryNthTickKeepsEachRowsTick) {
  const std::string path = fresh_db("store_every");
  for (const auto mode : {server::StoreSink::Mode::RealTime, server::StoreSink::Mode::Batch}) {
    std::int64_t id = 0;
    {
      db::RunStore store(path);
      id = store.create_run("realtime", config("every"), kCols, 10);
    }
    {
      db::StoreWriter writer(path, 2'000'000);
      run::Pacing pacing;
      pacing.target_rtf = 1.0;
      server::StoreSink sink(writer, id, 10, pacing, mode);
      sink.begin(kCols);
      constexpr std::int64_t kTicks = 1235;  // 124 stored rows: several real-time hand-offs of 50
      for (std::int64_t seq = 0; seq < kTicks; ++seq) {
        const auto r = rows(seq, 1);
        ASSERT_TRUE(sink.sample(seq, r)) << sink.error();
      }
      sink.drain();
      sink.end("completed", "", nlohmann::ordered_json::object());
      writer.flush();
      EXPECT_FALSE(writer.error_of(id));
    }
    db::RunStore store(path);
    std::vector<std::int64_t> seqs;
    store.for_each_sample(id, 1, [&](std::int64_t seq, std::span<const double> v) {
      EXPECT_DOUBLE_EQ(v[0], 1e-3 * static_cast<double>(seq));  // the row stored at its tick
      seqs.push_back(seq);
    });
    ASSERT_EQ(seqs.size(), 124u);
    for (std::size_t k = 0; k < seqs.size(); ++k) EXPECT_EQ(seqs[k], static_cast<std::int64_t>(10 * k));
    EXPECT_EQ(store.get_run(id)->sample_count, 124);
    std::size_t every_20 = 0;
    store.for_each_sample(id, 20, [&](std::int64_t seq, std::span<const double>) {
      EXPECT_EQ(seq % 20, 0);
      ++every_20;
    });
    EXPECT_EQ(every_20, 62u);
  }
}

}  // namespace
}  // namespace hydroarm
