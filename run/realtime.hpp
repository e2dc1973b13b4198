#pragma once
// Real-time placement of the rig's loop (issue 15 goal 5): memory locking, CPU placement, the
// loop thread's set-up, and the absolute-deadline pacing helpers the Runner uses. Linux only.
//
//   - lock_memory(): mlockall(MCL_CURRENT | MCL_FUTURE) when the process may (CAP_IPC_LOCK, or an
//     unlimited RLIMIT_MEMLOCK); otherwise nothing is locked and the message says why. With a
//     finite limit and no capability MCL_FUTURE would make later mappings fail past the limit
//     (malloc returning null in some thread), so it is never tried then.
//   - CPU placement: the rig's loop on one CPU, every other thread of the process (I/O, store
//     writer, batch workers, sweep executors and the processes they start) on the others. The
//     process mask is narrowed at start-up, before any thread exists (threads inherit it); the
//     loop thread alone moves to the rig CPU (enter_rig_thread).
//   - enter_rig_thread(): names the thread "hydroarm-rig", pins it, SCHED_FIFO, prefaults its
//     stack. Called once at the start of each real-time run (syscalls there, none per tick).

#include <chrono>
#include <cstddef>
#include <ctime>
#include <string>
#include <string_view>
#include <vector>

namespace hydroarm::run::rt {

// "0-3,5,7-8" -> {0,1,2,3,5,7,8} (sorted, unique). Throws std::invalid_argument on anything else
// (empty, a reversed range, a negative or non-numeric part, a CPU >= 1024).
std::vector<int> parse_cpu_list(std::string_view s);

// The rig's CPU among `allowed` (the process's affinity, sorted): `requested` < 0 means automatic
// (the last allowed CPU); -1 is returned when there is nothing to place (fewer than two allowed
// CPUs: a no-op on one core). A requested CPU outside `allowed` throws std::invalid_argument.
int choose_rig_cpu(const std::vector<int>& allowed, int requested);

// The CPUs the other threads keep: `allowed` without `rig_cpu` (all of them when rig_cpu < 0).
std::vector<int> other_cpus(const std::vector<int>& allowed, int rig_cpu);

// The process's current CPU affinity (sched_getaffinity), sorted.
std::vector<int> allowed_cpus();

struct PlacementResult {
  int rig_cpu = -1;           // -1: not placed
  std::vector<int> others;    // the rest of the process's threads
  std::string message;        // for the log
};
// Start-up, before any thread is created: chooses the rig's CPU (`requested` as choose_rig_cpu;
// `disabled` leaves everything as it is), narrows the calling thread's (and so every later
// thread's) affinity to the others and records the rig's CPU for enter_rig_thread.
PlacementResult place_process(int requested, bool disabled);

// The loop's SCHED_FIFO priority (--rig-priority), 1..99.
inline constexpr int kDefaultRigPriority = 20;
void set_rig_priority(int priority);
int rig_priority();

// The CPU enter_rig_thread pins the loop to (-1: none); set by place_process or directly.
void set_rig_cpu(int cpu);
int rig_cpu();

struct MemoryLockResult {
  bool locked = false;
  std::string message;  // for the log: what was done, or why not
};
// mlockall(MCL_CURRENT | MCL_FUTURE) when permitted (see above).
MemoryLockResult lock_memory();
bool memory_locked();  // lock_memory succeeded in this process

// True when the process may lock any amount of memory: CAP_IPC_LOCK in `cap_eff_hex` (the CapEff
// line of /proc/self/status) or an unlimited RLIMIT_MEMLOCK.
bool may_lock_all(std::string_view cap_eff_hex, bool memlock_unlimited);

struct RigThreadResult {
  bool realtime_priority = false;  // SCHED_FIFO was granted
  int cpu = -1;                    // pinned to, -1: not pinned
};
// The loop thread's set-up at the start of a run (see above). `priority`: SCHED_FIFO priority.
RigThreadResult enter_rig_thread(int priority);

// The CPUs' wake-up latency target (Linux PM QoS, /dev/cpu_dma_latency), held while the object
// lives: the kernel keeps every CPU out of idle states slower to leave than `target_us`. With 0 an
// idle CPU polls instead of halting; in a virtual machine a halted vCPU must first be scheduled
// again by the host, which is where most of a 1 kHz loop's late wake-ups come from (measured:
// bench/README.md, goal 5). cyclictest holds 0 the same way unless run with --laptop, so the
// rig's figures are comparable with its only when this is held too. Costs power: the rig's CPU
// spins between ticks. `target_us` < 0, or a process that may not open the device (not root),
// holds nothing (held() false). The value holds for as long as the file stays open.
class CpuLatencyTarget {
 public:
  explicit CpuLatencyTarget(int target_us);
  ~CpuLatencyTarget();
  CpuLatencyTarget(const CpuLatencyTarget&) = delete;
  CpuLatencyTarget& operator=(const CpuLatencyTarget&) = delete;
  bool held() const { return fd_ >= 0; }

 private:
  int fd_ = -1;
};

// The target the rig's runs hold (--cpu-latency-us): 0 by default as cyclictest; < 0 none.
inline constexpr int kDefaultCpuLatencyTargetUs = 0;
void set_cpu_latency_target_us(int target_us);
int cpu_latency_target_us();

// Touches `bytes` of the calling thread's stack below the current frame so the loop never faults
// a stack page in later.
void prefault_stack(std::size_t bytes);

// Pacing: tick due at wall_t0 + (sim_t - sim_t0) / rtf (rtf > 0), on the steady clock.
std::chrono::steady_clock::time_point pacing_due(std::chrono::steady_clock::time_point wall_t0, double sim_t,
                                                 double sim_t0, double rtf);
// A steady_clock time point as a CLOCK_MONOTONIC timespec (libstdc++'s steady_clock is it).
timespec to_timespec(std::chrono::steady_clock::time_point t);
// clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME) until `due` (again after a signal).
void sleep_until(std::chrono::steady_clock::time_point due);

}  // namespace hydroarm::run::rt
