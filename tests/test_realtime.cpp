// The real-time helpers (run/realtime.hpp): CPU list parsing and placement choice, the memory
// lock's permission check, the pacing deadline and its timespec, the PM QoS latency hold. No
// timing assertions.
#include <gtest/gtest.h>

#include <fcntl.h>
#include <unistd.h>

#include <cstdint>
#include <stdexcept>

#include "run/realtime.hpp"
#include "run/runner.hpp"

using namespace hydroarm::run;
using clock_t_ = std::chrono::steady_clock;

TEST(CpuList, ParsesSinglesRangesAndSortsUnique) {
  EXPECT_EQ(rt::parse_cpu_list("0"), (std::vector<int>{0}));
  EXPECT_EQ(rt::parse_cpu_list("1,0"), (std::vector<int>{0, 1}));
  EXPECT_EQ(rt::parse_cpu_list("0-3,5,7-8"), (std::vector<int>{0, 1, 2, 3, 5, 7, 8}));
  EXPECT_EQ(rt::parse_cpu_list("2-2,2"), (std::vector<int>{2}));
}

TEST(CpuList, RefusesMalformedLists) {
  for (const char* bad : {"", ",", "1,", "-1", "a", "3-1", "1-", "0x1", " 1", "1024", "99999", "1--2"})
    EXPECT_THROW(rt::parse_cpu_list(bad), std::invalid_argument) << "'" << bad << "'";
}

TEST(CpuPlacement, AutomaticIsTheLastCpuAndNoOpOnOne) {
  EXPECT_EQ(rt::choose_rig_cpu({0, 1}, -1), 1);
  EXPECT_EQ(rt::choose_rig_cpu({0, 2, 5}, -1), 5);
  EXPECT_EQ(rt::choose_rig_cpu({0}, -1), -1);
  EXPECT_EQ(rt::choose_rig_cpu({3}, 3), -1);  // one CPU: nothing to separate, even when named
  EXPECT_EQ(rt::choose_rig_cpu({}, -1), -1);
}

TEST(CpuPlacement, RequestedCpuMustBeAllowed) {
  EXPECT_EQ(rt::choose_rig_cpu({0, 1}, 0), 0);
  EXPECT_THROW(rt::choose_rig_cpu({0, 1}, 2), std::invalid_argument);
  EXPECT_THROW(rt::choose_rig_cpu({0}, 1), std::invalid_argument);
}

TEST(CpuPlacement, OthersAreTheRest) {
  EXPECT_EQ(rt::other_cpus({0, 1}, 1), (std::vector<int>{0}));
  EXPECT_EQ(rt::other_cpus({0, 1, 2, 3}, 0), (std::vector<int>{1, 2, 3}));
  EXPECT_EQ(rt::other_cpus({0, 1}, -1), (std::vector<int>{0, 1}));
}

TEST(MemoryLock, PermittedWithCapIpcLockOrUnlimitedLimit) {
  EXPECT_TRUE(rt::may_lock_all("000001fffeffffff", false));  // root's capabilities
  EXPECT_TRUE(rt::may_lock_all("0000000000004000", false));  // CAP_IPC_LOCK alone (bit 14)
  EXPECT_FALSE(rt::may_lock_all("0000000000000000", false));
  EXPECT_FALSE(rt::may_lock_all("00000000a80425fb", false));  // Docker's default set: no IPC_LOCK
  EXPECT_TRUE(rt::may_lock_all("0000000000000000", true));
  EXPECT_FALSE(rt::may_lock_all("", false));
  EXPECT_FALSE(rt::may_lock_all("zz", false));
}

TEST(PacingDeadline, AbsoluteFromTheStartAtTheTargetFactor) {
  const clock_t_::time_point t0{std::chrono::seconds(100)};
  EXPECT_EQ(rt::pacing_due(t0, 0.0, 0.0, 1.0), t0);
  EXPECT_EQ(rt::pacing_due(t0, 0.001, 0.0, 1.0), t0 + std::chrono::milliseconds(1));
  EXPECT_EQ(rt::pacing_due(t0, 0.001, 0.0, 0.5), t0 + std::chrono::milliseconds(2));
  EXPECT_EQ(rt::pacing_due(t0, 0.003, 0.001, 2.0), t0 + std::chrono::milliseconds(1));
  // Rounded to the nanosecond: an hour in stays on the grid.
  EXPECT_EQ(rt::pacing_due(t0, 3600.0, 0.0, 1.0), t0 + std::chrono::seconds(3600));
  EXPECT_EQ(rt::pacing_due(t0, 3600.001, 0.0, 1.0), t0 + std::chrono::milliseconds(3600001));
}

TEST(PacingDeadline, TimespecIsTheClocksNanoseconds) {
  const clock_t_::time_point t{std::chrono::nanoseconds(12'345'678'901LL)};
  const timespec ts = rt::to_timespec(t);
  EXPECT_EQ(ts.tv_sec, 12);
  EXPECT_EQ(ts.tv_nsec, 345'678'901L);
  const timespec zero = rt::to_timespec(clock_t_::time_point{});
  EXPECT_EQ(zero.tv_sec, 0);
  EXPECT_EQ(zero.tv_nsec, 0);
}


// The PM QoS hold: -1 holds nothing; 0, where the process may open /dev/cpu_dma_latency (root, as
// CI), is the kernel's aggregated target while held (the device reads back the current target
// as a binary s32 in us). Other holders (a concurrent test's rig run) can only hold 0 too.
TEST(CpuLatencyTarget, MinusOneHoldsNothing) { EXPECT_FALSE(rt::CpuLatencyTarget(-1).held()); }

TEST(CpuLatencyTarget, ZeroIsTheKernelsTargetWhileHeld) {
  if (::access("/dev/cpu_dma_latency", W_OK) != 0) GTEST_SKIP() << "/dev/cpu_dma_latency not writable here (not root)";
  const rt::CpuLatencyTarget hold(0);
  ASSERT_TRUE(hold.held());
  std::int32_t now = -1;
  const int fd = ::open("/dev/cpu_dma_latency", O_RDONLY | O_CLOEXEC);
  ASSERT_GE(fd, 0);
  EXPECT_EQ(::read(fd, &now, sizeof now), static_cast<ssize_t>(sizeof now));
  ::close(fd);
  EXPECT_EQ(now, 0);
}
