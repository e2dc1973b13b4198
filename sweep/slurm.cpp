#include "sweep/slurm.hpp"

#include <fcntl.h>
#include <poll.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cstring>
#include <fstream>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string_view>
#include <utility>

#include "db/run_store.hpp"
#include "tools/output_files.hpp"

extern char** environ;

namespace hydroarm::sweep {

namespace {

// Slurm's default MaxArraySize (slurm.conf(5)): used when `scontrol show config` cannot say.
constexpr std::int64_t kDefaultMaxArraySize = 1001;
// How many lines of a failed task's log the status shows: enough for an error message and its
// context, short enough for a table.
constexpr std::size_t kLogTailLines = 5;
// Bytes per read() of a child's pipe: one page; Slurm's commands print a few lines.
constexpr std::size_t kReadChunk = 4096;

// ---- running Slurm's commands: fork/exec with argv, never a shell --------------------------

class Fd {
 public:
  explicit Fd(int fd = -1) : fd_(fd) {}
  ~Fd() { reset(); }
  Fd(Fd&& o) noexcept : fd_(std::exchange(o.fd_, -1)) {}
  Fd& operator=(Fd&& o) noexcept {
    if (this != &o) {
      reset();
      fd_ = std::exchange(o.fd_, -1);
    }
    return *this;
  }
  int get() const { return fd_; }
  void reset() {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
  }

 private:
  int fd_;
};

struct Pipe {
  Fd read, write;
};

Pipe make_pipe() {
  int fds[2];
  if (::pipe2(fds, O_CLOEXEC) != 0) throw std::runtime_error(std::string("pipe: ") + std::strerror(errno));
  Pipe p;
  p.read = Fd(fds[0]);
  p.write = Fd(fds[1]);
  return p;
}

class SpawnActions {
 public:
  SpawnActions() { posix_spawn_file_actions_init(&a_); }
  ~SpawnActions() { posix_spawn_file_actions_destroy(&a_); }
  SpawnActions(const SpawnActions&) = delete;
  SpawnActions& operator=(const SpawnActions&) = delete;
  posix_spawn_file_actions_t* get() { return &a_; }

