// hydroarm-sim: the batch simulator.
//   hydroarm-sim params                       print the effective default plant parameters (JSON)
//   hydroarm-sim openloop --valves U.csv --duration T --out DIR [--params P.json]
//                         [--payload-kg M] [--q0 a,b,c]
//   hydroarm-sim run --config E.json --out DIR      one closed-loop experiment
//   hydroarm-sim health run|expand|report ...       seeded degradation scenarios, the health report
//                                                   (tools/health_cmd.hpp)
//   hydroarm-sim sweep --spec S.json --out DIR [--jobs N | --index I | --slurm ...]
//   hydroarm-sim sweep status DIR [--json]           a parameter study (sweep/)
//   hydroarm-sim import DIR --db PATH                a sweep's done members into a run store
// Exit codes: 0 ok, 1 bad input or failure (message on stderr), 130 interrupted.

#include <atomic>
#include <csignal>
#include <filesystem>
#include <cstdio>
#include <iostream>
#include <limits>
#include <unistd.h>
#include <sstream>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "model/json_fields.hpp"
#include "model/params.hpp"
#include "tools/health_cmd.hpp"
#include "tools/openloop.hpp"
#include "tools/run_experiment.hpp"
#include "sweep/import.hpp"
#include "sweep/local_pool.hpp"
#include "sweep/slurm.hpp"

