#!/usr/bin/python3
"""The server's Slurm executor against a real single-node Slurm (the cluster of
test_sweep_slurm.py, started and stopped by this test): POST /api/sweeps {"executor": "slurm"}
submits the members as array jobs, the server's poller imports them as they end, GET
/api/sweeps/{id} and GET /api/runs?sweep= show them with their axes, and their summaries equal
the same sweep run by hydroarm-sim on the local pool. DELETE of a Slurm sweep scancels its jobs.

  /usr/bin/python3 tests/integration/test_sweep_server_slurm.py BUILD_DIR SOURCE_DIR

Without the Slurm packages it fails when CI=true and is skipped (exit 77) otherwise.
"""
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import test_sweep_slurm as sl  # noqa: E402  (the cluster; it reads BUILD_DIR SOURCE_DIR from argv)
from test_server import Server, check, failures  # noqa: E402
import test_server as ts  # noqa: E402

SWEEP_TIMEOUT_S = 180.0  # 4 members of 2 s, 2 at a time, with Slurm's ~3 s start cadence: ~15 s
CANCEL_TIMEOUT_S = 60.0


def spec(duration_s, payloads, name):
    with open(os.path.join(sl.SOURCE, "experiments", "swing_diarc_ls.json")) as f:
        base = json.load(f)
    base["duration_s"] = duration_s
    return {"name": name, "base": base, "axes": [{"field": "payload_kg", "values": payloads}],
            "keep": {"mode": "decimated", "every": 10}}


def wait_sweep(srv, sid, states, timeout):
    deadline = time.monotonic() + timeout
    body = {}
    while time.monotonic() < deadline:
        code, body = srv.call("GET", f"/api/sweeps/{sid}")
        if code == 200 and body.get("state") in states:
            return body
        time.sleep(0.5)
    raise RuntimeError(f"sweep {sid} not {states} after {timeout} s: {json.dumps(body)[:2000]}")


def scenario(c, work):
    # The server's sbatch/squeue/scancel find this cluster through SLURM_CONF in its environment;
    # the marker lets the cluster's stop() find whatever the server's jobs left.
    os.environ.update(SLURM_CONF=c.conf, HYDROARM_TEST_SLURM=c.dir)
    srv = Server(work, "--sweep-dir", os.path.join(work, "sweeps"), "--sim-exe", sl.SIM)
    try:
        s = spec(2.0, [5.0, 15.0, 25.0, 35.0], "server slurm")
        code, body = srv.call("POST", "/api/sweeps", {"spec": s, "executor": "slurm", "slurm": {"max_parallel": 2}})
        check(code == 202 and body.get("executor") == "slurm" and body.get("members") == 4, f"POST a Slurm sweep -> 202 ({code} {body})")
        sid = body["id"]
        jobs = json.load(open(os.path.join(work, "sweeps", sid, "slurm", "jobs.json")))
        check(len(jobs) >= 1 and all(j.get("job_id") for j in jobs), f"the server submitted array jobs: {jobs}")
        done = wait_sweep(srv, sid, ("done", "failed"), SWEEP_TIMEOUT_S)
        check(done["state"] == "done" and done["done"] == 4 and done["failed"] == 0, f"the Slurm sweep is done: {json.dumps(done)[:500]}")
        check(len(done.get("rows", [])) == 4 and all(m.get("run_id") for m in done["rows"]),
              f"every member imported, with its run: {done.get('rows')}")
        code, runs = srv.call("GET", f"/api/runs?sweep={sid}&limit=10")
        items = runs.get("runs", runs) if isinstance(runs, dict) else runs
        check(code == 200 and len(items) == 4, f"GET /api/runs?sweep= lists the 4 members ({code})")
        by_index = {r["sweep"]["index"]: r for r in items if r.get("sweep")}
        check(sorted(by_index) == [0, 1, 2, 3], f"each run carries its sweep index: {sorted(by_index)}")
        for i, payload in enumerate([5.0, 15.0, 25.0, 35.0]):
            check(by_index.get(i, {}).get("sweep", {}).get("axes") == {"payload_kg": payload}, f"member {i}: its axis value")
        # The same spec on the local pool: the same summaries (only wall-clock fields differ).
        spec_path = os.path.join(work, "local.json")
        json.dump(s, open(spec_path, "w"))
        local = os.path.join(work, "local")
        subprocess.run([sl.SIM, "sweep", "--spec", spec_path, "--out", local, "--jobs", "2"], check=True, capture_output=True, timeout=300)
        for i in range(4):
            code, run = srv.call("GET", f"/api/runs/{by_index[i]['id']}")
            mine = sl.read_json(sl.member_file(local, i, "summary.json"))
            check(code == 200 and sl.strip_wall(run.get("summary")) == sl.strip_wall(mine),
                  f"member {i}: the server's Slurm run has the local pool's summary")

        # A Slurm sweep cancelled while its members wait: DELETE scancels the jobs.
        long = spec(30.0, [5.0, 10.0, 15.0, 20.0, 25.0, 30.0], "server slurm cancel")
        code, body = srv.call("POST", "/api/sweeps", {"spec": long, "executor": "slurm", "slurm": {"max_parallel": 1}})
        check(code == 202, f"POST a second Slurm sweep -> 202 ({code} {body})")
        sid2 = body["id"]
        job_ids = [j["job_id"] for j in json.load(open(os.path.join(work, "sweeps", sid2, "slurm", "jobs.json")))]
        code, body = srv.call("DELETE", f"/api/sweeps/{sid2}")
        check(code == 202, f"DELETE the Slurm sweep -> 202 ({code} {body})")
        ended = wait_sweep(srv, sid2, ("cancelled",), CANCEL_TIMEOUT_S)
        check(ended["state"] == "cancelled", f"the Slurm sweep is cancelled: {ended.get('state')}")
        deadline = time.monotonic() + CANCEL_TIMEOUT_S
        left = "?"
        while time.monotonic() < deadline:
            left = c.run(["squeue", "-h", "-j", ",".join(job_ids), "-o", "%i %T"], check_rc=False).stdout.strip()
            if not left:
                break
            time.sleep(0.5)
        check(not left, f"scancel ended the sweep's jobs (squeue: {left!r})")
    finally:
        srv.stop()


def main():
    if (rc := sl.slurm_missing()) is not None:
        return rc
    work = tempfile.mkdtemp(prefix="hydroarm-sweep-server-slurm-")
    c = sl.Cluster()
    try:
        c.start()
        print(f"cluster up in {c.startup_s:.1f} s", flush=True)
        scenario(c, work)
    except Exception as e:  # noqa: BLE001  (any error: the daemons' logs, then fail)
        failures.append(f"{type(e).__name__}: {e}")
        print("FAIL:", e, flush=True)
        c.print_logs()
        log = os.path.join(work, "server.log")
        if os.path.exists(log):
            print("---- server.log (last 40 lines)\n" + "\n".join(open(log, errors="replace").read().splitlines()[-40:]), flush=True)
    finally:
        c.stop()
        shutil.rmtree(c.dir, ignore_errors=True)
        shutil.rmtree(work, ignore_errors=True)
    print(f"{ts.passed} checks passed, {len(failures)} failed", flush=True)
    for f in failures:
        print("FAILED:", f, flush=True)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
