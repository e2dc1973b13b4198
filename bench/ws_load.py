#!/usr/bin/python3
"""Load benchmark of hydroarm-server (run on purpose, not a test):

  /usr/bin/python3 bench/ws_load.py BUILD_DIR [--seconds 300] [--clients 50] [--client cpp|python] [--no-sweep]

Starts the server on a loopback port with a real-time run (target 1x), queues a batch sweep that
keeps the batch worker busy, connects N WebSocket clients at 50 Hz, and reports after the window:
the loop's jitter p50/p99/max and overruns, sample-to-client latency p50/p99 (from each frame's
newest_sample_wall_s), frames and drops per client, and the store's throughput (samples written per
second by the real-time run plus the batch sweep) against the 1 kHz control rate.

--client cpp (the default) measures with BUILD_DIR/bench/ws_latency (bench/ws_latency.cpp: one
thread, Beast, a few % of a core for 50 clients); --client python with asyncio clients in this
process, which on 2 shared cores cannot parse 50 x 50 Hz frames in time and so measure mostly
themselves (bench/README.md). --no-sweep leaves the batch pool idle.
"""
import argparse, asyncio, json, os, re, statistics, subprocess, sys, tempfile, time, urllib.error, urllib.request

import websockets

ap = argparse.ArgumentParser()
ap.add_argument("build")
ap.add_argument("--seconds", type=float, default=300.0)
ap.add_argument("--clients", type=int, default=50)
ap.add_argument("--every", type=int, default=10, help="stated decimation of the streamed samples")
ap.add_argument("--client", choices=["cpp", "python"], default="cpp", help="the load client (default: bench/ws_latency)")
ap.add_argument("--no-sweep", action="store_true", help="no batch sweep beside the real-time run")
ap.add_argument("--client-nice", type=int, default=0,
                help="nice increment of the cpp client (e.g. -10 as root, so a loaded machine delays it less than the server)")
