#!/usr/bin/python3
"""The rig's real-time loop against the machine's floor (cyclictest), side by side (issue 15 goal 5).
Run on purpose, not a test (root, or CAP_SYS_NICE + CAP_IPC_LOCK, for real-time priority):

  /usr/bin/python3 bench/rt_loop.py BUILD_DIR [--seconds 60] [--clients 50] [--strace 0]
                                    [--server-arg=--no-mlock ...] [--json OUT.json]

One server (build/server/hydroarm-server, a free port, a temporary store), four measurements of
--seconds each, one after the other:
  1. idle, cyclictest: `cyclictest -m -p 80 -i 1000 -t1 -a RIG_CPU -D S -q --histogram=20000`
     (the rig's CPU as the server reports it; no run on the rig);
  2. idle, the rig: a real-time run at 1x, its loop statistics read from GET /api/rig;
  3. loaded, cyclictest: the same cyclictest with 50 WebSocket clients (bench/ws_load.py's
     client: 50 Hz frames of every 10th sample) streaming a real-time run at 1x, and a batch
     sweep (400 queued batch experiments, as bench/ws_load.py) running;
  4. loaded, the rig: a fresh real-time run (its own statistics) under that same load.

Definitions (the same for both, so like is compared with like):
  - power management: cyclictest writes 0 to /dev/cpu_dma_latency for its run (no --laptop), and
    so does the rig's run (the server's --cpu-latency-us 0, the default; the status's
    cpu_latency_target_held says whether it was held): both run with idle CPUs polling.
  - wake-up latency: how long after its absolute due time a periodic thread actually runs.
    cyclictest: clock_nanosleep(TIMER_ABSTIME) to the next period, latency = now - due. The rig:
    tick k is due at wall_t0 + k x period (rt::pacing_due), the loop sleeps with
    clock_nanosleep(TIMER_ABSTIME) and latency = the instant it resumes - due (a tick that ended
    already past its due time counts how late it ended).
  - late: a wake-up latency over one period (1000 us). Share = late / wake-ups. cyclictest: its
    histogram bins >= 1000 us plus its overflows. cyclictest skips the due times that passed while
    it was held up (`while (tsgreater(&now, &next))` in its timerthread), so a stall of N periods
    is one late wake-up; the rig runs every tick it missed (its simulation keeps step with the wall
    clock), each over a period late until it has caught up: N - 1 or so late ticks. So the rig's
    counterpart is late_wakeups / wakeups (Runner: a wake-up is a tick whose due time was still
    ahead when the previous tick began; catch-up ticks left out), and its late_ticks / ticks is
    printed beside it. Both over the window (the differences of GET /api/rig's counters between
    1 s after the run's start and the window's end).
  - percentiles: over cyclictest's histogram (1 us bins); the rig's are over its whole run (the
    Runner's 1 us-bin histograms), its first second included.
  - period jitter (the rig's): |actual period - nominal period| between consecutive tick starts;
    its p99 over the run is compared with cyclictest's p99 wake-up latency (the goal's figure),
    the rig's own p99 wake-up latency is shown beside it.
Floors (issue 15 goal 5): idle, rig late share <= 1.5x cyclictest's and rig p99 period jitter
<= 2x cyclictest's p99 latency; loaded, <= 2x those (3x and 4x). A cyclictest share of 0 lets the
rig have none. Per-tick page faults and context switches of the rig thread come from
/proc/PID/task/TID/stat and status (TID: the thread named hydroarm-rig) over each rig window;
--strace N adds `strace -c -p TID` over N s of an idle run at the end (it slows the thread).
"""
import argparse, asyncio, json, os, re, shutil, subprocess, sys, tempfile, threading, time, urllib.request

ap = argparse.ArgumentParser()
ap.add_argument("build")
ap.add_argument("--seconds", type=float, default=60.0)
ap.add_argument("--clients", type=int, default=50)
ap.add_argument("--every", type=int, default=10, help="stated decimation of the streamed samples")
ap.add_argument("--strace", type=float, default=0.0, help="seconds of strace -c on the rig thread at the end (0: none)")
ap.add_argument("--server-arg", action="append", default=[], help="extra server argument (repeat)")
ap.add_argument("--json", help="also write the figures here")
ap.add_argument("--skip-loaded", action="store_true")
args = ap.parse_args()
SOURCE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PERIOD_US = 1000


