#include "run/realtime.hpp"

#include <pthread.h>
#include <sched.h>
#include <sys/mman.h>
#include <fcntl.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace hydroarm::run::rt {

namespace {
std::atomic<int> g_rig_cpu{-1};
std::atomic<int> g_rig_priority{kDefaultRigPriority};
std::atomic<bool> g_locked{false};
std::atomic<int> g_cpu_latency_target_us{kDefaultCpuLatencyTargetUs};
constexpr int kMaxCpu = 1024;

int parse_cpu(std::string_view s, std::string_view whole) {
  if (s.empty() || s.size() > 4 || !std::all_of(s.begin(), s.end(), [](char c) { return c >= '0' && c <= '9'; }))
    throw std::invalid_argument("not a CPU list: '" + std::string(whole) + "'");
  const int v = std::stoi(std::string(s));
  if (v >= kMaxCpu) throw std::invalid_argument("CPU " + std::to_string(v) + " out of range in '" + std::string(whole) + "'");
  return v;
}
}  // namespace

std::vector<int> parse_cpu_list(std::string_view s) {
  std::vector<int> out;
  if (s.empty()) throw std::invalid_argument("not a CPU list: ''");
  std::size_t pos = 0;
  while (pos <= s.size()) {
    const std::size_t comma = std::min(s.find(',', pos), s.size());
    const std::string_view part = s.substr(pos, comma - pos);
    const std::size_t dash = part.find('-');
    if (dash == std::string_view::npos) {
      out.push_back(parse_cpu(part, s));
    } else {
      const int a = parse_cpu(part.substr(0, dash), s), b = parse_cpu(part.substr(dash + 1), s);
      if (b < a) throw std::invalid_argument("reversed range in CPU list '" + std::string(s) + "'");
      for (int c = a; c <= b; ++c) out.push_back(c);
    }
    pos = comma + 1;
  }
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  return out;
}

namespace {
// "0,1,3". Appended piece by piece: `"," + std::to_string(c)` trips GCC 12's -Wrestrict (a false
// positive in char_traits' memcpy).
std::string join(const std::vector<int>& v) {
  std::string s;
  for (int c : v) {
    if (!s.empty()) s += ',';
    s += std::to_string(c);
  }
  return s;
}
}  // namespace

int choose_rig_cpu(const std::vector<int>& allowed, int requested) {
  if (requested >= 0 && std::find(allowed.begin(), allowed.end(), requested) == allowed.end()) {
    throw std::invalid_argument("--rig-cpu " + std::to_string(requested) + " is not among the process's CPUs (" + join(allowed) + ")");
  }
  if (allowed.size() < 2) return -1;  // one core: nothing to separate
  return requested >= 0 ? requested : allowed.back();
}

std::vector<int> other_cpus(const std::vector<int>& allowed, int rig_cpu) {
  std::vector<int> out;
  for (int c : allowed)
    if (c != rig_cpu) out.push_back(c);
  return out;
}

std::vector<int> allowed_cpus() {
  cpu_set_t set;
  CPU_ZERO(&set);
  std::vector<int> out;
  if (sched_getaffinity(0, sizeof set, &set) != 0) return out;
  for (int c = 0; c < CPU_SETSIZE; ++c)
    if (CPU_ISSET(c, &set)) out.push_back(c);
  return out;
}

PlacementResult place_process(int requested, bool disabled) {
  PlacementResult r;
  const std::vector<int> allowed = allowed_cpus();
  if (disabled) {
    r.others = allowed;
    r.message = "CPU placement off (--no-cpu-placement): every thread on CPUs " + join(allowed);
    set_rig_cpu(-1);
    return r;
  }
  r.rig_cpu = choose_rig_cpu(allowed, requested);
  r.others = other_cpus(allowed, r.rig_cpu);
  if (r.rig_cpu < 0) {
    r.message = "CPU placement: one CPU (" + join(allowed) + "), nothing to separate";
    set_rig_cpu(-1);
    return r;
  }
  cpu_set_t set;
  CPU_ZERO(&set);
  for (int c : r.others) CPU_SET(c, &set);
  if (sched_setaffinity(0, sizeof set, &set) != 0) {
    r.message = std::string("CPU placement failed (sched_setaffinity: ") + std::strerror(errno) + "): threads left on CPUs " + join(allowed);
    r.rig_cpu = -1;
    r.others = allowed;
    set_rig_cpu(-1);
    return r;
  }
  set_rig_cpu(r.rig_cpu);
  r.message = "CPU placement: the rig's loop on CPU " + std::to_string(r.rig_cpu) +
              ", I/O, store writer, batch workers and sweeps on CPUs " + join(r.others);
  return r;
}

void set_rig_cpu(int cpu) { g_rig_cpu = cpu; }
int rig_cpu() { return g_rig_cpu; }

