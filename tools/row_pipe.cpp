#include "tools/row_pipe.hpp"

#include <algorithm>
#include <stdexcept>

namespace hydroarm::tools {

RowPipe::RowPipe(std::size_t columns, Consume consume) : columns_(columns), consume_(std::move(consume)), blocks_(kBlocks) {
  if (columns_ == 0) throw std::logic_error("RowPipe: no columns");
  for (Block& b : blocks_) b.values.resize(kRowsPerBlock * columns_);
  for (std::size_t i = 1; i < kBlocks; ++i) free_.push_back(i);  // block 0 is the first one filled
  writer_ = std::thread([this] { writer_loop(); });
}

RowPipe::~RowPipe() {
  {
    std::lock_guard<std::mutex> lock(m_);  // under the lock: the writer's wait cannot miss it
    abandon_ = true;
  }
  to_writer_.notify_all();
  if (writer_.joinable()) writer_.join();
}

void RowPipe::throw_if_failed_locked() const {
  if (!error_.empty()) throw std::runtime_error(error_);
}

void RowPipe::push(std::span<const double> row) {
  if (finished_) throw std::logic_error("RowPipe::push after finish");
  if (row.size() != columns_) throw std::logic_error("RowPipe::push: wrong number of values");
  Block& b = blocks_[filling_];
  std::copy(row.begin(), row.end(), b.values.begin() + static_cast<std::ptrdiff_t>(b.rows * columns_));
  if (++b.rows < kRowsPerBlock) return;  // the common case: no lock
  std::unique_lock<std::mutex> lock(m_);
  throw_if_failed_locked();
  hand_over_locked(lock);
  to_run_.wait(lock, [this] { return !free_.empty() || !error_.empty(); });
  throw_if_failed_locked();
  filling_ = free_.front();
  free_.pop_front();
}

void RowPipe::hand_over_locked(std::unique_lock<std::mutex>&) {
  ready_.push_back(filling_);
  to_writer_.notify_one();
}

void RowPipe::finish() {
  if (finished_) return;
  finished_ = true;
  {
    std::unique_lock<std::mutex> lock(m_);
    if (blocks_[filling_].rows > 0) hand_over_locked(lock);
    closing_ = true;
  }
  to_writer_.notify_one();
  writer_.join();
  std::lock_guard<std::mutex> lock(m_);
  throw_if_failed_locked();
}

void RowPipe::writer_loop() {
  std::unique_lock<std::mutex> lock(m_);
  for (;;) {
    to_writer_.wait(lock, [this] { return abandon_ || !ready_.empty() || closing_; });
    if (abandon_ || ready_.empty()) return;  // abandoned, or closing with nothing left
    const std::size_t i = ready_.front();
    ready_.pop_front();
    lock.unlock();
    Block& b = blocks_[i];
    std::string failure;
    try {
      for (std::size_t r = 0; r < b.rows; ++r) {
        consume_(std::span<const double>(b.values.data() + r * columns_, columns_));
        if (abandon_.load(std::memory_order_relaxed)) break;
      }
    } catch (const std::exception& ex) {
      failure = ex.what();
      if (failure.empty()) failure = "writing a sample failed";
    }
    b.rows = 0;
    lock.lock();
    free_.push_back(i);
    if (!failure.empty()) {
      error_ = std::move(failure);
      to_run_.notify_all();
      return;
    }
    to_run_.notify_one();
  }
}

}  // namespace hydroarm::tools