def call(base, method, path, body=None):
    req = urllib.request.Request(base + path, data=None if body is None else json.dumps(body).encode(), method=method,
                                 headers={} if body is None else {"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=30) as r:
        return json.loads(r.read())


def percentile_of_hist(hist, total, p):
    """Smallest bin b with at least ceil(p * total) samples <= b (the rig's JitterWindow rule)."""
    import math
    target, seen = math.ceil(p * total), 0
    for b in sorted(hist):
        seen += hist[b]
        if seen >= target:
            return b
    return None  # in the overflow


def cyclictest(cpu, seconds):
    exe = shutil.which("cyclictest")
    if not exe:
        sys.exit("cyclictest not found: apt-get install rt-tests")
    cmd = [exe, "-m", "-p", "80", "-i", "1000", "-t1", "-D", str(int(seconds)), "-q", "--histogram=20000"]
    if cpu is not None:
        cmd += ["-a", str(cpu)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    hist, overflows, mx = {}, 0, None
    for line in out.splitlines():
        m = re.match(r"^(\d+)\s+(\d+)\s*$", line)
        if m:
            if int(m.group(2)):
                hist[int(m.group(1))] = int(m.group(2))
        elif line.startswith("# Histogram Overflows:"):
            overflows = int(line.split(":")[1].split()[0])
        elif line.startswith("# Max Latencies:"):
            mx = int(line.split(":")[1].split()[0])
    total = sum(hist.values()) + overflows
    late = sum(c for b, c in hist.items() if b >= PERIOD_US) + overflows
    pct = lambda p: percentile_of_hist(hist, total, p) if percentile_of_hist(hist, total, p) is not None else 20000
    return {"command": " ".join(cmd), "wakeups": total, "late": late, "late_share": late / max(total, 1),
            "p50_us": pct(0.5), "p99_us": pct(0.99), "p999_us": pct(0.999), "max_us": mx}


def rig_tid(pid):
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            if open(f"/proc/{pid}/task/{tid}/comm").read().strip() == "hydroarm-rig":
                return int(tid)
        except OSError:
            pass
    return None


def thread_counters(pid, tid):
    stat = open(f"/proc/{pid}/task/{tid}/stat").read()
    f = stat[stat.rindex(")") + 2:].split()  # fields from 3 (state) on
    st = {k: int(v) for k, v in re.findall(r"^(voluntary_ctxt_switches|nonvoluntary_ctxt_switches):\s+(\d+)",
                                           open(f"/proc/{pid}/task/{tid}/status").read(), re.M)}
    return {"minflt": int(f[10 - 3]), "majflt": int(f[12 - 3]), "vcsw": st.get("voluntary_ctxt_switches", 0),
            "ivcsw": st.get("nonvoluntary_ctxt_switches", 0)}


def rig_window(base, pid, seconds):
    """A fresh real-time run at 1x for `seconds` (+1 s warm-up); its statistics and the thread's counters."""
    run_id = call(base, "POST", "/api/runs")["run_id"]
    time.sleep(1.0)
    tid = rig_tid(pid)
    c0 = thread_counters(pid, tid) if tid else None
    s0 = call(base, "GET", "/api/rig")["status"]
    time.sleep(seconds)
    s = call(base, "GET", "/api/rig")["status"]
    c1 = thread_counters(pid, tid) if tid else None
    call(base, "POST", f"/api/runs/{run_id}/stop")
    while call(base, "GET", "/api/rig")["status"]["running"]:
        time.sleep(0.1)
    ticks = max(s["ticks"], 1)
    d = {k: c1[k] - c0[k] for k in c0} if c0 else {}
    dticks = max(s["ticks"] - s0["ticks"], 1)
    late_ticks = s["late_ticks"] - s0["late_ticks"]  # over the window (the first second's ticks left out)
    wakeups = max(s["wakeups"] - s0["wakeups"], 1)
    late = s["late_wakeups"] - s0["late_wakeups"]  # counted as cyclictest counts: one per stall
    return {"run_id": run_id, "ticks": dticks, "wakeups": wakeups, "late": late, "late_share": late / wakeups,
            "late_ticks": late_ticks, "late_tick_share": late_ticks / dticks, "run_ticks": ticks,
            "overruns": s["overruns"] - s0["overruns"], "jitter_p50_us": s["run_jitter_p50_us"], "jitter_p99_us": s["run_jitter_p99_us"],
            "jitter_max_us": s["jitter_max_us"], "lat_p50_us": s["wake_latency_p50_us"], "lat_p99_us": s["wake_latency_p99_us"],
            "lat_p999_us": s["wake_latency_p999_us"], "lat_max_us": s["wake_latency_max_us"],
            "realtime_factor": s["realtime_factor"], "realtime_priority": s["realtime_priority"], "rig_cpu": s["rig_cpu"],
            "memory_locked": s["memory_locked"], "cpu_latency_target_held": s["cpu_latency_target_held"], "tid": tid, "window_ticks": dticks,
            "thread": {k: v for k, v in d.items()}, "per_tick": {k: v / dticks for k, v in d.items()}}


async def ws_client(port, stop, stats):
    import websockets  # Debian python3-websockets
    frames, disconnects = 0, 0
    while not stop.is_set():
        try:
            async with websockets.connect(f"ws://127.0.0.1:{port}/ws", max_size=2**24, ping_interval=None) as ws:
                await ws.send(json.dumps({"type": "subscribe", "rate_hz": 50, "every": args.every}))
                while not stop.is_set():
                    try:
                        msg = json.loads(await asyncio.wait_for(ws.recv(), 1))
                    except asyncio.TimeoutError:
                        continue
                    if msg.get("type") == "telemetry":
                        frames += 1
        except (OSError, Exception) as e:  # websockets.ConnectionClosed and the like: reconnect, counted
            if stop.is_set():
                break
            disconnects += 1
            await asyncio.sleep(0.2)
    stats.append((frames, disconnects))


def start_clients(port, n):
    stop, stats = threading.Event(), []
    loop = asyncio.new_event_loop()

    async def all_clients():
        await asyncio.gather(*[ws_client(port, stop, stats) for _ in range(n)])

    t = threading.Thread(target=lambda: loop.run_until_complete(all_clients()), daemon=True)
    t.start()
    return stop, stats, t


def verdict(ok):
    return "PASS" if ok else "FAIL"


def main():
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        exp = json.load(open(os.path.join(SOURCE, "experiments", "swing_diarc_ls.json")))
        cycles = int(args.seconds / 6) * 4 + 20
        exp["trajectory"]["cycles"] = cycles
        exp["duration_s"] = 1.0 + 6.0 * cycles
        path = os.path.join(tmp, "exp.json")
        json.dump(exp, open(path, "w"))
        cmd = [os.path.join(args.build, "server", "hydroarm-server"), "--port", "0", "--db", os.path.join(tmp, "h.db"),
               "--experiment", path, "--realtime-factor", "1", "--max-queued-seconds", "1e7", "--web-root", os.path.join(SOURCE, "web")] + args.server_arg
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        log, port, rig_cpu = [], None, None
        while port is None:
            line = proc.stdout.readline()
            if not line:
                sys.exit("the server ended:\n" + "".join(log))
            log.append(line)
            m = re.search(r"the rig's loop on CPU (\d+)", line)
            rig_cpu = int(m.group(1)) if m else rig_cpu
            m = re.search(r"http://127\.0\.0\.1:(\d+)", line)
            port = int(m.group(1)) if m else None
        threading.Thread(target=lambda: [log.append(l) for l in proc.stdout], daemon=True).start()
        base = f"http://127.0.0.1:{port}"
        print("".join(l for l in log if "CPU placement" in l or "memory" in l), end="")
        try:
            print(f"idle: cyclictest {args.seconds:.0f} s on CPU {rig_cpu} ...", flush=True)
            out["idle_cyclictest"] = cyclictest(rig_cpu, args.seconds)
            print(f"idle: the rig {args.seconds:.0f} s ...", flush=True)
            out["idle_rig"] = rig_window(base, proc.pid, args.seconds)
            if not args.skip_loaded:
                sweep = json.load(open(os.path.join(SOURCE, "experiments", "swing_diarc_ls.json")))
                for chunk in range(0, 400, 10):  # the API takes at most 64 KiB per request
                    call(base, "POST", "/api/experiments",
                         {"experiments": [dict(sweep, seed=i) for i in range(chunk + 1, chunk + 11)]})
                stop, stats, t = start_clients(port, args.clients)
                feed = call(base, "POST", "/api/runs")["run_id"]  # the clients' stream during cyclictest
                time.sleep(2)
                print(f"loaded: cyclictest {args.seconds:.0f} s ({args.clients} clients, batch sweep, a real-time run streaming) ...", flush=True)
                out["loaded_cyclictest"] = cyclictest(rig_cpu, args.seconds)
                call(base, "POST", f"/api/runs/{feed}/stop")
                while call(base, "GET", "/api/rig")["status"]["running"]:
                    time.sleep(0.1)
                print(f"loaded: the rig {args.seconds:.0f} s ...", flush=True)
                out["loaded_rig"] = rig_window(base, proc.pid, args.seconds)
                batch = call(base, "GET", "/api/experiments")
                stop.set()
                t.join(timeout=10)
                out["load"] = {"clients": args.clients, "frames_per_client_min": min((f for f, _ in stats), default=0),
                               "disconnects": sum(d for _, d in stats),
                               "batch_still_queued_or_running": sum(1 for k in ("queued", "running") for _ in batch.get(k, []))
                               if isinstance(batch, dict) else None}
            if args.strace > 0 and shutil.which("strace"):
                run_id = call(base, "POST", "/api/runs")["run_id"]
                time.sleep(1)
                tid = rig_tid(proc.pid)
                r = subprocess.run(["timeout", "-s", "INT", str(args.strace), "strace", "-c", "-p", str(tid)],
                                   capture_output=True, text=True)
                out["strace"] = r.stderr
                call(base, "POST", f"/api/runs/{run_id}/stop")
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    report(out)
    if args.json:
        json.dump(out, open(args.json, "w"), indent=1)


def report(out):
    ok_all = True
    for phase, factor in (("idle", 1.0), ("loaded", 2.0)):
        ct, rig = out.get(phase + "_cyclictest"), out.get(phase + "_rig")
        if not ct or not rig:
            continue
        late_floor, jit_floor = 1.5 * factor, 2.0 * factor
        ratio = lambda share, count: share / ct["late_share"] if ct["late_share"] > 0 else (0.0 if count == 0 else float("inf"))
        late_ratio = ratio(rig["late_share"], rig["late"])
        tick_ratio = ratio(rig["late_tick_share"], rig["late_ticks"])
        jit_ratio = rig["jitter_p99_us"] / max(ct["p99_us"], 1)
        lat_ratio = rig["lat_p99_us"] / max(ct["p99_us"], 1)
        late_ok, jit_ok = late_ratio <= late_floor, jit_ratio <= jit_floor
        ok_all = ok_all and late_ok and jit_ok
        print(f"\n== {phase} ({args.seconds:.0f} s each, cyclictest then the rig, on CPU {rig['rig_cpu']}) ==")
        print(f"{'':34}{'cyclictest':>14}{'rig':>14}")
        print(f"{'wake-ups':34}{ct['wakeups']:>14}{rig['wakeups']:>14}")
        print(f"{'late (> 1 period) wake-ups':34}{ct['late']:>14}{rig['late']:>14}")
        print(f"{'late share':34}{100 * ct['late_share']:>13.3f}%{100 * rig['late_share']:>13.3f}%")
        print(f"{'ticks, late ticks (catch-ups too)':34}{'':>14}{rig['ticks']:>8}{rig['late_ticks']:>6}")
        print(f"{'late-tick share':34}{'':>14}{100 * rig['late_tick_share']:>13.3f}%")
        print(f"{'wake-up latency p50 [us]':34}{ct['p50_us']:>14}{rig['lat_p50_us']:>14.0f}")
        print(f"{'wake-up latency p99 [us]':34}{ct['p99_us']:>14}{rig['lat_p99_us']:>14.0f}")
        print(f"{'wake-up latency p99.9 [us]':34}{ct['p999_us']:>14}{rig['lat_p999_us']:>14.0f}")
        print(f"{'wake-up latency max [us]':34}{ct['max_us']:>14}{rig['lat_max_us']:>14.0f}")
        print(f"{'period jitter p50 / p99 / max [us]':34}{'':>14}{rig['jitter_p50_us']:>5.0f}/{rig['jitter_p99_us']:.0f}/{rig['jitter_max_us']:.0f}")
        print(f"{'overruns (ended > 1 period late)':34}{'':>14}{rig['overruns']:>14}")
        print(f"late share ratio rig/cyclictest {late_ratio:.2f} (floor {late_floor}) {verdict(late_ok)}; "
              f"p99 period jitter / cyclictest p99 {jit_ratio:.2f} (floor {jit_floor}) {verdict(jit_ok)}; "
              f"(p99 wake-up latency ratio {lat_ratio:.2f}; late-tick share ratio {tick_ratio:.2f})")
        pt = rig["per_tick"]
        if pt:
            print(f"rig thread over {rig['window_ticks']} ticks: minor faults {rig['thread']['minflt']} ({pt['minflt']:.4f}/tick), "
                  f"major {rig['thread']['majflt']}, voluntary switches {pt['vcsw']:.3f}/tick, involuntary {pt['ivcsw']:.4f}/tick; "
                  f"realtime_priority {rig['realtime_priority']}, memory_locked {rig['memory_locked']}, "
                  f"cpu_latency_target_held {rig['cpu_latency_target_held']}, rtf {rig['realtime_factor']:.4f}")
    if "load" in out:
        print(f"load: {out['load']}")
    if "strace" in out:
        print("strace -c -p <rig thread>:\n" + out["strace"])
    print("\nRESULT", "PASS" if ok_all else "FAIL")


main()
