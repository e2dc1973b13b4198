#!/usr/bin/python3
"""Bytes per sweep member for each keep mode, and members per minute on the local pool (issue 14).

  /usr/bin/python3 bench/sweep_storage.py BUILD_DIR [--base experiments/swing_diarc_ls.json]
                                          [--members 20] [--jobs 2] [--work DIR]

For each keep mode (summary, decimated every 10th, full) it runs MEMBERS members of the base
experiment (payload drawn per member, so every member is a different run) with
`hydroarm-sim sweep`, then imports them into a fresh run store. It prints, per mode: wall time,
members per minute, bytes per member in the sweep directory (every file, as `du -b` counts) and in
the store (the SQLite file after import, divided by the members), and both scaled to 1000 members.
Run it on a quiet machine: the times are wall-clock.
"""
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

MODES = [("summary", {"mode": "summary"}), ("decimated/10", {"mode": "decimated", "every": 10}), ("full", {"mode": "full"})]
SCALE_TO = 1000  # the sweep size


def option(name, default):
    a = sys.argv
    return a[a.index(name) + 1] if name in a else default


def tree_bytes(path):
    total = 0
    for root, _, files in os.walk(path):
        for f in files:
            total += os.path.getsize(os.path.join(root, f))
    return total


def main():
    build = os.path.abspath(sys.argv[1])
    sim = os.path.join(build, "tools", "hydroarm-sim")
    base = os.path.abspath(option("--base", "experiments/swing_diarc_ls.json"))
    members = int(option("--members", "20"))
    jobs = option("--jobs", str(os.cpu_count()))
    work = option("--work", None) or tempfile.mkdtemp(prefix="hydroarm_sweep_bench_")
    base_s = json.load(open(base))["duration_s"]
    print(f"base {os.path.basename(base)} ({base_s} s simulated), {members} members per mode, --jobs {jobs}")
    print(f"{'keep':<14}{'wall s':>8}{'members/min':>13}{'dir B/member':>14}{'dir @1000':>11}{'store B/member':>16}{'store @1000':>13}")
    for name, keep in MODES:
        d = os.path.join(work, name.replace("/", "_"))
        shutil.rmtree(d, ignore_errors=True)
        os.makedirs(d)
        spec = {"name": "storage_bench", "base": base, "members": members, "seed": 11, "keep": keep,
                "axes": [{"field": "payload_kg", "random": {"distribution": "uniform", "min": 5, "max": 25}}]}
        spec_path = os.path.join(d, "spec.json")
        json.dump(spec, open(spec_path, "w"))
        out = os.path.join(d, "out")
        t0 = time.monotonic()
        subprocess.run([sim, "sweep", "--spec", spec_path, "--out", out, "--jobs", jobs], check=True, stdout=subprocess.DEVNULL)
        wall = time.monotonic() - t0
        per_dir = tree_bytes(os.path.join(out, "members")) / members
        db = os.path.join(d, "runs.db")
        subprocess.run([sim, "import", out, "--db", db], check=True, stdout=subprocess.DEVNULL)
        store = sum(os.path.getsize(db + sfx) for sfx in ("", "-wal") if os.path.exists(db + sfx)) / members
        print(f"{name:<14}{wall:>8.1f}{members / wall * 60:>13.1f}{per_dir:>14.0f}{per_dir * SCALE_TO / 1e9:>9.3f}GB"
              f"{store:>16.0f}{store * SCALE_TO / 1e9:>11.3f}GB")
    if "--work" not in sys.argv:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
