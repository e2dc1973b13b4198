// The real-time loop's per-tick work allocates nothing after warm-up: on two cores a malloc or a
// free of memory another thread allocated can wait on a glibc arena lock held by a preempted
// thread (the stalls of the issue-4 load benchmark). Global operator new is counted here.

#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <new>

#include "control/closed_loop.hpp"
#include "control/experiment.hpp"
#include "db/run_store.hpp"
#include "server/rig.hpp"

namespace {
std::atomic<long> g_allocations{0};
}

// GCC 12 flags free() in a replaced operator delete as mismatched; here new is malloc by design.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
void* operator new(std::size_t n) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
#pragma GCC diagnostic pop

namespace hydroarm {
namespace {

control::Experiment swing_experiment() {
  return control::load_experiment_file(std::string(HYDROARM_SOURCE_DIR) + "/experiments/swing_diarc_ls.json");
}

TEST(RealtimeAllocation, ClosedLoopStepAndTelemetryPushAllocateNothing) {
  const auto e = swing_experiment();
  control::ClosedLoop loop(e, "experiment");
  server::TelemetryRing ring(64);
  std::vector<double> row;
  auto tick = [&] {
    loop.step();
    control::flatten_sample(e, loop.sample(), row);
    ring.push(1, row, 0.0);
  };
  const long start = g_allocations.load();
  for (int k = 0; k < 2000; ++k) {  // warm-up: every ring slot sized, every lazy buffer made
    tick();
    if (k % 10 == 0) ring.drain();
  }
  const long before = g_allocations.load();
  ASSERT_GT(before - start, 0) << "the counter sees the warm-up's allocations (drain copies)";
  for (int k = 0; k < 5000; ++k) tick();  // the ring fills after 64 and then only counts drops
  EXPECT_EQ(g_allocations.load() - before, 0);
}

TEST(RealtimeAllocation, StoreHandOffWithRecycledBuffersAllocatesNothing) {
  const auto dir = std::filesystem::path(::testing::TempDir()) / "hydroarm_alloc";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const auto path = (dir / "a.db").string();
  std::int64_t id;
  {
    db::RunStore store(path);
    id = store.create_run("realtime", nlohmann::json::object(), {"t_s", "x"}, 1);
  }
  db::StoreWriter w(path, 1 << 20);
  constexpr std::size_t kValues = 100;
  std::vector<double> pending;
  pending.reserve(kValues);
  auto fill_and_hand_off = [&](std::int64_t seq) {
    for (std::size_t k = 0; k < kValues; ++k) pending.push_back(static_cast<double>(seq));
    while (!w.try_append(id, seq, pending)) {
    }
  };
  for (std::int64_t b = 0; b < 8; ++b) {  // warm-up: the writer collects spares
    fill_and_hand_off(b * 50);
    w.flush();
  }
  // The producer's filling and hand-off; the writer thread (idle here: flushed) allocates as it
  // likes between them.
  long producer = 0;
  for (std::int64_t b = 8; b < 40; ++b) {
    const long before = g_allocations.load();
    ASSERT_GE(pending.capacity(), kValues);
    fill_and_hand_off(b * 50);
    producer += g_allocations.load() - before;
    w.flush();
  }
  EXPECT_EQ(producer, 0);
  EXPECT_FALSE(w.error_of(id));
}

}  // namespace
}  // namespace hydroarm
