// tools::RowPipe (rows to a writer thread) and CsvSink on a writer thread: every row arrives, in
// order, bit for bit; the rows in flight are bounded by construction (a stalled writer stops the
// producer at kBlocks x kRowsPerBlock rows); the writer's error reaches the run; a pipe destroyed
// unfinished does not hang. A background samples.csv is byte-identical to an inline one.
// Assertions are on values and counts; the one wait is an upper bound that a slow machine can only
// make easier, never a timed pass/fail.

#include <gtest/gtest.h>

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <sstream>
#include <stdexcept>
#include <thread>
#include <vector>

#include "run/closed_loop.hpp"
#include "run/experiment.hpp"
#include "run/runner.hpp"
#include "tools/output_files.hpp"
#include "tools/row_pipe.hpp"
#include "tools/run_sinks.hpp"

namespace hydroarm {
namespace {

using tools::RowPipe;
constexpr std::size_t kColumns = 3;
constexpr std::size_t kCapacity = RowPipe::kBlocks * RowPipe::kRowsPerBlock;

std::vector<double> row_of(std::size_t i) {  // distinct, not exactly representable in decimal
  return {static_cast<double>(i), 1.0 / (3.0 + static_cast<double>(i)), -static_cast<double>(i) * 0.1};
}

TEST(RowPipe, DeliversEveryRowInOrderBitForBit) {
  std::vector<std::vector<double>> got;
  RowPipe pipe(kColumns, [&](std::span<const double> r) { got.emplace_back(r.begin(), r.end()); });
  const std::size_t n = 3 * kCapacity + 17;  // several rounds of every block, and a partial last block
  for (std::size_t i = 0; i < n; ++i) pipe.push(row_of(i));
  pipe.finish();  // joins: `got` is complete and no longer written
  ASSERT_EQ(got.size(), n);
  for (std::size_t i = 0; i < n; ++i) EXPECT_EQ(got[i], row_of(i)) << "row " << i;
}

TEST(RowPipe, RefusesARowOfTheWrongWidth) {
  RowPipe pipe(kColumns, [](std::span<const double>) {});
  const std::vector<double> two{1.0, 2.0};
  EXPECT_THROW(pipe.push(two), std::logic_error);
  pipe.finish();
  EXPECT_THROW(pipe.push(row_of(0)), std::logic_error);  // after finish
}

TEST(RowPipe, AStalledWriterStopsTheProducerAtTheBound) {
  std::mutex m;
  std::condition_variable cv;
  bool release = false, writer_started = false;
  std::size_t consumed = 0;
  RowPipe pipe(kColumns, [&](std::span<const double>) {
    std::unique_lock<std::mutex> lock(m);
    writer_started = true;
    cv.notify_all();
    cv.wait(lock, [&] { return release; });  // the first row stalls the writer until released
    ++consumed;
  });
  std::atomic<std::size_t> pushed{0};
  const std::size_t n = 4 * kCapacity;
  std::thread producer([&] {
    for (std::size_t i = 0; i < n; ++i) {
      pipe.push(row_of(i));
      pushed.fetch_add(1);
    }
  });
  {
    std::unique_lock<std::mutex> lock(m);
    cv.wait(lock, [&] { return writer_started; });
  }
  // The writer holds block 0; the producer fills the other three and the fourth block's hand-over
  // waits for a free one: kCapacity - 1 pushes return. Reaching that takes no time we assert on.
  while (pushed.load() < kCapacity - 1) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  std::this_thread::sleep_for(std::chrono::milliseconds(50));  // room to overrun, were it not bounded
  EXPECT_EQ(pushed.load(), kCapacity - 1);
  {
    std::lock_guard<std::mutex> lock(m);
    release = true;
  }
  cv.notify_all();
  producer.join();
  pipe.finish();
  EXPECT_EQ(consumed, n);
}

TEST(RowPipe, TheWritersErrorReachesTheProducer) {
  std::size_t seen = 0;
  RowPipe pipe(kColumns, [&](std::span<const double>) {
    if (++seen == 300) throw std::runtime_error("samples.csv.partial: write failed: No space left on device");
  });
  std::string error;
  try {
    for (std::size_t i = 0; i < 4 * kCapacity; ++i) pipe.push(row_of(i));
    pipe.finish();
  } catch (const std::runtime_error& ex) {
    error = ex.what();
  }
  EXPECT_EQ(error, "samples.csv.partial: write failed: No space left on device");
  EXPECT_EQ(seen, 300u);  // the writer stopped at its failure
}

TEST(RowPipe, AnUnfinishedPipeIsAbandonedWithoutHanging) {
  std::atomic<std::size_t> consumed{0};
  {
    RowPipe pipe(kColumns, [&](std::span<const double>) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
      consumed.fetch_add(1);
    });
    for (std::size_t i = 0; i < kCapacity - 1; ++i) pipe.push(row_of(i));  // never waits: one block is free
  }  // the destructor stops the writer after the row it is on, ~0.77 s of rows before the end
  EXPECT_LT(consumed.load(), kCapacity);
}

std::string read_file(const std::filesystem::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::ostringstream s;
  s << f.rdbuf();
  return s.str();
}

// The swing experiment for 2 s (2001 rows: several blocks and a partial one) through the Runner.
std::string samples_csv(tools::SinkThread thread, const std::filesystem::path& dir) {
  auto e = run::load_experiment_file(std::string(HYDROARM_SOURCE_DIR) + "/experiments/swing_diarc_ls.json");
  e.duration_s = 2.0;
  run::ClosedLoop loop(e, "row pipe test");
  const auto path = dir / (thread == tools::SinkThread::Background ? "background.csv" : "inline.csv");
  tools::CsvSink csv(path, 1, 0, thread);
  std::vector<run::SampleSink*> sinks{&csv};
  const run::Pacing as_fast_as_possible;
  run::Runner runner(loop, sinks, as_fast_as_possible, nullptr);
  const run::RunResult r = runner.run();
  EXPECT_EQ(r.status, "completed") << r.error;
  return read_file(path);
}

TEST(CsvSinkOnAWriterThread, WritesTheSameBytesAsInline) {
  const auto dir = std::filesystem::temp_directory_path() / ("hydroarm_row_pipe_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string inline_csv = samples_csv(tools::SinkThread::Inline, dir);
  const std::string background_csv = samples_csv(tools::SinkThread::Background, dir);
  std::filesystem::remove_all(dir);
  EXPECT_EQ(std::count(inline_csv.begin(), inline_csv.end(), '\n'), 2002);  // header + t = 0 .. 2 s at 1 ms
  EXPECT_TRUE(inline_csv == background_csv);
}

TEST(CsvSinkOnAWriterThread, AStoppedRunLeavesNoFile) {
  const auto dir = std::filesystem::temp_directory_path() / ("hydroarm_row_pipe_stop_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  auto e = run::load_experiment_file(std::string(HYDROARM_SOURCE_DIR) + "/experiments/swing_diarc_ls.json");
  run::ClosedLoop loop(e, "row pipe stop test");
  {
    tools::CsvSink csv(dir / "samples.csv", 1, 0, tools::SinkThread::Background);
    std::vector<run::SampleSink*> sinks{&csv};
    std::atomic<bool> stop{true};  // stopped at once: after the first sample
    run::StopFlag flag(stop);
    const run::Pacing as_fast_as_possible;
    run::Runner runner(loop, sinks, as_fast_as_possible, &flag);
    EXPECT_EQ(runner.run().status, "stopped");
  }
  EXPECT_FALSE(std::filesystem::exists(dir / "samples.csv"));
  EXPECT_FALSE(std::filesystem::exists(dir / "samples.csv.partial"));
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace hydroarm
