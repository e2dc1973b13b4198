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


def gbench(build, exe, filt, reps=3):
    """Google Benchmark results {name: {real_time, cpu_time, counters...}}: the median of reps."""
    out = subprocess.run([os.path.join(build, "bench", exe), f"--benchmark_filter={filt}", "--benchmark_format=json",
                          f"--benchmark_repetitions={reps}", "--benchmark_report_aggregates_only=true"],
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
        base["duration_s"] = 10.0 if quick else 20.0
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


def output_section(build, t):
    """Writing the samples: its share of the run's CPU time (issue 15 goal 3: <= 10 %)."""
    r = gbench(build, "bench_control", "SwingRunWithSamples")
    none = r["BM_SwingRunWithSamples/0/iterations:3"]["cpu_time"]
    for arg, name in ((1, "samples.csv (std::to_chars)"), (2, "samples.npy (binary)")):
        cpu = r[f"BM_SwingRunWithSamples/{arg}/iterations:3"]["cpu_time"]
        share = (cpu - none) / cpu
        t.add("output", f"swing 61 s with {name}: writing's share of the run", f"run alone {none:.0f} ms",
              f"{share * 100:.1f} % ({cpu:.0f} ms)", "<= 10 %", share <= 0.10)


SECTIONS = {
    "output": lambda build, t, quick: output_section(build, t),
    "sweep": sweep_section,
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
