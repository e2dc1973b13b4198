// The JSON protocol's telemetry frames (server/ws_frames.hpp): which broadcaster ticks a rate
// is due on, and that a frame is encoded once for every session that gets it.
#include "server/ws_frames.hpp"

#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

using namespace hydroarm::server;

namespace {
// Frames a session at `rate` gets over the ticks (from, from + n], every tick run.
int due_in(std::uint64_t from, std::uint64_t n, double rate) {
  int k = 0;
  for (std::uint64_t t = from + 1; t <= from + n; ++t) k += frame_due(t - 1, t, rate) ? 1 : 0;
  return k;
}
}  // namespace

TEST(WsFrames, FiftyHertzIsEveryTwentiethTick) {
  static_assert(kTickHz == 1000);
  for (std::uint64_t t = 1; t < 2000; ++t) EXPECT_EQ(frame_due(t - 1, t, 50), t % 20 == 0) << t;
}

TEST(WsFrames, EveryRateGetsItsFramesPerSecondEvenlySpread) {
  for (double rate : {1.0, 3.0, 7.0, 20.0, 33.0, 50.0, 60.0, 120.0, 199.0, 200.0}) {
    // Over any whole second (kTickHz ticks) exactly `rate` frames, whatever the start.
    for (std::uint64_t from : {0ull, 17ull, 1000ull, 123456789ull}) EXPECT_EQ(due_in(from, kTickHz, rate), rate) << rate;
    // Gaps between frames differ by at most one tick.
    std::uint64_t last = 0, lo = ~0ull, hi = 0;
    for (std::uint64_t t = 1; t < 10 * kTickHz; ++t)
      if (frame_due(t - 1, t, rate)) {
        if (last) lo = std::min(lo, t - last), hi = std::max(hi, t - last);
        last = t;
      }
    EXPECT_LE(hi - lo, 1u) << rate;
  }
  EXPECT_EQ(due_in(0, 1000, 200), 200);
}

TEST(WsFrames, ALateTickThatSkipsNumbersLosesNoFrame) {
  // The I/O thread ran ticks 15, 45, 46, 85 (it was late): a 50 Hz session is due on 45 (ticks
  // 20 and 40 were skipped: one frame for them) and 85 (80), not 46; a tick run twice is never due.
  EXPECT_TRUE(frame_due(15, 45, 50));
  EXPECT_FALSE(frame_due(45, 46, 50));
  EXPECT_TRUE(frame_due(46, 85, 50));
  EXPECT_FALSE(frame_due(85, 85, 50));
  EXPECT_FALSE(frame_due(0, 0, 50));
  // Over a second of ticks run every 7th number, a 20 Hz session still gets 20 frames.
  int k = 0;
  for (std::uint64_t t = 7; t <= kTickHz; t += 7) k += frame_due(t - 7, t, 20) ? 1 : 0;
  k += frame_due(kTickHz - kTickHz % 7, kTickHz, 20) ? 1 : 0;
  EXPECT_EQ(k, 20);
}

TEST(WsFrames, HeadAndSamplesMakeTheDocumentedFrame) {
  const TelemetryHead h{7, 10, 1766462400.125, 2, 30, 4, 0.999, 12.5};
  const std::string text = telemetry_head_text(h) + "[[1,2],[3,4]]" + "}";
  const auto j = nlohmann::json::parse(text);
  EXPECT_EQ(j["type"], "telemetry");
  EXPECT_EQ(j["run_id"], 7);
  EXPECT_EQ(j["every"], 10);
  EXPECT_DOUBLE_EQ(j["newest_sample_wall_s"].get<double>(), 1766462400.125);
  EXPECT_EQ(j["dropped"], 2);
  EXPECT_EQ(j["skipped_samples"], 30);
  EXPECT_EQ(j["rig_dropped"], 4);
  EXPECT_DOUBLE_EQ(j["realtime_factor"].get<double>(), 0.999);
  EXPECT_DOUBLE_EQ(j["jitter_p99_us"].get<double>(), 12.5);
  EXPECT_EQ(j["samples"], nlohmann::json::parse("[[1,2],[3,4]]"));
}

TEST(WsFrames, OneEncodingPerFrameSharedBySessions) {
  TelemetryFrames frames;
  int rows = 0, heads = 0;
  auto get = [&](std::uint64_t first, int every, std::uint64_t stop, std::uint64_t dropped, std::uint64_t skipped) {
    return frames.get(
        first, every, stop, dropped, skipped, [&] { ++rows; return std::string("[[0]]"); },
        [&] { ++heads; return TelemetryHead{1, every, 0, dropped, skipped, 0, 1, 0}; });
  };
  // 50 sessions with one subscription at the live edge: one frame, encoded once.
  const auto a = get(100, 10, 120, 0, 0);
  for (int i = 0; i < 49; ++i) {
    const auto b = get(100, 10, 120, 0, 0);
    EXPECT_EQ(a.head.get(), b.head.get());
    EXPECT_EQ(a.samples.get(), b.samples.get());
  }
  EXPECT_EQ(rows, 1);
  EXPECT_EQ(heads, 1);
  // A session that lost frames: its own head (its counters), the same samples.
  const auto c = get(100, 10, 120, 3, 0);
  EXPECT_NE(a.head.get(), c.head.get());
  EXPECT_EQ(a.samples.get(), c.samples.get());
  EXPECT_NE(c.head->find("\"dropped\":3"), std::string::npos);
  // Another decimation or another range: encoded apart.
  const auto d = get(100, 1, 120, 0, 0);
  const auto e = get(90, 10, 120, 0, 0);
  EXPECT_NE(a.samples.get(), d.samples.get());
  EXPECT_NE(a.samples.get(), e.samples.get());
  EXPECT_EQ(rows, 3);
  EXPECT_EQ(heads, 4);
  EXPECT_EQ(frames.encoded_samples(), 3u);
  EXPECT_EQ(frames.encoded_heads(), 4u);
}

TEST(WsFrames, ADueFrameWaitsForItsNewestKeptSampleToArrive) {
  // every 10th sample; the buffer ends at 125, this tick brought 123 and 124.
  EXPECT_FALSE(send_now(100, 123, 125, 10, 0, 50));  // 120 is kept, but it came 3 ticks ago
  EXPECT_TRUE(send_now(100, 120, 125, 10, 0, 50));   // 120 came in this tick
  EXPECT_TRUE(send_now(100, 130, 131, 10, 0, 50));   // 130, just in
  EXPECT_FALSE(send_now(100, 131, 131, 10, 0, 50));  // nothing came in
  // every sample kept: any sample that came in sends it.
  EXPECT_TRUE(send_now(100, 124, 125, 1, 0, 50));
  EXPECT_FALSE(send_now(125, 125, 125, 1, 0, 50));
  // The cursor past what came in: only kept samples at or after the cursor count.
  EXPECT_FALSE(send_now(121, 120, 125, 10, 0, 50));
  // Waited a whole period (20 ticks at 50 Hz): goes with what it has (a paused or ended run).
  EXPECT_FALSE(send_now(100, 123, 125, 10, 19, 50));
  EXPECT_TRUE(send_now(100, 123, 125, 10, 20, 50));
  EXPECT_TRUE(send_now(100, 125, 125, 10, 1000, 1));
}