bool may_lock_all(std::string_view cap_eff_hex, bool memlock_unlimited) {
  if (memlock_unlimited) return true;
  unsigned long long caps = 0;
  try {
    caps = std::stoull(std::string(cap_eff_hex), nullptr, 16);
  } catch (const std::exception&) {
    return false;
  }
  constexpr int kCapIpcLock = 14;
  return (caps >> kCapIpcLock) & 1ULL;
}

MemoryLockResult lock_memory() {
  MemoryLockResult r;
  rlimit lim{};
  getrlimit(RLIMIT_MEMLOCK, &lim);
  const bool unlimited = lim.rlim_cur == RLIM_INFINITY;
  std::string cap_eff;
  {
    std::ifstream st("/proc/self/status");
    std::string line;
    while (std::getline(st, line))
      if (line.rfind("CapEff:", 0) == 0) {
        std::istringstream is(line.substr(7));
        is >> cap_eff;
      }
  }
  if (!may_lock_all(cap_eff, unlimited)) {
    r.message = "memory not locked: RLIMIT_MEMLOCK is " + std::to_string(lim.rlim_cur / 1024) +
                " KiB and no CAP_IPC_LOCK (the loop may take page faults; ulimit -l unlimited, "
                "--cap-add IPC_LOCK, or --no-mlock to silence this)";
    return r;
  }
  if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0) {
    r.message = std::string("memory not locked: mlockall: ") + std::strerror(errno) + " (--no-mlock to silence this)";
    return r;
  }
  g_locked = true;
  r.locked = true;
  r.message = "memory locked (mlockall MCL_CURRENT|MCL_FUTURE): no page of the process is paged out or faulted in late";
  return r;
}

bool memory_locked() { return g_locked; }

void prefault_stack(std::size_t bytes) {
  // A variable-length buffer would do; a fixed 256 KiB chunk, touched page by page, is portable.
  constexpr std::size_t kChunk = 256 * 1024;
  volatile unsigned char buf[kChunk];
  for (std::size_t i = 0; i < std::min(bytes, kChunk); i += 4096) buf[i] = 0;
  buf[kChunk - 1] = 0;
  static_cast<void>(buf[0]);  // a read: the buffer is used (and -Wunused-but-set-variable quiet)
}

CpuLatencyTarget::CpuLatencyTarget(int target_us) {
  if (target_us < 0) return;
  fd_ = ::open("/dev/cpu_dma_latency", O_WRONLY | O_CLOEXEC);
  if (fd_ < 0) return;
  const std::int32_t value = target_us;  // the device takes a binary s32 [us]
  if (::write(fd_, &value, sizeof value) != static_cast<ssize_t>(sizeof value)) {
    ::close(fd_);
    fd_ = -1;
  }
}

CpuLatencyTarget::~CpuLatencyTarget() {
  if (fd_ >= 0) ::close(fd_);  // the kernel drops the request with the file
}

void set_cpu_latency_target_us(int target_us) { g_cpu_latency_target_us = target_us; }
int cpu_latency_target_us() { return g_cpu_latency_target_us; }

void set_rig_priority(int priority) { g_rig_priority = priority; }
int rig_priority() { return g_rig_priority; }

RigThreadResult enter_rig_thread(int priority) {
  RigThreadResult r;
  pthread_setname_np(pthread_self(), "hydroarm-rig");
  const int cpu = rig_cpu();
  if (cpu >= 0) {
    cpu_set_t set;
    CPU_ZERO(&set);
    CPU_SET(cpu, &set);
    if (pthread_setaffinity_np(pthread_self(), sizeof set, &set) == 0) r.cpu = cpu;
  }
  sched_param sp{};
  sp.sched_priority = priority;
  r.realtime_priority = pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp) == 0;
  prefault_stack(256 * 1024);
  return r;
}

std::chrono::steady_clock::time_point pacing_due(std::chrono::steady_clock::time_point wall_t0, double sim_t,
                                                 double sim_t0, double rtf) {
  using clock = std::chrono::steady_clock;
  // Rounded to the nearest clock tick (ns): 1 ms ticks stay exact multiples over a long run.
  const double ns = (sim_t - sim_t0) / rtf * 1e9;
  return wall_t0 + std::chrono::duration_cast<clock::duration>(std::chrono::nanoseconds(static_cast<long long>(ns + (ns >= 0 ? 0.5 : -0.5))));
}

timespec to_timespec(std::chrono::steady_clock::time_point t) {
  const auto ns = std::chrono::duration_cast<std::chrono::nanoseconds>(t.time_since_epoch()).count();
  timespec ts{};
  ts.tv_sec = static_cast<time_t>(ns / 1000000000LL);
  ts.tv_nsec = static_cast<long>(ns % 1000000000LL);
  return ts;
}

void sleep_until(std::chrono::steady_clock::time_point due) {
  const timespec ts = to_timespec(due);
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
  }
}

}  // namespace hydroarm::run::rt
