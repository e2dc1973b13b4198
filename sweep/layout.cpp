#include "sweep/layout.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <map>
#include <stdexcept>

#include "model/json_fields.hpp"
#include "tools/output_files.hpp"

namespace hydroarm::sweep {

using nlohmann::json;
using nlohmann::ordered_json;

namespace {

constexpr int kMinIndexDigits = 6;  // members/000042: sorted listings up to a million members

int index_digits(std::int64_t members) {
  int d = 1;
  for (std::int64_t n = members - 1; n >= 10; n /= 10) ++d;
  return std::max(d, kMinIndexDigits);
}

// A CSV field: quoted when it holds a comma, a quote or a line break (RFC 4180).
std::string csv_field(const std::string& s) {
  if (s.find_first_of(",\"\r\n") == std::string::npos) return s;
  std::string q = "\"";
  for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
  return q + "\"";
}

std::string csv_value(const json& v) {
  if (v.is_string()) return csv_field(v.get<std::string>());
  if (v.is_null()) return "";
  return csv_field(v.dump());
}

void flatten(const std::string& name, const json& v, std::vector<std::pair<std::string, double>>& out) {
  if (v.is_number()) {
    out.emplace_back(name, v.get<double>());
  } else if (v.is_object()) {
    for (auto it = v.begin(); it != v.end(); ++it) {
      // Histories have one entry per live change: their length differs from run to run.
      if (it.key().size() > 8 && it.key().compare(it.key().size() - 8, 8, "_history") == 0) continue;
      flatten(name.empty() ? it.key() : name + "." + it.key(), it.value(), out);
    }
  } else if (v.is_array()) {
    for (std::size_t k = 0; k < v.size(); ++k) flatten(name + "[" + std::to_string(k) + "]", v[k], out);
  }
}

void write_json_file(const fs::path& path, const ordered_json& j) {
  tools::AtomicFile f(path);
  f.write(j.dump(2) + "\n");
  f.commit();
}

}  // namespace

fs::path member_dir(const fs::path& dir, const SweepSpec& s, std::int64_t i) {
  char name[32];
  std::snprintf(name, sizeof name, "%0*lld", index_digits(s.members), static_cast<long long>(i));
  return dir / "members" / name;
}

void prepare_dir(const fs::path& dir, const SweepSpec& s) {
  std::error_code ec;
  fs::create_directories(dir / "members", ec);
  if (ec) throw std::runtime_error(dir.string() + ": cannot create the sweep directory: " + ec.message());
  const fs::path spec = dir / "sweep.json";
  if (fs::exists(spec)) {
    const SweepSpec there = load_dir_spec(dir);
    if (sweep_id(there) != sweep_id(s))
      throw std::runtime_error(dir.string() + " holds sweep " + sweep_id(there) + " (" + there.name + "), not this spec's " + sweep_id(s) +
                               "; give another --out (a sweep directory is one sweep, so that resuming is safe)");
    return;
  }
  write_json_file(spec, to_json(s));
}

SweepSpec load_dir_spec(const fs::path& dir, bool validate_members) {
  const fs::path spec = dir / "sweep.json";
  if (!fs::exists(spec)) throw std::runtime_error(dir.string() + " is not a sweep directory (no sweep.json)");
  return load_sweep_file(spec.string(), validate_members);
}

MemberLock::MemberLock(const fs::path& dir, const SweepSpec& s, std::int64_t i) {
  const fs::path mdir = member_dir(dir, s, i);
  std::error_code ec;
  fs::create_directories(mdir, ec);
  if (ec) throw std::runtime_error(mdir.string() + ": cannot create: " + ec.message());
  const fs::path p = mdir / ".lock";
  fd_ = ::open(p.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd_ < 0) throw std::runtime_error(p.string() + ": cannot open: " + std::strerror(errno));
  if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    const int e = errno;
    ::close(fd_);
    fd_ = -1;
    if (e != EWOULDBLOCK) throw std::runtime_error(p.string() + ": cannot lock: " + std::strerror(e));
  }
}

MemberLock::~MemberLock() {
  if (fd_ >= 0) ::close(fd_);  // closing releases the flock
}

