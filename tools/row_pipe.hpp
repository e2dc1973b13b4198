#pragma once
// RowPipe: a run's sample rows handed to a writer thread, so that formatting and writing them
// (samples.csv: shortest round-trip text, 60–130 ns a value here) overlaps the simulation instead
// of adding to it (issue 15 goal 3).
//
// The run's thread copies each row into a block; a full block goes to the writer thread, which
// calls `consume` on each of its rows in order. Memory is bounded by construction: kBlocks blocks
// of kRowsPerBlock rows, allocated once; when the writer is behind and every block is full, push()
// waits for one (the run slows to the writer's pace, nothing is dropped). An exception from
// `consume` stops the writer; push() and finish() then throw its message.

#include <atomic>
#include <condition_variable>
#include <cstddef>
#include <deque>
#include <exception>
#include <functional>
#include <mutex>
#include <span>
#include <string>
#include <thread>
#include <vector>

namespace hydroarm::tools {

class RowPipe {
 public:
  using Consume = std::function<void(std::span<const double> row)>;
  static constexpr std::size_t kBlocks = 4;           // in flight at most: 4 x 256 rows
  static constexpr std::size_t kRowsPerBlock = 256;   // one hand-over (a lock) per 256 rows

  RowPipe(std::size_t columns, Consume consume);  // starts the writer thread
  ~RowPipe();  // without finish(): the writer stops after the row it is on; the rest is dropped
  RowPipe(const RowPipe&) = delete;
  RowPipe& operator=(const RowPipe&) = delete;

  // Copies `row` (exactly `columns` values); may wait for a free block. Throws the writer's error.
  void push(std::span<const double> row);
  // Hands over what is left, waits until the writer has consumed every row and joins it. Throws
  // the writer's error. push() after finish() is a logic error.
  void finish();

 private:
  struct Block {
    std::vector<double> values;  // kRowsPerBlock x columns
    std::size_t rows = 0;
  };
  void writer_loop();
  void hand_over_locked(std::unique_lock<std::mutex>& lock);  // the filling block to the writer
  void throw_if_failed_locked() const;

  std::size_t columns_;
  Consume consume_;
  std::vector<Block> blocks_;
  std::size_t filling_ = 0;         // the block push() fills (owned by the run's thread)
  std::mutex m_;
  std::condition_variable to_writer_, to_run_;
  std::deque<std::size_t> ready_;   // full blocks, oldest first (at most kBlocks)
  std::deque<std::size_t> free_;    // empty blocks
  bool closing_ = false;            // finish(): no more blocks come
  std::atomic<bool> abandon_{false};  // destructor: stop now (read by the writer between rows)
  bool finished_ = false;
  std::string error_;               // the writer's failure
  std::thread writer_;
};

}  // namespace hydroarm::tools
