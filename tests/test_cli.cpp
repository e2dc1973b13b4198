// hydroarm-sim as a user meets it: `params` prints the defaults, `openloop` writes
// samples.csv at 1 kHz, and bad arguments or files fail clearly, non-zero, with no output left.

#include <gtest/gtest.h>

#include <sys/wait.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "model/params.hpp"

namespace hydroarm {
namespace {

namespace fs = std::filesystem;

struct Result {
  int exit_code;
  std::string output;  // stdout and stderr
};

Result run(const std::string& args) {
  const std::string cmd = std::string(HYDROARM_SIM_EXE) + " " + args + " 2>&1";
  Result r{-1, ""};
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return r;
  char buf[4096];
  std::size_t n;
  while ((n = fread(buf, 1, sizeof buf, p)) > 0) r.output.append(buf, n);
  const int status = pclose(p);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

class Cli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir = fs::path(::testing::TempDir()) / ("hydroarm_cli_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    write("u.csv", "t_s,u1,u2,u3\n0,0,0,0\n0.1,0.3,-0.2,0.1\n0.3,-0.3,0.2,0\n");
  }
  void TearDown() override { fs::remove_all(dir); }
  std::string write(const std::string& name, const std::string& text) {
    std::ofstream(dir / name) << text;
    return (dir / name).string();
  }
  std::string path(const std::string& name) const { return (dir / name).string(); }
  fs::path dir;
};

TEST_F(Cli, ParamsPrintsTheDefaultsAsJson) {
  const Result r = run("params");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(nlohmann::json::parse(r.output), nlohmann::json::parse(model::default_plant_json_text()));
}

TEST_F(Cli, OpenLoopWritesSamplesAt1kHz) {
  const Result r = run("openloop --valves " + path("u.csv") + " --duration 0.5 --out " + path("out") + " --payload-kg 22.5");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  std::ifstream f(path("out") + "/samples.csv");
  ASSERT_TRUE(f);
  std::string header;
  std::getline(f, header);
  for (const char* col : {"t_s", "q1_rad", "q3_rad", "qd1_rad_s", "qd3_rad_s", "x1_m", "x3_m", "p1_1_pa", "p1_3_pa",
                          "p2_1_pa", "p2_3_pa", "xv1", "xv3"})
    EXPECT_NE(header.find(col), std::string::npos) << col;
  std::string line;
  int rows = 0;
  double t_prev = -1.0;
  while (std::getline(f, line)) {
    const double t = std::stod(line.substr(0, line.find(',')));
    if (rows > 0) {
      EXPECT_NEAR(t - t_prev, 1e-3, 1e-12);
    }
    t_prev = t;
    ++rows;
  }
  EXPECT_EQ(rows, 501);  // t = 0 .. 0.5 s inclusive
  EXPECT_FALSE(fs::exists(path("out") + "/samples.csv.partial"));
  // The same inputs give the same file, bit for bit.
  ASSERT_EQ(run("openloop --valves " + path("u.csv") + " --duration 0.5 --out " + path("out2") + " --payload-kg 22.5").exit_code, 0);
  std::ifstream a(path("out") + "/samples.csv"), b(path("out2") + "/samples.csv");
  std::stringstream sa, sb;
  sa << a.rdbuf();
  sb << b.rdbuf();
  EXPECT_EQ(sa.str(), sb.str());
}

// Each bad input: non-zero exit, a message naming the problem, and no output directory.
struct BadCase {
  std::string args;
  std::string expect;
};

TEST_F(Cli, BadInputFailsClearlyAndLeavesNothing) {
  const std::string out = " --out " + path("out");
  const std::string u = " --valves " + path("u.csv");
  const std::string bad_u = write("bad_u.csv", "t_s,u1,u2,u3\n0,0,0,0\n0.5,0.2,1.5,0\n");
  const std::string bad_hdr = write("bad_hdr.csv", "time,u1,u2,u3\n0,0,0,0\n");
  const std::string bad_num = write("bad_num.csv", "t_s,u1,u2,u3\n0,0,abc,0\n");
  const std::string bad_order = write("bad_order.csv", "t_s,u1,u2,u3\n0,0,0,0\n0.2,0,0,0\n0.1,0,0,0\n");
  nlohmann::json p = nlohmann::json::parse(model::default_plant_json_text());
  p["arm"]["boom"]["mass_kg"] = -2;
  const std::string bad_params = write("bad_params.json", p.dump());
  const std::vector<BadCase> cases = {
      {"openloop" + u + out, "--duration"},
      {"openloop --duration 1" + out, "--valves"},
      {"openloop" + u + " --duration 1", "--out"},
      {"openloop" + u + " --duration -1" + out, "--duration = -1"},
      {"openloop" + u + " --duration 1e9" + out, "out of range"},
      {"openloop" + u + " --duration 1 --payload-kg 70" + out, "payload_kg = 70"},
      {"openloop" + u + " --duration 1 --q0 0,0.3" + out, "--q0"},
      {"openloop" + u + " --duration 1 --q0 0,x,1" + out, "not a number"},
      {"openloop" + u + " --duration 1 --q0 3,0.3,-1.2" + out, "q0[0] = 3"},
      {"openloop --valves " + path("missing.csv") + " --duration 1" + out, "cannot open"},
      {"openloop --valves " + bad_u + " --duration 1" + out, "bad_u.csv:3: column u2 = 1.5 is out of range"},
      {"openloop --valves " + bad_hdr + " --duration 1" + out, "expected \"t_s,u1,u2,u3\""},
      {"openloop --valves " + bad_num + " --duration 1" + out, "column u2 = \"abc\" is not a number"},
      {"openloop --valves " + bad_order + " --duration 1" + out, "greater than the previous"},
      {"openloop" + u + " --duration 1 --params " + bad_params + out, "'arm.boom.mass_kg' = -2 is out of range"},
      {"openloop" + u + " --duration 1 --params " + path("nope.json") + out, "cannot open"},
      {"nosuchcommand", "subcommand"},
  };
  for (const auto& c : cases) {
    const Result r = run(c.args);
    EXPECT_NE(r.exit_code, 0) << c.args;
    EXPECT_NE(r.output.find(c.expect), std::string::npos) << c.args << "\n" << r.output;
    EXPECT_FALSE(fs::exists(path("out"))) << c.args;
  }
}

TEST_F(Cli, RunWritesSamplesAndSummary) {
  auto e = nlohmann::json::parse(std::ifstream(std::string(HYDROARM_SOURCE_DIR) + "/experiments/swing_diarc_ls.json"));
  e["duration_s"] = 2.0;
  const std::string cfg = write("e.json", e.dump());
  const Result r = run("run --config " + cfg + " --out " + path("out"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  std::ifstream f(path("out") + "/samples.csv");
  std::string header;
  std::getline(f, header);
  for (const char* col : {"t_s", "q1_rad", "p2_3_pa", "xv3", "u1", "u3", "q1_ref_rad", "q3_ref_rad", "e1_mm", "e3_mm",
                          "payload_hat_kg", "tn1_hat_nm", "tn3_hat_nm", "b1_hat_n_s_m", "f3_hat_n", "payload_true_kg",
                          "b1_true_n_s_m", "f3_true_n"})
    EXPECT_NE(header.find(col), std::string::npos) << col;
  int rows = 0;
  std::string line;
  while (std::getline(f, line)) ++rows;
  EXPECT_EQ(rows, 2001);
  const auto s = nlohmann::json::parse(std::ifstream(path("out") + "/summary.json"));
  for (const char* k : {"controller", "estimator", "status", "sim_time_s", "wall_time_s", "realtime_factor",
                        "payload_true_kg", "payload_estimate_kg", "payload_error_pct", "payload_convergence_s",
                        "max_abs_error_mm", "rms_error_mm", "endpoint_abs_error_mm"})
    EXPECT_TRUE(s.contains(k)) << k;
  EXPECT_EQ(s["status"], "completed");
  EXPECT_EQ(s["max_abs_error_mm"].size(), 3u);
  // A bad file: non-zero, the field named, nothing written.
  e["gains"]["k3_1_s"] = {100, 0, 60};
  const Result bad = run("run --config " + write("bad.json", e.dump()) + " --out " + path("out_bad"));
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.output.find("gains.k3_1_s[1]"), std::string::npos) << bad.output;
  EXPECT_FALSE(fs::exists(path("out_bad")));
}

// --samples-format npy: samples.npy holds exactly the values of samples.csv (the CSV's shortest
// round-trip text parses back to the same doubles), the columns named, as numpy.load reads it.
TEST_F(Cli, RunWritesBinarySamplesEqualToTheCsv) {
  auto e = nlohmann::json::parse(std::ifstream(std::string(HYDROARM_SOURCE_DIR) + "/experiments/swing_diarc_ls.json"));
  e["duration_s"] = 1.0;
  const std::string cfg = write("e.json", e.dump());
  ASSERT_EQ(run("run --config " + cfg + " --out " + path("csv")).exit_code, 0);
  const Result r = run("run --config " + cfg + " --out " + path("npy") + " --samples-format npy");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_FALSE(fs::exists(path("npy") + "/samples.csv"));
  const std::string script =
      "import csv, sys, numpy as np\n"
      "a = np.load(sys.argv[1])\n"
      "rows = list(csv.reader(open(sys.argv[2])))\n"
      "assert list(a.dtype.names) == rows[0], 'columns'\n"
      "assert all(a.dtype[n] == np.dtype('<f8') for n in a.dtype.names)\n"
      "assert a.shape == (len(rows) - 1,), a.shape\n"
      "bad = [(i, n) for i, row in enumerate(rows[1:]) for n, v in zip(rows[0], row) if float(v) != a[n][i]]\n"
      "assert not bad, bad[:5]\n"
      "print('equal', a.shape[0], len(a.dtype.names))\n";
  write("check.py", script);
  const std::string cmd = "/usr/bin/python3 " + path("check.py") + " " + path("npy") + "/samples.npy " + path("csv") + "/samples.csv 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  ASSERT_NE(p, nullptr);
  char buf[4096];
  std::string out;
  std::size_t n;
  while ((n = fread(buf, 1, sizeof buf, p)) > 0) out.append(buf, n);
  ASSERT_EQ(pclose(p), 0) << out;
  EXPECT_NE(out.find("equal 1001 "), std::string::npos) << out;  // 1 s at 1 kHz and t = 0
  // The header is the format's: magic, version 1.0, data aligned to 64 bytes.
  std::ifstream f(path("npy") + "/samples.npy", std::ios::binary);
  char head[10];
  f.read(head, sizeof head);
  EXPECT_EQ(std::string(head, 6), "\x93NUMPY");
  EXPECT_EQ(head[6], 1);
  EXPECT_EQ(head[7], 0);
  const std::size_t header_len = static_cast<unsigned char>(head[8]) | static_cast<unsigned char>(head[9]) << 8;
  EXPECT_EQ((10 + header_len) % 64, 0u);
  std::string csv_header;
  std::getline(std::ifstream(path("csv") + "/samples.csv"), csv_header);
  const auto columns = static_cast<std::size_t>(std::count(csv_header.begin(), csv_header.end(), ',') + 1);
  EXPECT_EQ(fs::file_size(path("npy") + "/samples.npy"), 10 + header_len + 1001 * columns * sizeof(double));
  const Result bad = run("run --config " + cfg + " --out " + path("bad") + " --samples-format parquet");
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.output.find("--samples-format"), std::string::npos) << bad.output;
  EXPECT_FALSE(fs::exists(path("bad")));
}

// A sweep as a user runs it: the whole sweep on the local pool, then (what an array task does)
// one member by --index into a second directory, status, the table, import twice.
TEST_F(Cli, SweepRunsResumesReportsAndImports) {
  const std::string base = std::string(HYDROARM_SOURCE_DIR) + "/experiments/swing_diarc_ls.json";
  const nlohmann::json spec = {{"name", "cli_sweep"},
                               {"base", base},
                               {"axes", {{{"field", "duration_s"}, {"values", {0.3}}}, {{"field", "payload_kg"}, {"values", {5, 10, 20}}}}},
                               {"keep", {{"mode", "summary"}}}};
  const std::string s = write("s.json", spec.dump());
  const Result all = run("sweep --spec " + s + " --out " + path("a") + " --jobs 2");
  ASSERT_EQ(all.exit_code, 0) << all.output;
  const auto out = nlohmann::json::parse(all.output.substr(all.output.find('{')));
  EXPECT_EQ(out["done"], 3);
  EXPECT_FALSE(fs::exists(path("a") + "/members/000000/samples.csv.gz"));  // keep: summary
  // Rerun: every member is done, none runs again.
  const Result again = run("sweep --spec " + s + " --out " + path("a"));
  ASSERT_EQ(again.exit_code, 0) << again.output;
  EXPECT_EQ(nlohmann::json::parse(again.output.substr(again.output.find('{')))["skipped"], 3);
  // Member 2 alone, as an array task would, gives the same summary.
  const Result one = run("sweep --spec " + path("a") + "/sweep.json --out " + path("b") + " --index 2");
  ASSERT_EQ(one.exit_code, 0) << one.output;
  auto sa = nlohmann::json::parse(std::ifstream(path("a") + "/members/000002/summary.json"));
  auto sb = nlohmann::json::parse(std::ifstream(path("b") + "/members/000002/summary.json"));
  for (auto* j : {&sa, &sb}) j->erase("wall_time_s"), j->erase("realtime_factor");
  EXPECT_EQ(sa, sb);
  const Result st = run("sweep status " + path("b") + " --json");
  ASSERT_EQ(st.exit_code, 0) << st.output;
  const auto sj = nlohmann::json::parse(st.output);
  EXPECT_EQ(sj["done"], 1);
  EXPECT_EQ(sj["not_run"], 2);
  std::ifstream table(path("b") + "/sweep.csv");
  std::string line;
  int rows = -1;
  while (std::getline(table, line)) ++rows;
  EXPECT_EQ(rows, 3);
  // Another spec into a sweep directory is refused, naming both sweeps.
  auto other = spec;
  other["axes"][1]["values"] = {7};
  const Result clash = run("sweep --spec " + write("o.json", other.dump()) + " --out " + path("a"));
  EXPECT_NE(clash.exit_code, 0);
  EXPECT_NE(clash.output.find("holds sweep"), std::string::npos) << clash.output;
  // A bad spec names the field; an index out of range says the range.
  auto bad = spec;
  bad["axes"][1]["field"] = "payload";
  const Result b = run("sweep --spec " + write("bad.json", bad.dump()) + " --out " + path("c"));
  EXPECT_NE(b.exit_code, 0);
  EXPECT_NE(b.output.find("axes[1].field"), std::string::npos) << b.output;
  const Result range = run("sweep --spec " + s + " --out " + path("a") + " --index 3");
  EXPECT_NE(range.exit_code, 0);
  EXPECT_NE(range.output.find("members 0 to 2"), std::string::npos) << range.output;
  // Import twice: the second adds nothing.
  const Result i1 = run("import " + path("a") + " --db " + path("runs.db"));
  ASSERT_EQ(i1.exit_code, 0) << i1.output;
  EXPECT_EQ(nlohmann::json::parse(i1.output)["imported"], 3);
  const Result i2 = run("import " + path("a") + " --db " + path("runs.db"));
  EXPECT_EQ(nlohmann::json::parse(i2.output)["imported"], 0);
  EXPECT_EQ(nlohmann::json::parse(i2.output)["already"], 3);
}

TEST_F(Cli, AnMcapPathThatIsAnOutputFileIsRefusedBeforeTheRun) {
  auto e = nlohmann::json::parse(std::ifstream(std::string(HYDROARM_SOURCE_DIR) + "/experiments/swing_diarc_ls.json"));
  e["duration_s"] = 0.5;
  const std::string cfg = write("e.json", e.dump());
  fs::create_directories(path("o"));
  write("o/samples.csv", "OLD");
  for (const std::string& m : {path("o") + "/samples.csv", path("o") + "/summary.json", path("o"), path("o") + "/../o/samples.csv"}) {
    const Result r = run("run --config " + cfg + " --out " + path("o") + " --mcap " + m);
    EXPECT_NE(r.exit_code, 0) << m;
    EXPECT_NE(r.output.find("name a file of its own"), std::string::npos) << r.output;
    std::ifstream f(path("o") + "/samples.csv");
    std::string kept;
    std::getline(f, kept);
    EXPECT_EQ(kept, "OLD") << m;  // nothing was written
    EXPECT_FALSE(fs::exists(path("o") + "/summary.json")) << m;
  }
}

TEST_F(Cli, ExistingOutputDirectoryIsKeptOnFailure) {
  fs::create_directories(path("keep"));
  write("keep/notes.txt", "mine");
  const Result r = run("openloop --valves " + path("u.csv") + " --duration 1 --payload-kg 99 --out " + path("keep"));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_TRUE(fs::exists(path("keep") + "/notes.txt"));
  EXPECT_FALSE(fs::exists(path("keep") + "/samples.csv"));
}

}  // namespace
}  // namespace hydroarm
