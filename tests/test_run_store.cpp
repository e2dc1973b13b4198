// The SQLite run store: schema, round trips, filters, decimation, the batching writer and its
// bounded hand-off, write failures, and a kill -9 in the middle of writing.

#include <gtest/gtest.h>

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>

#include "db/run_store.hpp"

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

}  // namespace
}  // namespace hydroarm
