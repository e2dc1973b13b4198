#!/usr/bin/python3
"""Every figure of issue 15 (performance) in one run, each beside its baseline measured in the same
run and its floor (run on purpose on a quiet machine, never a test):

  /usr/bin/python3 bench/perf.py BUILD_DIR [--only batch controller output sweep rt store ws]
                                 [--rt-seconds 60] [--quick] [--json OUT.json]

Sections (each can run alone with --only):
  batch       bench_control: the swing experiment's real-time factor on one core, the plant's
              default coupling against the first-order baseline (plant figures: bench_plant)
  controller  bench_control: DIARC's update with analytic derivatives against forward-mode AD
  output      bench_control: the swing run with no file, samples.csv, samples.npy: writing's share
  sweep       hydroarm-sim sweep --jobs 1 against --jobs 2: the pool's throughput ratio
  rt          bench/rt_loop.py: cyclictest and the rig side by side, idle and loaded
  store       bench_store: ingest samples/s, bytes per sample, export MB/s
  ws          bench/ws_latency (C++ Beast client): sample -> client latency with 50 clients

Prints one table (figure | baseline | now | floor | ok) and, with --json, writes it.
"""
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
SOURCE = os.path.dirname(HERE)


def option(name, default):
    a = sys.argv
    return a[a.index(name) + 1] if name in a else default


def only():
    a = sys.argv
    if "--only" not in a:
        return None
    out = []
    for x in a[a.index("--only") + 1:]:
        if x.startswith("--"):
            break
        out.append(x)
    return out


class Table:
    def __init__(self):
        self.rows = []

    def add(self, section, figure, baseline, now, floor, ok):
        self.rows.append({"section": section, "figure": figure, "baseline": baseline, "now": now, "floor": floor, "ok": ok})
        mark = "" if ok is None else ("PASS" if ok else "FAIL")
        print(f"  {figure:<58} {baseline:>22} {now:>22} {floor:>16} {mark}", flush=True)

    def failed(self):
        return [r for r in self.rows if r["ok"] is False]


def gbench(build, exe, filt, reps=3, interleave=False):
    """Google Benchmark results {name: {real_time, cpu_time, counters...}}: the median of reps.
    interleave: the repetitions of the benchmarks run in random order, so that a machine whose
    speed drifts over minutes (this VM: +-20 %) affects each alike."""
    out = subprocess.run([os.path.join(build, "bench", exe), f"--benchmark_filter={filt}", "--benchmark_format=json",
                          f"--benchmark_repetitions={reps}", "--benchmark_report_aggregates_only=true"]
                         + (["--benchmark_enable_random_interleaving=true"] if interleave else []),
                         check=True, capture_output=True, text=True).stdout
    res = {}
    for b in json.loads(out)["benchmarks"]:
        if b.get("aggregate_name") == "median":
            res[b["run_name"]] = b
    return res


def sweep_section(build, t, quick):
    """The local pool's throughput with 2 workers against 1 (issue 15 goal 4: >= 1.9x)."""
    work = tempfile.mkdtemp(prefix="hydroarm_perf_sweep_")
    try:
        base = json.load(open(os.path.join(SOURCE, "experiments", "swing_diarc_ls.json")))
        base["duration_s"] = 20.0 if quick else 60.0
        base["events"] = []
        members = 4 if quick else 8
        spec = {"name": "perf-scaling", "base": base, "axes": [{"field": "seed", "values": list(range(1, members + 1))}],
                "keep": {"mode": "summary"}}
        path = os.path.join(work, "spec.json")
        json.dump(spec, open(path, "w"))
        sim = os.path.join(build, "tools", "hydroarm-sim")
        walls = {}
        for jobs in (1, 2):
            out = os.path.join(work, f"jobs{jobs}")
            t0 = time.perf_counter()
            subprocess.run([sim, "sweep", "--spec", path, "--out", out, "--jobs", str(jobs)], check=True, capture_output=True)
            walls[jobs] = time.perf_counter() - t0
        ratio = walls[1] / walls[2]
        per_min = lambda w: members / w * 60.0
        t.add("sweep", f"sweep of {members} x {base['duration_s']:g} s members: members/min", f"{per_min(walls[1]):.0f} (1 job)",
              f"{per_min(walls[2]):.0f} (2 jobs)", "", None)
        t.add("sweep", "throughput 2 jobs / 1 job", "1", f"{ratio:.2f}x", ">= 1.9x", ratio >= 1.9)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def samples_run(r, arg):
    """BM_SwingRunWithSamples/ARG's median (its name carries the /process_time/real_time suffixes)."""
    return next(v for k, v in r.items() if k.startswith(f"BM_SwingRunWithSamples/{arg}/"))