 private:
  posix_spawn_file_actions_t a_;
};

struct CommandResult {
  bool started = false;  // false: the program could not be run (spawn_error says why)
  std::string spawn_error;
  int exit_code = -1;    // -1: killed by a signal
  std::string out, err;
  bool ok() const { return started && exit_code == 0; }
};

// Reads both pipes until both close (poll: a child filling one pipe cannot block on the other).
void drain(Fd& out_fd, Fd& err_fd, std::string& out, std::string& err) {
  std::array<char, kReadChunk> buf{};
  while (out_fd.get() >= 0 || err_fd.get() >= 0) {
    std::array<pollfd, 2> pfd{pollfd{out_fd.get(), POLLIN, 0}, pollfd{err_fd.get(), POLLIN, 0}};
    if (::poll(pfd.data(), pfd.size(), -1) < 0) {
      if (errno == EINTR) continue;
      throw std::runtime_error(std::string("poll: ") + std::strerror(errno));
    }
    for (int k = 0; k < 2; ++k) {
      if (pfd[k].fd < 0 || !(pfd[k].revents & (POLLIN | POLLHUP | POLLERR))) continue;
      Fd& fd = k == 0 ? out_fd : err_fd;
      const ssize_t n = ::read(fd.get(), buf.data(), buf.size());
      if (n > 0) (k == 0 ? out : err).append(buf.data(), static_cast<std::size_t>(n));
      else if (n == 0 || errno != EINTR) fd.reset();
    }
  }
}

CommandResult run_command(const std::vector<std::string>& argv) {
  CommandResult r;
  Pipe out = make_pipe(), err = make_pipe();
  SpawnActions actions;
  posix_spawn_file_actions_adddup2(actions.get(), out.write.get(), STDOUT_FILENO);
  posix_spawn_file_actions_adddup2(actions.get(), err.write.get(), STDERR_FILENO);
  posix_spawn_file_actions_addopen(actions.get(), STDIN_FILENO, "/dev/null", O_RDONLY, 0);
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  pid_t pid = 0;
  const int rc = ::posix_spawnp(&pid, args[0], actions.get(), nullptr, args.data(), environ);
  out.write.reset();
  err.write.reset();
  if (rc != 0) {
    r.spawn_error = argv[0] + ": " + std::strerror(rc);
    return r;
  }
  r.started = true;
  drain(out.read, err.read, r.out, r.err);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

std::string trim(std::string_view s) {
  const auto b = s.find_first_not_of(" \t\r\n");
  if (b == std::string_view::npos) return "";
  return std::string(s.substr(b, s.find_last_not_of(" \t\r\n") - b + 1));
}

// What a failed command said, for an error message or a note.
std::string command_failure(const std::string& what, const CommandResult& r) {
  if (!r.started) return what + " could not run (" + r.spawn_error + ")";
  const std::string why = trim(r.err.empty() ? r.out : r.err);
  return what + " failed (exit " + std::to_string(r.exit_code) + (why.empty() ? "" : ": " + why) + ")";
}

std::vector<std::string> lines_of(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);)
    if (!trim(line).empty()) lines.push_back(trim(line));
  return lines;
}

// ---- the script and its arguments -----------------------------------------------------------

// Single quotes keep every byte literal in bash; a ' inside is closed, escaped and reopened.
std::string shell_quote(std::string_view s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

// A job name Slurm and the shell print as they are: letters, digits, _ . - (others become _).
std::string job_name(const std::string& sweep_name) {
  std::string n = "hydroarm-";
  for (char c : sweep_name) n += (std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '.' || c == '-') ? c : '_';
  return n;
}

// #SBATCH lines are read by sbatch, not the shell: a value there must not hold a newline (the
// next line would be shell code) nor anything outside what Slurm's own syntax uses.
void check_option(const std::string& option, const std::string& value, std::string_view allowed) {
  for (char c : value)
    if (!std::isalnum(static_cast<unsigned char>(c)) && allowed.find(c) == std::string_view::npos)
      throw std::invalid_argument("--" + option + " '" + value + "': only letters, digits and " + std::string(allowed) +
                                  " are allowed");
}

// A path in an #SBATCH line: sbatch splits at whitespace and Slurm expands % in --output.
std::string sbatch_path(const fs::path& p) {
  std::string s;
  for (char c : p.string()) {
    if (std::isspace(static_cast<unsigned char>(c)) || c == '"' || c == '\'' || c == '\\')
      throw std::invalid_argument(p.string() + ": a sweep directory for Slurm must not contain whitespace, quotes or backslashes");
    s += c == '%' ? std::string("%%") : std::string(1, c);
  }
  return s;
}

}  // namespace

std::string compress_ranges(const std::vector<std::int64_t>& sorted) {
  std::string s;
  for (std::size_t i = 0; i < sorted.size();) {
    std::size_t j = i;
    while (j + 1 < sorted.size() && sorted[j + 1] == sorted[j] + 1) ++j;
    if (!s.empty()) s += ',';
    s += std::to_string(sorted[i]);
    if (j > i) {
      s += '-';  // appended apart: GCC 12 warns (-Wrestrict, a false positive) on "-" + to_string
      s += std::to_string(sorted[j]);
    }
    i = j + 1;
  }
  return s;
}

std::vector<std::int64_t> expand_ranges(std::string_view s) {
  std::vector<std::int64_t> v;
  s = s.substr(0, s.find('%'));
  auto number = [&](std::string_view t) {
    std::int64_t x = 0;
    const auto r = std::from_chars(t.data(), t.data() + t.size(), x);
    if (r.ec != std::errc{} || r.ptr != t.data() + t.size())
      throw std::runtime_error("array index list '" + std::string(s) + "': '" + std::string(t) + "' is not an index");
    return x;
  };
  while (!s.empty()) {
    const auto comma = s.find(',');
    const std::string_view item = s.substr(0, comma);
    const auto dash = item.find('-');
    const std::int64_t a = number(item.substr(0, dash));
    const std::int64_t b = dash == std::string_view::npos ? a : number(item.substr(dash + 1));
    for (std::int64_t x = a; x <= b; ++x) v.push_back(x);
    s = comma == std::string_view::npos ? std::string_view{} : s.substr(comma + 1);
  }
  return v;
}

namespace {

std::int64_t max_array_size() {
  const CommandResult r = run_command({"scontrol", "show", "config"});
  if (!r.ok()) return kDefaultMaxArraySize;
  for (const auto& line : lines_of(r.out)) {
    if (line.rfind("MaxArraySize", 0) != 0) continue;
    const auto eq = line.find('=');
    std::int64_t n = 0;
    const std::string v = eq == std::string::npos ? "" : trim(line.substr(eq + 1));
    if (std::from_chars(v.data(), v.data() + v.size(), n).ec == std::errc{} && n > 0) return n;
  }
  return kDefaultMaxArraySize;
}

std::string throttle(const SlurmOptions& o) { return o.max_parallel > 0 ? "%" + std::to_string(o.max_parallel) : ""; }

std::string sbatch_script(const fs::path& dir, const SweepSpec& s, const SlurmOptions& o, const std::string& first_array) {
  std::ostringstream sh;
  sh << "#!/bin/bash\n"
     << "# hydroarm sweep " << sweep_id(s) << ": array task k runs member OFFSET + k, OFFSET this\n"
     << "# script's argument (0 if none). hydroarm-sim sweep --slurm submits it once per block of\n"
     << "# MaxArraySize members: sbatch --array=LIST[%K] sweep.sbatch OFFSET (--array overrides the line below).\n"
     << "#SBATCH --job-name=" << job_name(s.name) << "\n"
     << "#SBATCH --array=" << first_array << throttle(o) << "\n"
     << "#SBATCH --output=" << sbatch_path(dir / "slurm" / "logs") << "/%A_%a.out\n"
     << "#SBATCH --ntasks=1\n"
     << "#SBATCH --cpus-per-task=1\n";
  if (!o.partition.empty()) sh << "#SBATCH --partition=" << o.partition << "\n";
  if (!o.time_limit.empty()) sh << "#SBATCH --time=" << o.time_limit << "\n";
  sh << "set -eu\n"
     << "task=${SLURM_ARRAY_TASK_ID:?this script is a Slurm array job: submit it with sbatch --array}\n"
     << "offset=${1:-0}\n"
     << "exec " << shell_quote(o.sim_executable) << " sweep --spec " << shell_quote((dir / "sweep.json").string())
     << " --out " << shell_quote(dir.string()) << " --index \"$((task + offset))\"\n";
  return sh.str();
}

void write_file(const fs::path& p, const std::string& text) {
  tools::AtomicFile f(p);
  f.write(text);
  f.commit();
}

fs::path jobs_path(const fs::path& dir) { return dir / "slurm" / "jobs.json"; }

nlohmann::ordered_json read_jobs(const fs::path& dir) {
  std::ifstream in(jobs_path(dir));
  if (!in) return nlohmann::ordered_json::array();
  try {
    auto j = nlohmann::ordered_json::parse(in);
    if (!j.is_array()) throw std::runtime_error("not a JSON array");
    return j;
  } catch (const std::exception& e) {
    throw std::runtime_error(jobs_path(dir).string() + ": " + e.what());
  }
}

// One sbatch call; returns the job id (--parsable prints "jobid[;cluster]"). The offset is the
// script's argument, not --export=ALL,VAR=offset: with a variable named in --export, Slurm 22.05
// started each task 1.7-2.1 s later (measured on the test's cluster; --export=ALL alone, an
// argument or an inherited variable: 0.01-0.05 s), and an argument does not depend on the
// cluster's export policy (SBATCH_EXPORT=NONE).
std::string sbatch(const fs::path& script, std::int64_t offset, const std::string& array) {
  const CommandResult r = run_command({"sbatch", "--parsable", "--array=" + array, script.string(), std::to_string(offset)});
  if (!r.ok()) throw std::runtime_error(command_failure("sbatch --array=" + array + " " + script.string() + " " + std::to_string(offset), r));
  const auto lines = lines_of(r.out);
  const std::string id = lines.empty() ? "" : lines.back().substr(0, lines.back().find(';'));
  if (id.empty() || !std::all_of(id.begin(), id.end(), [](char c) { return std::isdigit(static_cast<unsigned char>(c)); }))
    throw std::runtime_error("sbatch printed no job id: '" + trim(r.out) + "'");
  return id;
}

std::vector<std::int64_t> members_to_submit(const fs::path& dir, const SweepSpec& s, const SlurmOptions& o) {
  std::set<std::int64_t> chosen;
  if (!o.indices.empty()) {
    for (const auto i : o.indices) {
      if (i < 0 || i >= s.members)
        throw std::invalid_argument("member index " + std::to_string(i) + " is out of range (the sweep has " +
                                    std::to_string(s.members) + " members: 0.." + std::to_string(s.members - 1) + ")");
      chosen.insert(i);
    }
    return {chosen.begin(), chosen.end()};
  }
  // Not done, and not queued or running in an earlier submission (that would run it twice).
  const SweepStatus st = sweep_status(dir, s);
  for (const auto& m : st.members)
    if (m.state != "running" && m.state != "pending") chosen.insert(m.index);
  return {chosen.begin(), chosen.end()};
}

}  // namespace

void check_slurm_options(const SlurmOptions& o) {
  if (o.sim_executable.empty() || !fs::path(o.sim_executable).is_absolute())
    throw std::invalid_argument("the hydroarm-sim executable for Slurm must be an absolute path (got '" + o.sim_executable + "')");
  check_option("partition", o.partition, "_.,-");
  check_option("time", o.time_limit, ":-");
  if (o.max_parallel < 0) throw std::invalid_argument("--max-parallel " + std::to_string(o.max_parallel) + ": must be >= 0");
}

SlurmSubmission submit_slurm(const fs::path& dir_in, const SweepSpec& s, const SlurmOptions& o) {
  check_slurm_options(o);
  const fs::path dir = fs::absolute(dir_in).lexically_normal();

  SlurmSubmission sub;
  sub.indices = members_to_submit(dir, s, o);
  if (sub.indices.empty()) return sub;

  // Task ids must stay below MaxArraySize: block b holds members [b*size, (b+1)*size) as task
  // ids 0..size-1 and the script's argument OFFSET = b*size.
  const std::int64_t size = max_array_size();
  std::map<std::int64_t, std::vector<std::int64_t>> blocks;
  for (const auto i : sub.indices) blocks[i / size].push_back(i % size);

  std::error_code ec;
  fs::create_directories(dir / "slurm" / "logs", ec);
  if (ec) throw std::runtime_error((dir / "slurm" / "logs").string() + ": cannot create directory: " + ec.message());
  const fs::path script = dir / "slurm" / "sweep.sbatch";
  write_file(script, sbatch_script(dir, s, o, compress_ranges(blocks.begin()->second)));

  auto jobs = read_jobs(dir);
  // jobs.json is written after each sbatch: a later failure keeps the arrays already queued known.
  for (const auto& [block, tasks] : blocks) {
    const std::int64_t offset = block * size;
    const std::string array = compress_ranges(tasks);
    const std::string id = sbatch(script, offset, array + throttle(o));
    std::vector<std::int64_t> members;
    for (const auto t : tasks) members.push_back(t + offset);
    jobs.push_back({{"job_id", id}, {"offset", offset}, {"indices", compress_ranges(members)}, {"submitted_at", db::utc_now_iso8601()}});
    write_file(jobs_path(dir), jobs.dump(2) + "\n");
    sub.job_ids.push_back(id);
  }
  return sub;
}

namespace {

// A Slurm state as the sweep status counts it.
bool is_pending(const std::string& st) { return st == "PENDING" || st == "CONFIGURING" || st == "REQUEUED" || st == "RESIZING" || st == "SUSPENDED"; }
bool is_running(const std::string& st) { return st == "RUNNING" || st == "COMPLETING" || st == "STAGE_OUT" || st == "SIGNALING"; }
bool is_failure(const std::string& st) {
  static const std::set<std::string> failed{"FAILED", "TIMEOUT", "CANCELLED", "OUT_OF_MEMORY", "NODE_FAIL", "BOOT_FAIL", "DEADLINE", "PREEMPTED", "REVOKED"};
  return failed.count(st.substr(0, st.find(' '))) > 0;  // sacct prints "CANCELLED by 0"
}

struct TaskState {
  std::string state;      // Slurm's
  std::string exit_code;  // "X:S" as sacct prints it; empty if unknown
};
using TaskStates = std::map<std::string, TaskState>;  // "JOBID_TASK"

std::string join(const std::vector<std::string>& v, const std::string& sep) {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : sep) + x;
  return s;
}

// squeue lists the tasks slurmctld still knows: queued and running ones, and with --states=all
// ended ones for MinJobAge (300 s by default). Returns false (and a note) if it cannot answer.
bool query_squeue(const std::vector<std::string>& ids, TaskStates& tasks, std::string& note) {
  // --Format pads each field to its width (wider than any id, state or wait status) and the
  // values hold no spaces, so a line splits at whitespace; %i|%T has no exit code.
  const CommandResult r = run_command({"squeue", "--noheader", "--array", "--states=all", "--jobs=" + join(ids, ","),
                                       "--Format=JobArrayID:64,State:24,exit_code:12"});
  if (!r.ok()) {
    // Every id has left slurmctld's memory: nothing is queued or running.
    if (r.started && r.err.find("Invalid job id") != std::string::npos) return true;
    note = command_failure("squeue", r);
    return false;
  }
  for (const auto& line : lines_of(r.out)) {
    std::istringstream in(line);
    std::string id, state, raw;
    in >> id >> state >> raw;
    if (id.find('[') != std::string::npos) continue;  // a pending remainder; -r lists its tasks
    TaskState t{state, ""};
    int status = 0;
    if (std::from_chars(raw.data(), raw.data() + raw.size(), status).ec == std::errc{})
      t.exit_code = std::to_string(WEXITSTATUS(status)) + ":" + std::to_string(WTERMSIG(status));  // a wait status
    tasks[id] = t;
  }
  return true;
}

// sacct needs accounting storage (slurmdbd); without it, it fails and squeue plus the files answer.
void query_sacct(const std::vector<std::string>& ids, TaskStates& tasks, std::string& note) {
  const CommandResult r = run_command({"sacct", "--noheader", "--parsable2", "--allocations", "--jobs=" + join(ids, ","),
                                       "--format=JobID,State,ExitCode"});
  if (!r.ok()) {
    note = command_failure("sacct", r) + "; ended tasks are known from squeue (while slurmctld keeps them) and the members' files";
    return;
  }
  for (const auto& line : lines_of(r.out)) {
    const auto a = line.find('|'), b = line.find('|', a + 1);
    if (a == std::string::npos || b == std::string::npos) continue;
    const std::string id = line.substr(0, a);
    if (id.find('[') != std::string::npos || id.find('_') == std::string::npos) continue;
    auto& t = tasks[id];
    if (t.state.empty() || (!is_pending(t.state) && !is_running(t.state))) t = {line.substr(a + 1, b - a - 1), line.substr(b + 1)};
  }
}

std::string log_tail(const fs::path& log) {
  std::ifstream in(log);
  if (!in) return "";
  std::vector<std::string> lines;
  for (std::string line; std::getline(in, line);) {
    lines.push_back(line);
    if (lines.size() > kLogTailLines) lines.erase(lines.begin());
  }
  return join(lines, "\n");
}

// The latest submission of each member: its array job id and task id.
struct Submitted {
  std::string job_id;
  std::int64_t task = 0;
};

std::map<std::int64_t, Submitted> latest_submissions(const nlohmann::ordered_json& jobs, std::vector<std::string>& ids) {
  std::map<std::int64_t, Submitted> latest;
  for (const auto& j : jobs) {
    const std::string id = j.at("job_id").get<std::string>();
    const std::int64_t offset = j.value("offset", std::int64_t{0});
    ids.push_back(id);
    for (const auto i : expand_ranges(j.at("indices").get<std::string>())) latest[i] = {id, i - offset};
  }
  return latest;
}

void count(SweepStatus& st, const std::string& state) {
  if (state == "done") ++st.done;
  else if (state == "failed") ++st.failed;
  else if (state == "running") ++st.running;
  else if (state == "pending") ++st.pending;
  else ++st.not_run;
}

}  // namespace