ap.add_argument("--warmup", type=float, default=2.0, help="seconds after connecting not counted (cpp client)")
args = ap.parse_args()
SOURCE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def call(base, method, path, body=None):
    req = urllib.request.Request(base + path, data=None if body is None else json.dumps(body).encode(), method=method,
                                 headers={} if body is None else {"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=30) as r:
        return json.loads(r.read())


async def client(port, stop_at, stats):
    """One client at 50 Hz frames with every --every-th sample; reconnects (counted) if dropped."""
    lat, frames, dropped, disconnects = [], 0, 0, 0
    while time.time() < stop_at:
        try:
            async with websockets.connect(f"ws://127.0.0.1:{port}/ws", max_size=2**24, ping_interval=None) as ws:
                await ws.send(json.dumps({"type": "subscribe", "rate_hz": 50, "every": args.every}))
                while time.time() < stop_at:
                    try:
                        msg = json.loads(await asyncio.wait_for(ws.recv(), 2))
                    except asyncio.TimeoutError:
                        continue
                    if msg["type"] == "telemetry":
                        frames += 1
                        dropped = max(dropped, msg["dropped"])
                        lat.append(time.time() - msg["newest_sample_wall_s"])
        except (websockets.ConnectionClosed, OSError):
            disconnects += 1
    stats.append((frames, dropped, lat, disconnects))


async def main():
    with tempfile.TemporaryDirectory() as tmp:
        exp = json.load(open(os.path.join(SOURCE, "experiments", "swing_diarc_ls.json")))
        cycles = int(args.seconds / 6) + 2
        exp["trajectory"]["cycles"] = cycles
        exp["duration_s"] = 1.0 + 6.0 * cycles
        path = os.path.join(tmp, "exp.json")
        json.dump(exp, open(path, "w"))
        proc = subprocess.Popen([os.path.join(args.build, "server", "hydroarm-server"), "--port", "0", "--db",
                                 os.path.join(tmp, "h.db"), "--experiment", path, "--realtime-factor", "1"],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        port = None
        while port is None:
            m = re.search(r"http://127\.0\.0\.1:(\d+)", proc.stdout.readline())
            port = int(m.group(1)) if m else None
        base = f"http://127.0.0.1:{port}"
        sweep = json.load(open(os.path.join(SOURCE, "experiments", "swing_diarc_ls.json")))
        for chunk in range(0, 0 if args.no_sweep else 400, 10):  # the API takes at most 64 KiB per request
            try:
                call(base, "POST", "/api/experiments", {"experiments": [dict(sweep, seed=i) for i in range(chunk + 1, chunk + 11)]})
            except urllib.error.HTTPError as e:  # 429: the queued-work limit (--max-queued-seconds) is reached
                if e.code != 429:
                    raise
                break
        run_id = call(base, "POST", "/api/runs")["run_id"]
        t0 = time.time()
        stats, cpp = [], None
        if args.client == "cpp":
            out = subprocess.run([os.path.join(args.build, "bench", "ws_latency"), "--port", str(port), "--clients",
                                  str(args.clients), "--rate", "50", "--every", str(args.every), "--seconds",
                                  str(args.seconds), "--warmup", str(args.warmup), "--json"],
                                 stdout=subprocess.PIPE, text=True, preexec_fn=lambda: os.nice(args.client_nice))
            cpp = json.loads(out.stdout)
        else:
            await asyncio.gather(*[client(port, t0 + args.seconds, stats) for _ in range(args.clients)])
        elapsed = time.time() - t0
        rig = call(base, "GET", "/api/rig")["status"]
        runs = call(base, "GET", "/api/runs?limit=1000")["runs"]
        stored = sum(r["sample_count"] for r in runs)
        proc.terminate()
        proc.wait(timeout=30)
        print(f"window {elapsed:.0f} s, {args.clients} {args.client} clients (every {args.every}th sample), real-time run {run_id}"
              f"{'' if args.no_sweep else ' + batch sweep'}")
        print(f"loop: realtime_factor {rig['realtime_factor']:.4f}, jitter over the window: p50 {rig['run_jitter_p50_us']:.0f} us, "
              f"p99 {rig['run_jitter_p99_us']:.0f} us, max {rig['jitter_max_us']:.0f} us (last 10 s: p99 {rig['jitter_p99_us']:.0f} us), overruns {rig['overruns']} "
              f"({100.0 * rig['overruns'] / max(rig['sim_time_s'] * 1000, 1):.2f} % of ticks), realtime_priority {rig['realtime_priority']}")
        if cpp is not None:
            print(f"latency sample->client: p50 {cpp['p50_ms']:.1f} ms, p99 {cpp['p99_ms']:.1f} ms, max {cpp['max_ms']:.1f} ms "
                  f"({cpp['frames']} frames); per-client minimum {cpp['client_min_ms_min']:.2f}..{cpp['client_min_ms_max']:.2f} ms, "
                  f"worst client's p99 {cpp['client_p99_ms_max']:.1f} ms")
            print(f"frames per client: min {cpp['frames_per_client_min']:.0f}, median {cpp['frames_per_client_median']:.0f}, "
                  f"max {cpp['frames_per_client_max']:.0f} ({cpp['client_hz']:.1f} Hz); dropped per client: max "
                  f"{cpp['dropped_max']:.0f}; skipped samples: max {cpp['skipped_max']:.0f}; disconnects {cpp['disconnects']}; "
                  f"load client CPU {cpp['cpu_percent']:.1f} %")
            print(f"per frame: first client's latency p50 {cpp['first_p50_ms']:.1f} ms, p99 {cpp['first_p99_ms']:.1f} ms; "
                  f"last - first client p50 {cpp['spread_p50_ms']:.1f} ms, p99 {cpp['spread_p99_ms']:.1f} ms")
        else:
            lat = sorted(x for _, _, l, _ in stats for x in l)
            frames = [f for f, _, _, _ in stats]
            drops = [d for _, d, _, _ in stats]
            disc = sum(d for _, _, _, d in stats)
            print(f"latency sample->client: p50 {1e3 * lat[len(lat) // 2]:.1f} ms, p99 {1e3 * lat[int(len(lat) * 0.99)]:.1f} ms, "
                  f"max {1e3 * lat[-1]:.1f} ms ({len(lat)} frames)")
            print(f"frames per client: min {min(frames)}, median {statistics.median(frames)}, max {max(frames)} "
                  f"({statistics.median(frames) / elapsed:.1f} Hz); dropped per client: max {max(drops)}; disconnects {disc}")
        print(f"store: {stored} samples in {elapsed:.0f} s = {stored / elapsed:.0f} samples/s "
              f"({stored / elapsed / 1000:.1f}x the 1 kHz control rate); "
              f"batch runs completed {sum(1 for r in runs if r['kind'] == 'batch' and r['status'] == 'completed')}")


asyncio.run(main())