def output_section(build, t):
    """Writing the samples: its share of the run's wall time (issue 15 goal 3: <= 10 %), and of the
    process's CPU time over all threads (the writer thread's formatting included)."""
    r = gbench(build, "bench_control", "SwingRunWithSamples", reps=9, interleave=True)
    none = samples_run(r, 0)
    for arg, name in ((1, "samples.csv, on the run's thread"), (3, "samples.csv, writer thread (hydroarm-sim run)"),
                      (2, "samples.npy (binary)")):
        b = samples_run(r, arg)
        wall = (b["real_time"] - none["real_time"]) / b["real_time"]
        cpu = (b["cpu_time"] - none["cpu_time"]) / b["cpu_time"]
        t.add("output", f"swing 61 s with {name}: writing's share of the run's wall time", f"run alone {none['real_time']:.0f} ms",
              f"{wall * 100:.1f} % ({b['real_time']:.0f} ms)", "<= 10 %", wall <= 0.10)
        t.add("output", f"  ... of the process's CPU time (all threads)", f"run alone {none['cpu_time']:.0f} ms",
              f"{cpu * 100:.1f} % ({b['cpu_time']:.0f} ms)", "", None)


def run_text(cmd, timeout=3600):
    """A helper program's whole output, passed through indented (its own figures and caveats)."""
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    text = r.stdout + r.stderr
    for line in text.splitlines():
        print("    | " + line)
    return text


def num(pattern, text, default=None):
    m = re.search(pattern, text)
    return float(m.group(1)) if m else default


def batch_section(build, t, quick):
    """The batch closed loop on one core (goal 1: >= 200x with the CSV) and the plant's cost per
    control period, the default coupling beside the second-order one (bench_plant)."""
    r = gbench(build, "bench_control", "SwingExperiment|Arm3Experiment|SwingRunWithSamples")
    swing = r["BM_SwingExperiment/iterations:3"]["realtime_factor"]  # CPU time of the one thread
    arm3 = r["BM_Arm3Experiment/iterations:3"]["realtime_factor"]
    csv = samples_run(r, 1)["realtime_factor"]  # on one core: formatted on the run's thread
    csv_writer = samples_run(r, 3)["realtime_factor"]  # as hydroarm-sim run writes it: a second thread formats
    npy = samples_run(r, 2)["realtime_factor"]
    t.add("batch", "swing 61 s closed loop, no file: real-time factor", "55x (issue)", f"{swing:.0f}x", "", None)
    t.add("batch", "3-joint 71 s closed loop, no file: real-time factor", "", f"{arm3:.0f}x", "", None)
    t.add("batch", "swing with samples.csv on one core: real-time factor", "~35x (issue)", f"{csv:.0f}x", ">= 200x", csv >= 200)
    t.add("batch", "  ... samples.csv on a writer thread (2 cores)", "", f"{csv_writer:.0f}x", "", None)
    t.add("batch", "swing with samples.npy: real-time factor", "", f"{npy:.0f}x", ">= 200x", npy >= 200)
    p = gbench(build, "bench_plant", "PlantControlPeriod")
    base = p["BM_PlantControlPeriod_FirstOrder_0_25ms"]["cpu_time"]
    for name, label in (("BM_PlantControlPeriod", "default (first_order, 0.25 ms)"),
                        ("BM_PlantControlPeriod_SecondOrder_0_5ms", "second_order, 0.5 ms"),
                        ("BM_PlantControlPeriod_SecondOrder_1ms", "second_order, 1 ms")):
        us = p[name]["cpu_time"] / 1e3
        t.add("batch", f"plant per 1 ms control period, {label}", f"{base / 1e3:.2f} us (first_order 0.25 ms)", f"{us:.2f} us",
              "~2.5 us budget", None)
    # The accuracy figures (convergence ratios, Richardson error, energy drift), printed by the test.
    run_text([os.path.join(build, "tests", "test_coupling"), "--gtest_also_run_disabled_tests", "--gtest_brief=1"])


def controller_section(build, t):
    """DIARC's update: closed-form derivatives against the forward-mode AD they replaced (goal 2)."""
    r = gbench(build, "bench_control", "Update_", reps=5)
    for c in ("DIARC", "IARC", "DARC"):
        now = r[f"BM_Update_{c}"]["cpu_time"]
        ad = r[f"BM_Update_{c}_AD"]["cpu_time"]
        t.add("controller", f"{c} update", f"{ad / 1e3:.2f} us (AD)", f"{now / 1e3:.2f} us", "<= 2 us" if c == "DIARC" else "",
              now <= 2000.0 if c == "DIARC" else None)