namespace {

std::atomic<bool> g_stop{false};
extern "C" void on_signal(int) { g_stop.store(true); }

hydroarm::model::Vec3 parse_q0(const std::string& s) {
  std::stringstream ss(s);
  std::string cell;
  hydroarm::model::Vec3 q;
  int n = 0;
  while (std::getline(ss, cell, ',')) {
    if (n >= 3) break;
    std::size_t used = 0;
    try {
      q[n] = std::stod(cell, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used == 0 || used != cell.size())
      throw std::invalid_argument("--q0 = \"" + s + "\": \"" + cell + "\" is not a number (expected a,b,c in rad)");
    ++n;
  }
  if (n != 3 || std::getline(ss, cell))
    throw std::invalid_argument("--q0 = \"" + s + "\" must be three comma-separated angles a,b,c in rad");
  return q;
}

// "3,7,9-12" -> {3, 7, 9, 10, 11, 12}
std::vector<std::int64_t> parse_indices(const std::string& text) {
  std::vector<std::int64_t> out;
  std::stringstream ss(text);
  std::string part;
  constexpr std::int64_t kMaxListed = hydroarm::sweep::kMaxMembers;
  while (std::getline(ss, part, ',')) {
    const auto dash = part.find('-');
    std::int64_t a = 0, b = 0;
    std::size_t used_a = 0, used_b = 0;
    try {
      a = std::stoll(part.substr(0, dash), &used_a);
      b = dash == std::string::npos ? a : std::stoll(part.substr(dash + 1), &used_b);
    } catch (const std::exception&) {
      used_a = 0;
    }
    const bool whole = used_a == (dash == std::string::npos ? part.size() : dash) && (dash == std::string::npos || used_b == part.size() - dash - 1);
    if (!whole || a < 0 || b < a || b - a >= kMaxListed || static_cast<std::int64_t>(out.size()) + (b - a) >= kMaxListed)
      throw std::invalid_argument("--only = \"" + text + "\": \"" + part + "\" is not an index or a range a-b of member indices");
    for (std::int64_t i = a; i <= b; ++i) out.push_back(i);
  }
  return out;
}

// One line: "sweep NAME: 420/1000 done, 2 failed, ETA 3m12s" on a terminal (\r, no newline).
void print_progress(const std::string& name, const hydroarm::sweep::Progress& p) {
  constexpr int kBarWidth = 30;
  const double f = p.total > 0 ? static_cast<double>(p.done + p.failed) / static_cast<double>(p.total) : 1.0;
  const int filled = static_cast<int>(f * kBarWidth);
  std::string bar = std::string(static_cast<std::size_t>(filled), '#') + std::string(static_cast<std::size_t>(kBarWidth - filled), '.');
  char eta[32] = "--";
  if (p.eta_s >= 0) std::snprintf(eta, sizeof eta, "%dm%02ds", static_cast<int>(p.eta_s) / 60, static_cast<int>(p.eta_s) % 60);
  std::fprintf(stderr, "\rsweep %s [%s] %lld/%lld done, %lld failed, ETA %s   ", name.c_str(), bar.c_str(),
               static_cast<long long>(p.done), static_cast<long long>(p.total), static_cast<long long>(p.failed), eta);
  std::fflush(stderr);
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"hydroarm-sim: batch simulator of the 3-DOF electro-hydraulic arm"};
  app.require_subcommand(1);

  auto* params_cmd = app.add_subcommand("params", "Print the effective default plant parameters as JSON");

  hydroarm::tools::OpenLoopOptions ol;
  std::string q0_text = "0,0.3,-1.2";
  auto* openloop = app.add_subcommand("openloop", "Apply a valve-command profile; write DIR/samples.csv at 1 kHz");
  openloop->add_option("--valves", ol.valves_csv, "CSV with header t_s,u1,u2,u3 (held between rows)")->required();
  openloop->add_option("--duration", ol.duration_s, "Simulated time [s], (0, 3600]")->required();
  openloop->add_option("--out", ol.out_dir, "Output directory (created if missing)")->required();
  openloop->add_option("--params", ol.params_json, "Plant parameter file (default: the shipped one)");
  openloop->add_option("--payload-kg", ol.payload_kg, "Payload at the tip [kg]")->capture_default_str();
  openloop->add_option("--q0", q0_text, "Initial joint angles a,b,c [rad]")->capture_default_str();

  hydroarm::tools::RunOptions ro;
  auto* run = app.add_subcommand("run", "Run one closed-loop experiment; write DIR/samples.csv and DIR/summary.json");
  run->add_option("--config", ro.config_json, "Experiment file (see experiments/)")->required();
  run->add_option("--out", ro.out_dir, "Output directory (created if missing)")->required();
  run->add_option("--samples-format", ro.samples_format, "csv: DIR/samples.csv (text); npy: DIR/samples.npy (binary NumPy structured array, exact, ~10x cheaper to write)")
      ->check(CLI::IsMember({"csv", "npy"}))
      ->capture_default_str();
  run->add_option("--mcap", ro.mcap_file, "Also write the run as MCAP to FILE (the samples of samples.csv, events, config and summary)");

  auto* health = app.add_subcommand("health", "Seeded degradation scenarios and the health report (experiments/health/)");
  health->require_subcommand(1);
  hydroarm::tools::HealthRunOptions hr;
  auto* health_run = health->add_subcommand("run", "Run every run of a scenario into a run store (a local pool)");
  health_run->add_option("--scenario", hr.scenario, "Scenario file (experiments/health/*.json)")->required();
  health_run->add_option("--db", hr.db, "SQLite run store (created if missing; the server's --db)")->required();
  health_run->add_option("--jobs", hr.jobs, "Parallel runs (default: the cores)")->check(CLI::Range(0, 256));
  health_run->add_option("--store-every", hr.store_every, "Store every N-th sample of each run")
      ->capture_default_str()->check(CLI::Range(1, 1000000));
  std::string expand_scenario, expand_out;
  auto* health_expand = health->add_subcommand("expand", "Write a scenario's runs as experiment files");
  health_expand->add_option("--scenario", expand_scenario, "Scenario file")->required();
  health_expand->add_option("--out", expand_out, "Output directory (run_0001.json, ...)")->required();
  std::string report_db, report_series;
  std::int64_t report_upto = 0;
  auto* health_report = health->add_subcommand("report", "Print the health report of a run store (GET /api/health-report)");
  health_report->add_option("--db", report_db, "SQLite run store")->required();
  health_report->add_option("--series", report_series, "Only this series (its key)");
  health_report->add_option("--upto-run", report_upto, "Only runs with id <= this (the report as it was then)")
      ->check(CLI::Range(static_cast<std::int64_t>(0), std::numeric_limits<std::int64_t>::max()));

  std::string sweep_spec, sweep_out, sweep_only, slurm_partition, slurm_time;
  int sweep_jobs = 0, slurm_max_parallel = 0;
  std::int64_t sweep_index = -1;
  bool sweep_slurm = false;
  auto* sweep = app.add_subcommand("sweep", "Run a sweep's members (a parameter study): local pool, one member, or a Slurm array");
  sweep->add_option("--spec", sweep_spec, "Sweep spec (see tools/README.md)");
  sweep->add_option("--out", sweep_out, "Sweep directory (created; rerunning resumes)");
  sweep->add_option("--jobs", sweep_jobs, "Parallel members (default: the cores)")->check(CLI::Range(0, 256));
  sweep->add_option("--index", sweep_index, "Run member I only (what a Slurm array task runs)")
      ->check(CLI::Range(static_cast<std::int64_t>(0), hydroarm::sweep::kMaxMembers - 1));
  sweep->add_option("--only", sweep_only, "Only these members, e.g. 3,7,10-19 (local or --slurm)");
  sweep->add_flag("--slurm", sweep_slurm, "Submit the members that are not done as a Slurm array (sbatch) instead of running them here");
  sweep->add_option("--partition", slurm_partition, "Slurm partition (--slurm; default: the cluster's)");
  sweep->add_option("--time", slurm_time, "Slurm time limit per member, e.g. 00:10:00 (--slurm)");
  sweep->add_option("--max-parallel", slurm_max_parallel, "At most K members at once (--slurm: the array's %K)")->check(CLI::Range(0, 100000));
  std::string status_dir;
  bool status_json = false;
  auto* sweep_status = sweep->add_subcommand("status", "Done / running / failed members of a sweep directory; rewrites DIR/sweep.csv");
  sweep_status->add_option("dir", status_dir, "Sweep directory")->required();
  sweep_status->add_flag("--json", status_json, "Print the status as JSON");
  std::string import_dir, import_db;
  auto* import = app.add_subcommand("import", "Import a sweep directory's done members into a run store (idempotent)");
  import->add_option("dir", import_dir, "Sweep directory")->required();
  import->add_option("--db", import_db, "SQLite run store (created if missing; the server's --db)")->required();

  CLI11_PARSE(app, argc, argv);

  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  try {
    if (params_cmd->parsed()) {
      std::cout << hydroarm::model::to_json(hydroarm::model::default_plant_params()).dump(2) << "\n";
      return 0;
    }
    if (run->parsed()) {
      const auto summary = hydroarm::tools::run_experiment(ro, g_stop);
      std::cout << summary.dump(2) << "\n";
      return 0;
    }
    if (health_run->parsed()) {
      hr.progress = isatty(fileno(stderr));
      const auto ids = hydroarm::tools::health_run(hr, g_stop);
      std::cout << nlohmann::json{{"run_ids", ids}}.dump() << "\n";
      return 0;
    }
    if (health_expand->parsed()) {
      hydroarm::tools::health_expand(expand_scenario, expand_out);
      return 0;
    }
    if (health_report->parsed()) {
      std::cout << hydroarm::tools::health_report_of_store(report_db, report_series, report_upto).dump(1) << "\n";
      return 0;
    }
    namespace sw = hydroarm::sweep;
    if (sweep_status->parsed()) {
      const sw::SweepSpec spec = sw::load_dir_spec(status_dir);
      const sw::SweepStatus st = sw::sweep_status(status_dir, spec);
      sw::write_table(status_dir, spec);
      if (status_json) {
        std::cout << sw::to_json(st).dump(2) << "\n";
        return 0;
      }
      std::cout << "sweep " << spec.name << " (" << sw::sweep_id(spec) << "): " << st.done << "/" << st.total << " done, " << st.running
                << " running, " << st.pending << " pending, " << st.failed << " failed, " << st.not_run << " not run\n";
      for (const auto& m : st.members)
        if (m.state == "failed") std::cout << "  failed " << m.index << ": " << m.error << "\n";
      if (!st.slurm_note.empty()) std::cout << "  (" << st.slurm_note << ")\n";
      std::cout << "table: " << (std::filesystem::path(status_dir) / "sweep.csv").string() << "\n";
      return 0;
    }
    if (sweep->parsed()) {
      if (sweep_spec.empty() || sweep_out.empty()) throw std::invalid_argument("sweep needs --spec S.json and --out DIR (or: sweep status DIR)");
      if (sweep_index >= 0 && (sweep_slurm || !sweep_only.empty())) throw std::invalid_argument("--index runs one member; it goes with neither --slurm nor --only");
      const bool one = sweep_index >= 0;
      // One member (an array task) checks only its own experiment; a whole sweep checks every member first.
      const sw::SweepSpec spec = sw::load_sweep_file(sweep_spec, !one);
      sw::SlurmOptions so;
      if (sweep_slurm) {  // checked before the directory is made: a refused option leaves nothing
        so.partition = slurm_partition;
        so.time_limit = slurm_time;
        so.max_parallel = slurm_max_parallel;
        so.sim_executable = std::filesystem::read_symlink("/proc/self/exe").string();
        sw::check_slurm_options(so);
      }
      sw::prepare_dir(sweep_out, spec);
      if (one) {
        if (const auto r = sw::read_member_result(sweep_out, spec, sweep_index); r && r->done()) {
          std::cerr << "sweep: member " << sweep_index << " is done already\n";
          return 0;
        }
        const sw::MemberResult r = sw::run_member(sweep_out, spec, sweep_index, &g_stop);
        if (r.status == "busy") {
          std::cerr << "sweep: member " << sweep_index << " is running in another process (its lock is held); left to it\n";
          return 0;
        }
        std::cout << sw::to_json(r).dump() << "\n";
        if (r.status == "stopped") return 130;
        return r.done() ? 0 : 1;
      }
      const std::vector<std::int64_t> only = sweep_only.empty() ? std::vector<std::int64_t>{} : parse_indices(sweep_only);
      if (sweep_slurm) {
        so.indices = only;
        const sw::SlurmSubmission sub = sw::submit_slurm(sweep_out, spec, so);
        std::cout << nlohmann::json{{"sweep_id", sw::sweep_id(spec)}, {"job_ids", sub.job_ids}, {"indices", sub.indices.size()}}.dump() << "\n";
        return 0;
      }
      sw::LocalOptions lo;
      lo.jobs = sweep_jobs;
      lo.indices = only;
      lo.stop = &g_stop;
      if (isatty(fileno(stderr))) lo.on_progress = [&](const sw::Progress& p) { print_progress(spec.name, p); };
      const sw::Progress p = sw::run_local(sweep_out, spec, lo);
      if (lo.on_progress) std::fputc('\n', stderr);
      sw::write_table(sweep_out, spec);
      std::cout << nlohmann::json{{"sweep_id", sw::sweep_id(spec)}, {"members", p.total}, {"done", p.done}, {"failed", p.failed},
                                  {"skipped", p.skipped}, {"busy", p.busy}, {"wall_s", p.elapsed_s}, {"table", (std::filesystem::path(sweep_out) / "sweep.csv").string()}}
                       .dump()
                << "\n";
      if (g_stop.load()) throw std::runtime_error("interrupted after " + std::to_string(p.done) + " of " + std::to_string(p.total) + " members; rerun to resume");
      if (p.failed > 0) {
        std::cerr << "sweep: " << p.failed << " member(s) failed (hydroarm-sim sweep status " << sweep_out << " lists them); first: " << p.first_error << "\n";
        return 1;
      }
      return 0;
    }
    if (import->parsed()) {
      const sw::SweepSpec spec = sw::load_dir_spec(import_dir);
      hydroarm::db::RunStore store(import_db);
      const sw::ImportResult r = sw::import_dir(import_dir, spec, store);
      std::cout << nlohmann::json{{"sweep_id", sw::sweep_id(spec)}, {"imported", r.imported}, {"already", r.already}, {"not_done", r.not_done},
                                  {"failed", r.failed}, {"errors", r.errors}}.dump()
                << "\n";
      for (const auto& e : r.errors) std::cerr << "import: " << e << "\n";
      return r.failed > 0 ? 1 : 0;
    }
    if (openloop->parsed()) {
      ol.q0_rad = parse_q0(q0_text);
      hydroarm::tools::run_openloop(ol, g_stop);
      std::cerr << "openloop: wrote " << ol.out_dir << "/samples.csv\n";
      return 0;
    }
  } catch (const std::exception& e) {
    std::cerr << "hydroarm-sim: error: " << e.what() << "\n";
    return g_stop.load() ? 130 : 1;
  }
  return 1;
}