bool member_running(const fs::path& dir, const SweepSpec& s, std::int64_t i) {
  const fs::path p = member_dir(dir, s, i) / ".lock";
  const int fd = ::open(p.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return false;  // never started here
  const bool held = ::flock(fd, LOCK_SH | LOCK_NB) != 0 && errno == EWOULDBLOCK;
  ::close(fd);
  return held;
}

ordered_json to_json(const MemberResult& r) {
  ordered_json j = {{"index", r.index}, {"status", r.status}, {"error", r.error}, {"started_at", r.started_at},
                    {"finished_at", r.finished_at}, {"wall_s", r.wall_s}, {"host", r.host}, {"sample_every", r.sample_every}};
  if (!r.slurm_job_id.empty()) j["slurm_job_id"] = r.slurm_job_id;
  return j;
}

std::optional<MemberResult> read_member_result(const fs::path& dir, const SweepSpec& s, std::int64_t i) {
  const fs::path p = member_dir(dir, s, i) / "result.json";
  std::ifstream f(p);
  if (!f) return std::nullopt;
  MemberResult r;
  r.index = i;
  try {
    const json j = json::parse(f);
    r.status = j.at("status").get<std::string>();
    r.error = j.value("error", "");
    r.started_at = j.value("started_at", "");
    r.finished_at = j.value("finished_at", "");
    r.wall_s = j.value("wall_s", 0.0);
    r.host = j.value("host", "");
    r.slurm_job_id = j.value("slurm_job_id", "");
    r.sample_every = j.value("sample_every", 0);
    if (j.value("index", static_cast<std::int64_t>(-1)) != i) throw std::runtime_error("its index is not " + std::to_string(i));
  } catch (const std::exception& x) {
    r.status = "error";
    r.error = p.string() + " does not parse: " + x.what();
  }
  return r;
}

std::vector<std::pair<std::string, double>> summary_figures(const json& summary) {
  std::vector<std::pair<std::string, double>> out;
  flatten("", summary, out);
  return out;
}

namespace {
json read_summary(const fs::path& dir, const SweepSpec& s, std::int64_t i) {
  std::ifstream f(member_dir(dir, s, i) / "summary.json");
  try {
    return json::parse(f);
  } catch (const std::exception&) {
    return nullptr;  // a done member always has one; a damaged file leaves its figures empty
  }
}
std::string number_text(double v) { return json(v).dump(); }  // the shortest text that reads back the same
// One more CSV cell (appending, not operator+: GCC 12 -Wrestrict false positive, PR105329).
void cell(std::string& line, const std::string& v) {
  line += ',';
  line += v;
}
}  // namespace

std::int64_t write_table(const fs::path& dir, const SweepSpec& s) {
  // Two passes over the files (memory stays one row for any number of members): the figure
  // columns are the first done member's, then one row per member.
  std::vector<std::string> figures;
  for (std::int64_t i = 0; i < s.members && figures.empty(); ++i) {
    const auto r = read_member_result(dir, s, i);
    if (r && r->done())
      for (const auto& [name, v] : summary_figures(read_summary(dir, s, i))) figures.push_back(name);
  }
  tools::AtomicFile f(dir / "sweep.csv");
  std::string line = "index";
  for (const Axis& a : s.axes) cell(line, csv_field(a.field));
  line += ",status,error,wall_s";
  for (const auto& name : figures) cell(line, csv_field(name));
  f.write(line + "\n");
  std::map<std::string, double> values;
  for (std::int64_t i = 0; i < s.members; ++i) {
    const auto r = read_member_result(dir, s, i);
    line = std::to_string(i);
    const ordered_json axes = member_axes(s, i);
    for (auto it = axes.begin(); it != axes.end(); ++it) cell(line, csv_value(it.value()));
    cell(line, r ? r->status : std::string("not_run"));
    cell(line, csv_field(r ? r->error : std::string()));
    cell(line, r ? number_text(r->wall_s) : std::string());
    values.clear();
    if (r && r->done())
      for (const auto& [name, v] : summary_figures(read_summary(dir, s, i))) values[name] = v;
    for (const auto& name : figures) {
      const auto it = values.find(name);
      cell(line, it == values.end() ? std::string() : number_text(it->second));
    }
    f.write(line + "\n");
  }
  f.commit();
  return s.members;
}

}  // namespace hydroarm::sweep
