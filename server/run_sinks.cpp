#include "server/run_sinks.hpp"

#include <chrono>
#include <thread>

#include "server/rig.hpp"

namespace hydroarm::server {

StoreSink::StoreSink(db::StoreWriter& writer, std::int64_t run_id, int store_every, const run::Pacing& pacing, Mode mode)
    : writer_(writer), run_id_(run_id), store_every_(store_every < 1 ? 1 : store_every), pacing_(pacing), mode_(mode) {}

void StoreSink::begin(const std::vector<std::string>& columns) {
  ncols_ = columns.size();
  // Exactly one hand-off's room: every buffer then has the same capacity and the writer's
  // recycled ones always fit (a larger first buffer found no spare as large after it, and the
  // loop allocated: test_realtime_alloc).
  if (mode_ == Mode::RealTime) pending_.reserve(kBatch * ncols_);
}

bool StoreSink::sample(std::int64_t seq, const std::vector<double>& row) {
  if (seq % store_every_ == 0) {
    if (pending_.empty()) pending_first_ = seq;
    pending_.insert(pending_.end(), row.begin(), row.end());
  }
  if (mode_ == Mode::RealTime) {
    flush_events(false);
    if (!hand_off()) {
      error_ = "the run store could not keep up (backlog over " + std::to_string(kBacklogMax) + " samples)";
      return false;
    }
  } else if (pending_.size() > kBatchChunk * row.size()) {
    flush_samples();  // batch mode may wait for the store; it is not real-time
  }
  if (writer_.any_error()) {
    if (auto err = writer_.error_of(run_id_)) {  // the store refused this run: it ends
      error_ = *err;
      return false;
    }
  }
  return true;
}

bool StoreSink::hand_off() {
  using clock = std::chrono::steady_clock;
  if (pending_.empty() || pending_.size() < kBatch * ncols_) return true;
  if (writer_.try_append(run_id_, pending_first_, pending_, store_every_, mode_ == Mode::RealTime)) return true;  // pending_: a recycled buffer
  const double rtf = pacing_.target_rtf.load();
  if ((rtf == 0.0 || rtf > 1.0) && pending_.size() >= kThrottleBacklog * ncols_) {
    const auto w0 = clock::now();
    while (!writer_.try_append(run_id_, pending_first_, pending_, store_every_, mode_ == Mode::RealTime)) {
      if (writer_.error_of(run_id_) || clock::now() - w0 > std::chrono::duration<double>(kStoreWaitMaxS)) return false;
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    waited_s_ += std::chrono::duration<double>(clock::now() - w0).count();
    return true;
  }
  return pending_.size() < kBacklogMax * ncols_;  // keep and retry next tick
}

void StoreSink::flush_samples() {
  const auto nap = std::chrono::milliseconds(mode_ == Mode::Batch ? 2 : 1);
  while (!pending_.empty() && !writer_.try_append(run_id_, pending_first_, pending_, store_every_, mode_ == Mode::RealTime)) {
    if (writer_.error_of(run_id_)) {  // the store refused this run (or the writer stopped): nothing more lands
      pending_.clear();
      return;
    }
    std::this_thread::sleep_for(nap);
  }
}

void StoreSink::event(double t_s, const std::string& kind, const nlohmann::json& data) {
  unstored_events_.push_back({t_s, kind, data});  // the store gets every one: flush_events
}

void StoreSink::flush_events(bool wait) {
  while (!unstored_events_.empty()) {
    auto& e = unstored_events_.front();
    if (writer_.try_event(run_id_, e.t_s, e.kind, e.data)) {
      unstored_events_.pop_front();
    } else if (wait) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    } else {
      return;  // the writer is busy: retry at the next tick
    }
  }
}

void StoreSink::drain() {
  flush_events(true);
  flush_samples();  // the run is over: the rest must reach the store
}

void StoreSink::end(const std::string& status, const std::string& error, const nlohmann::ordered_json& summary) {
  writer_.finish(run_id_, status, nlohmann::json(summary), error);
}

void EventFeed::try_publish(std::int64_t run_id, double t_s, const std::string& kind, const nlohmann::json& data) {
  std::unique_lock<std::mutex> l(m_, std::try_to_lock);  // the stream may miss one; the store does not
  if (l.owns_lock() && events_.size() < kMax)
    events_.push_back({{"run_id", run_id}, {"t_s", t_s}, {"kind", kind}, {"data", data}});
}

std::vector<nlohmann::json> EventFeed::drain() {
  std::lock_guard<std::mutex> l(m_);
  std::vector<nlohmann::json> out;
  out.swap(events_);
  return out;
}

bool TelemetrySink::sample(std::int64_t seq, const std::vector<double>& row) {
  if (seq == 0) return true;  // the stream starts with the first tick (as the rig always did)
  ring_.push(run_id_, row,
             std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count());
  return true;
}

}  // namespace hydroarm::server