def rt_section(build, t, quick):
    """The rig's loop against cyclictest, idle and loaded (goal 5), by bench/rt_loop.py."""
    seconds = option("--rt-seconds", "20" if quick else "60")
    text = run_text(["/usr/bin/python3", os.path.join(HERE, "rt_loop.py"), build, "--seconds", seconds])
    for phase, m in zip(("idle", "loaded"), re.finditer(r"late share ratio rig/cyclictest ([0-9.inf]+) \(floor ([0-9.]+)\) (PASS|FAIL); "
                                                          r"p99 period jitter / cyclictest p99 ([0-9.inf]+) \(floor ([0-9.]+)\) (PASS|FAIL); "
                                                          r"\(p99 wake-up latency ratio [0-9.inf]+; late-tick share ratio ([0-9.inf]+)\)", text)):
        t.add("rt", f"{phase}: late wake-up share (cyclictest's count), rig / cyclictest", "cyclictest", f"{m.group(1)}x",
              f"<= {m.group(2)}x", m.group(3) == "PASS")
        t.add("rt", f"  ... late-tick share (catch-up ticks too), rig / cyclictest", "cyclictest", f"{m.group(7)}x", "", None)
        t.add("rt", f"{phase}: p99 period jitter / cyclictest p99 latency", "cyclictest", f"{m.group(4)}x", f"<= {m.group(5)}x",
              m.group(6) == "PASS")


def store_section(build, t, quick):
    """The run store (goal 6): ingest samples/s alone and with several writers, bytes per sample,
    the sample export's MB/s, by bench_store (the store's own path, synthetic rows)."""
    text = run_text([os.path.join(build, "bench", "bench_store")])
    single = num(r"single: .*?samples_per_s=([0-9.]+)", text)
    conc = num(r"concurrent: .*?samples_per_s=([0-9.]+)", text)
    bps = num(r"concurrent: .*?bytes_per_sample=([0-9.]+)", text)
    t.add("store", "ingest, one batch run: samples/s", "34 548-43 612 (issue, server)", f"{single:.0f}", ">= 100 000", single >= 1e5)
    t.add("store", "ingest, real-time + 2 batch runs + a sweep import: samples/s", "", f"{conc:.0f}", ">= 100 000", conc >= 1e5)
    t.add("store", "bytes per stored sample (45 columns)", "455", f"{bps:.0f}", "", None)
    for fmt in ("csv", "json"):
        mbs = num(rf"export_{fmt}: .*?MB_per_s=([0-9.]+)", text)
        if mbs is not None:
            t.add("store", f"sample export ({fmt}): MB/s", "90 MB in 4.8 s = 19 (issue)", f"{mbs:.0f}", ">= 50", mbs >= 50)


def ws_section(build, t, quick):
    """Sample -> client latency with 50 clients while a batch sweep runs (goal 7), and the store's
    throughput through the whole server meanwhile, by bench/ws_load.py with the C++ client."""
    seconds = "15" if quick else "30"
    text = run_text(["/usr/bin/python3", os.path.join(HERE, "ws_load.py"), build, "--seconds", seconds, "--clients", "50"])
    p99 = num(r"latency sample->client: p50 [0-9.]+ ms, p99 ([0-9.]+) ms", text)
    p50 = num(r"latency sample->client: p50 ([0-9.]+) ms", text)
    t.add("ws", "50 clients at 50 Hz + a batch sweep: latency p99", "157 ms (issue, Python client)", f"{p99} ms (p50 {p50})", "<= 10 ms",
          p99 is not None and p99 <= 10.0)
    stored = num(r"store: .*?= ([0-9.]+) samples/s", text)
    t.add("ws", "the server's store meanwhile (real-time run + sweep): samples/s", "34 548-43 612 (issue)", f"{stored:.0f}",
          "(bounded by the simulation)", None)


SECTIONS = {
    "batch": batch_section,
    "controller": lambda build, t, quick: controller_section(build, t),
    "output": lambda build, t, quick: output_section(build, t),
    "sweep": sweep_section,
    "rt": rt_section,
    "store": store_section,
    "ws": ws_section,
}


def main():
    if len(sys.argv) < 2 or sys.argv[1].startswith("--"):
        print(__doc__)
        return 2
    build = os.path.abspath(sys.argv[1])
    quick = "--quick" in sys.argv
    want = only() or list(SECTIONS)
    t = Table()
    print(f"  {'figure':<58} {'baseline':>22} {'now':>22} {'floor':>16}")
    for name in want:
        if name not in SECTIONS:
            print(f"unknown section {name}; known: {', '.join(SECTIONS)}", file=sys.stderr)
            return 2
        print(f"[{name}]", flush=True)
        SECTIONS[name](build, t, quick)
    out = option("--json", None)
    if out:
        json.dump(t.rows, open(out, "w"), indent=1)
    bad = t.failed()
    print(f"{len(t.rows)} figures, {len(bad)} below their floor")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