SweepStatus sweep_status(const fs::path& dir_in, const SweepSpec& s, const std::vector<bool>* known_done) {
  const fs::path dir = fs::absolute(dir_in).lexically_normal();
  SweepStatus st;
  st.total = s.members;
  std::map<std::int64_t, Submitted> latest;
  try {
    latest = latest_submissions(read_jobs(dir), st.job_ids);
  } catch (const std::exception& e) {
    st.slurm_note = std::string("jobs.json unreadable: ") + e.what();
  }

  TaskStates tasks;
  bool squeue_ok = false;
  if (!st.job_ids.empty()) {
    std::string squeue_note, sacct_note;
    squeue_ok = query_squeue(st.job_ids, tasks, squeue_note);
    query_sacct(st.job_ids, tasks, sacct_note);
    st.slurm_note = join([&] {
      std::vector<std::string> v;
      for (const auto* n : {&st.slurm_note, &squeue_note, &sacct_note})
        if (!n->empty()) v.push_back(*n);
      return v;
    }(), "; ");
  }

  for (std::int64_t i = 0; i < s.members; ++i) {
    if (known_done && static_cast<std::size_t>(i) < known_done->size() && (*known_done)[static_cast<std::size_t>(i)]) {
      count(st, "done");
      continue;
    }
    const auto result = read_member_result(dir, s, i);
    if (result && result->done()) {
      count(st, "done");
      continue;
    }
    MemberState m;
    m.index = i;
    m.state = "not_run";
    const auto sub = latest.find(i);
    if (sub != latest.end()) {
      m.slurm_job_id = sub->second.job_id + "_" + std::to_string(sub->second.task);
      const auto t = tasks.find(m.slurm_job_id);
      const fs::path log = dir / "slurm" / "logs" / (m.slurm_job_id + ".out");
      const std::string tail = log_tail(log);
      if (t != tasks.end() && is_pending(t->second.state)) m.state = "pending";
      else if (t != tasks.end() && is_running(t->second.state)) m.state = "running";
      else if (result && (result->slurm_job_id == m.slurm_job_id || t == tasks.end() || !is_failure(t->second.state))) {
        m.state = "failed";  // the member's own words (this attempt's, or no Slurm failure to show)
        m.error = result->error;
      } else if (t != tasks.end() && is_failure(t->second.state)) {
        m.state = "failed";
        m.error = "Slurm: " + t->second.state + " exit " + t->second.exit_code + (tail.empty() ? "" : "\n" + tail);
      } else if (t != tasks.end() || squeue_ok) {  // ended (or forgotten by slurmctld) with no result
        m.state = "failed";
        m.error = "ended without a result (see log " + log.string() + ")" + (tail.empty() ? "" : "\n" + tail);
      }
    } else if (result) {
      m.state = "failed";
      m.error = result->error;
    }
    if (m.state != "running" && member_running(dir, s, i)) {  // a local pool in another process holds it
      m.state = "running";
      m.error.clear();
    }
    count(st, m.state);
    st.members.push_back(std::move(m));
  }
  return st;
}

nlohmann::ordered_json to_json(const SweepStatus& st) {
  nlohmann::ordered_json j{{"total", st.total},     {"done", st.done},       {"failed", st.failed},
                           {"running", st.running}, {"pending", st.pending}, {"not_run", st.not_run}};
  auto members = nlohmann::ordered_json::array();
  for (const auto& m : st.members) {
    nlohmann::ordered_json e{{"index", m.index}, {"state", m.state}};
    if (!m.error.empty()) e["error"] = m.error;
    if (!m.slurm_job_id.empty()) e["slurm_job_id"] = m.slurm_job_id;
    members.push_back(std::move(e));
  }
  j["members"] = std::move(members);
  j["job_ids"] = st.job_ids;
  if (!st.slurm_note.empty()) j["slurm_note"] = st.slurm_note;
  return j;
}

}  // namespace hydroarm::sweep
