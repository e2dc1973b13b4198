#!/usr/bin/python3
"""Integration test of hydroarm-server with real clients on a loopback port: HTTP (urllib) and
WebSocket (Debian's python3-websockets). Starts the server itself; every wait is bounded.

  /usr/bin/python3 tests/integration/test_server.py BUILD_DIR SOURCE_DIR [--full-disk]

--full-disk runs only the full-disk scenario: it mounts a small tmpfs, so it needs root with
mount rights (CI has them; a docker build does not, so the Dockerfile leaves it out).
"""
import asyncio
import json
import os
import re
import resource
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request

import websockets

BUILD, SOURCE = sys.argv[1], sys.argv[2]
FULL_DISK_ONLY = "--full-disk" in sys.argv[3:]
SERVER = os.path.join(BUILD, "server", "hydroarm-server")
failures = []
passed = 0


def check(cond, what):
    global passed
    if cond:
        passed += 1
    else:
        failures.append(what)
        print("FAIL:", what, flush=True)


def raw_request(port, data, timeout=5):
    """Bytes as sent (nothing normalised by a client library); returns all the server wrote."""
    s = socket.create_connection(("127.0.0.1", port), timeout=timeout)
    s.sendall(data)
    out = b""
    try:
        while True:
            d = s.recv(65536)
            if not d:
                break
            out += d
    except (socket.timeout, ConnectionResetError):
        pass
    s.close()
    return out


class Server:
    def __init__(self, tmp, *extra, db=None, nofile=None):
        exp = json.load(open(os.path.join(SOURCE, "experiments", "swing_diarc_ls.json")))
        exp["duration_s"] = 120.0
        self.exp_path = os.path.join(tmp, "exp.json")
        json.dump(exp, open(self.exp_path, "w"))
        self.db = db or os.path.join(tmp, "data", "hydroarm.db")
        self.log = open(os.path.join(tmp, "server.log"), "a")
        self.proc = subprocess.Popen([SERVER, "--port", "0", "--db", self.db, "--web-root", os.path.join(SOURCE, "web"),
                                      "--experiment", self.exp_path, "--realtime-factor", "2", *extra],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     preexec_fn=(lambda: resource.setrlimit(resource.RLIMIT_NOFILE, (nofile, nofile)))
                                     if nofile else None)
        deadline = time.time() + 20
        self.port = None
        while time.time() < deadline and self.port is None:
            line = self.proc.stdout.readline()
            self.log.write(line)
            m = re.search(r"http://127\.0\.0\.1:(\d+)", line)
            if m:
                self.port = int(m.group(1))
        assert self.port, "server did not start"
        self.base = f"http://127.0.0.1:{self.port}"
        # The server logs every request: drain its output, or a full pipe would stall it.
        self.drain = threading.Thread(target=self._copy_log, daemon=True)
        self.drain.start()

    def _copy_log(self):
        for line in self.proc.stdout:
            self.log.write(line)
            self.log.flush()

    def call(self, method, path, body=None, token=None):
        data = None if body is None else (body if isinstance(body, bytes) else json.dumps(body).encode())
        req = urllib.request.Request(self.base + path, data=data, method=method)
        if data is not None:  # the server refuses bodies of any other type (CSRF)
            req.add_header("Content-Type", "application/json")
        if token:
            req.add_header("Authorization", "Bearer " + token)
        try:
            with urllib.request.urlopen(req, timeout=10) as r:
                raw = r.read()
                ctype = r.headers.get("Content-Type", "")
                return r.status, (json.loads(raw) if "json" in ctype and raw else raw)
        except urllib.error.HTTPError as e:
            raw = e.read()
            return e.code, (json.loads(raw) if raw else None)

    def stop(self, sig=signal.SIGTERM):
        self.proc.send_signal(sig)
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.drain.join(timeout=10)
        self.log.flush()
        return self.proc.returncode


async def stream_scenario(srv):
    async with websockets.connect(f"ws://127.0.0.1:{srv.port}/ws", open_timeout=5) as ws:
        hello = json.loads(await asyncio.wait_for(ws.recv(), 5))
        check(hello["type"] == "hello" and "telemetry" in hello["channels"], "hello on connect")
        status, body = srv.call("POST", "/api/runs")
        check(status == 201, f"POST /api/runs -> 201 (got {status})")
        run_id = body["run_id"]
        columns, samples, frames = None, 0, 0
        first_frame = last_frame = None
        payload_seen = estimator_event = False
        t_end = time.time() + 8
        changed = False
        while time.time() < t_end:
            msg = json.loads(await asyncio.wait_for(ws.recv(), 5))
            if msg["type"] == "run_status" and msg["columns"]:
                columns = msg["columns"]
            if msg["type"] == "event" and msg["kind"] == "estimator":
                estimator_event = True
            if msg["type"] == "telemetry":
                frames += 1
                last_frame = time.time()
                first_frame = first_frame or last_frame
                samples += len(msg["samples"])
                check(msg["run_id"] == run_id, "telemetry carries the run id")
                if columns and not changed and samples > 500:
                    st, _ = srv.call("PATCH", "/api/rig", {"payload_kg": 11.0, "estimator": "gradient"})
                    check(st == 200, "PATCH payload and estimator mid-run")
                    changed = True
                if msg["type"] == "telemetry" and changed and columns:
                    truth = msg["samples"][-1][columns.index("payload_true_kg")]
                    if truth == 11.0:
                        payload_seen = True
                        break
        rate = (frames - 1) / max(last_frame - first_frame, 1e-3) if frames > 1 else 0.0
        check(frames >= 5 and 35.0 < rate < 65.0, f"telemetry frames at the default 50 Hz ({frames} frames, {rate:.1f} Hz)")
        check(samples > 500, f"every control-rate sample streamed ({samples})")
        check(payload_seen, "the payload change reaches the stream")
        for _ in range(50):  # the estimator event may arrive just after the payload shows up
            if estimator_event:
                break
            msg = json.loads(await asyncio.wait_for(ws.recv(), 5))
            estimator_event = msg["type"] == "event" and msg["kind"] == "estimator"
        check(estimator_event, "the estimator change arrives as an event message")
        st, _ = srv.call("POST", f"/api/runs/{run_id}/stop")
        check(st == 202, "stop -> 202")
        for _ in range(100):
            st, run = srv.call("GET", f"/api/runs/{run_id}")
            if run["status"] != "running":
                break
            time.sleep(0.05)
        check(run["status"] == "stopped", f"the run ends as stopped ({run['status']})")
        kinds = [e["kind"] for e in run["events"]]
        check("payload" in kinds and "estimator" in kinds, f"changes stored as events ({kinds})")
        st, csv = srv.call("GET", f"/api/runs/{run_id}/samples?format=csv&every=100")
        check(st == 200 and csv.count(b"\n") == 1 + (run["sample_count"] + 99) // 100, "samples back as CSV, decimated")
        return run_id


async def stalled_client_scenario(srv):
    """A client that stops reading loses frames and is dropped after 5 s; the loop and the
    other clients do not slow down."""
    st, body = srv.call("POST", "/api/runs")
    check(st == 201, "second run starts")
    run_id = body["run_id"]
    # max_queue=1: the library stops reading the socket, so TCP back-pressure reaches the server.
    stalled = await websockets.connect(f"ws://127.0.0.1:{srv.port}/ws", max_queue=1, read_limit=2**12, open_timeout=5)
    await stalled.send(json.dumps({"type": "subscribe", "rate_hz": 200, "every": 1}))
    healthy = await websockets.connect(f"ws://127.0.0.1:{srv.port}/ws", open_timeout=5)
    frames, t0, dropped = 0, time.time(), 0
    while time.time() - t0 < 25:
        msg = json.loads(await asyncio.wait_for(healthy.recv(), 5))
        if msg["type"] == "telemetry":
            frames += 1
            dropped = msg["dropped"]
        if time.time() - t0 > 5 and stalled.closed:
            break
    elapsed = time.time() - t0
    # Drain what the stalled client had buffered; the server must have closed it.
    closed = False
    try:
        while True:
            await asyncio.wait_for(stalled.recv(), 5)
    except (websockets.ConnectionClosed, asyncio.TimeoutError):
        closed = stalled.closed
    check(closed, "the stalled client is disconnected")
    rate = frames / elapsed
    check(35.0 < rate < 65.0, f"the healthy client keeps its 50 Hz ({rate:.1f} Hz over {elapsed:.1f} s)")
    check(dropped == 0, f"the healthy client loses nothing ({dropped})")
    st, rig = srv.call("GET", "/api/rig")
    rtf = rig["status"]["realtime_factor"]
    check(1.8 < rtf < 2.2, f"the loop keeps its pace with a stalled client ({rtf:.3f} for target 2)")
    await healthy.close()
    srv.call("POST", f"/api/runs/{run_id}/stop")


async def rates_scenario(srv):
    """Clients at other rates and decimations get every sample since their previous frame."""
    st, body = srv.call("POST", "/api/runs")
    check(st == 201, "run for the rate scenario starts")
    run_id = body["run_id"]
    slow = await websockets.connect(f"ws://127.0.0.1:{srv.port}/ws", open_timeout=5)
    await slow.send(json.dumps({"type": "subscribe", "rate_hz": 10, "every": 1}))
    decimated = await websockets.connect(f"ws://127.0.0.1:{srv.port}/ws", open_timeout=5)
    await decimated.send(json.dumps({"type": "subscribe", "rate_hz": 50, "every": 5}))
    fast = await websockets.connect(f"ws://127.0.0.1:{srv.port}/ws", open_timeout=5)  # default 50 Hz

    async def collect(ws, seconds):
        times, frames, t0, rig_dropped = [], 0, time.time(), []
        while time.time() - t0 < seconds:
            msg = json.loads(await asyncio.wait_for(ws.recv(), 5))
            if msg["type"] == "telemetry" and msg["run_id"] == run_id:
                frames += 1
                times.append([row[0] for row in msg["samples"]])
                rig_dropped.append(msg["rig_dropped"])
        return times, frames, rig_dropped

    (slow_t, slow_f, slow_d), (dec_t, dec_f, dec_d), _ = await asyncio.gather(collect(slow, 3), collect(decimated, 3), collect(fast, 3))
    ts = 1e-3  # control period of the shipped experiment [s]; stream times are multiples of it

    def missing(frames, rig_dropped, every):
        """Samples missing between the 2nd frame (subscribe applies from the 1st) and the last,
        and the loop's counted telemetry drops over the same frames."""
        t = [x for f in frames[1:] for x in f]
        gaps = sum(round((b - a) / ts) - every for a, b in zip(t, t[1:]))
        off_grid = sum(1 for a, b in zip(t, t[1:]) if round((b - a) / ts) % every)
        return len(t), gaps, off_grid, rig_dropped[-1] - rig_dropped[0]
    n, gaps, off, dropped = missing(slow_t, slow_d, 1)
    # Every sample reaches a 10 Hz client except those the loop counted as dropped (full ring).
    check(n > 2000 and gaps <= dropped, f"a 10 Hz client gets every sample ({n}, missing {gaps}, counted drops {dropped})")
    check(15 <= slow_f <= 45, f"the 10 Hz client gets about 10 frames/s ({slow_f} in 3 s)")
    n, gaps, off, dropped = missing(dec_t, dec_d, 5)
    check(n > 400 and off == 0 and gaps <= 5 * dropped, f"every=5 gives every 5th sample ({n}, {off} off the grid, missing {gaps})")
    for ws in (slow, decimated, fast):
        await ws.close()
    srv.call("POST", f"/api/runs/{run_id}/stop")
    wait_run_end(srv, run_id)


def wait_run_end(srv, run_id, seconds=30):
    deadline = time.time() + seconds
    while time.time() < deadline:
        st, run = srv.call("GET", f"/api/runs/{run_id}")
        if st == 200 and run["status"] != "running":
            return run
        time.sleep(0.1)
    return run


def wait_rig(srv, pred, seconds=30):
    deadline = time.time() + seconds
    while time.time() < deadline:
        st, rig = srv.call("GET", "/api/rig")
        if pred(rig["status"]):
            return rig["status"]
        time.sleep(0.1)
    return rig["status"]


def locked_store_scenario(srv):
    """Another process holds the store's write lock beyond the busy timeout: the run ends with an
    error the API reports, the server keeps serving, and the next run stores again."""
    st, body = srv.call("POST", "/api/runs")
    check(st == 201, "run for the locked-store scenario starts")
    run_id = body["run_id"]
    time.sleep(0.5)
    locker = sqlite3.connect(srv.db, timeout=10, isolation_level=None)
    locker.execute("BEGIN EXCLUSIVE")
    rig = wait_rig(srv, lambda s: not s["running"], seconds=30)
    check(rig["status"] == "error" and "locked" in (rig["error"] or ""), f"a locked store ends the run with an error ({rig['status']}: {rig['error']})")
    st, run = srv.call("GET", f"/api/runs/{run_id}")
    check(st == 200 and run["status"] == "error" and "locked" in run["error"], f"the API reports it while locked ({run['status']})")
    check(srv.call("GET", "/api/health")[0] == 200, "the server keeps serving while the store is locked")
    locker.execute("ROLLBACK")
    locker.close()
    run = wait_run_end(srv, run_id)
    deadline = time.time() + 10
    while "not yet written" in (run["error"] or "") and time.time() < deadline:  # the writer retries each second
        time.sleep(0.2)
        run = srv.call("GET", f"/api/runs/{run_id}")[1]
    check(run["status"] == "error" and "not yet written" not in run["error"], f"the error status lands once the lock is gone ({run['error']})")
    st, body = srv.call("POST", "/api/runs")
    check(st == 201, f"a new run starts after the lock ({st})")
    time.sleep(1.0)
    srv.call("POST", f"/api/runs/{body['run_id']}/stop")
    run = wait_run_end(srv, body["run_id"])
    check(run["status"] == "stopped" and run["sample_count"] > 500, f"and stores its samples ({run['status']}, {run['sample_count']})")


def full_disk_scenario(tmp):
    """The store on a real, small file system (tmpfs, 3 MiB): it fills, the run ends with the
    disk-full error, reads keep working and a new run is refused with 503, not a crash."""
    mnt = os.path.join(tmp, "small")
    os.makedirs(mnt)
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", mnt]).returncode != 0:
        check(False, "mount a 3 MiB tmpfs for the full-disk test (needs root, as in CI)")
        return
    try:
        srv = Server(tmp, db=os.path.join(mnt, "hydroarm.db"))
        st, body = srv.call("POST", "/api/runs")
        check(st == 201, "run on the small disk starts")
        rig = wait_rig(srv, lambda s: not s["running"], seconds=60)
        check(rig["status"] == "error" and "full" in (rig["error"] or ""), f"a full disk ends the run with an error ({rig['status']}: {rig['error']})")
        st, run = srv.call("GET", f"/api/runs/{body['run_id']}")
        check(st == 200 and run["status"] == "error" and "full" in run["error"], f"the API reports the full disk ({run.get('error')})")
        st, runs = srv.call("GET", "/api/runs")
        check(st == 200 and runs["total"] >= 1, "listing runs still works on a full disk")
        # A new run: its small row may still fit (measured: it does, 201) and then its samples do
        # not, so it too ends with the disk-full error; or the store refuses the row (503).
        st, p = srv.call("POST", "/api/runs")
        check(st in (201, 503), f"a new run on the full disk is refused cleanly or starts ({st})")
        if st == 201:
            rig = wait_rig(srv, lambda s: not s["running"], seconds=60)
            check(rig["status"] == "error" and "full" in (rig["error"] or ""), f"and ends with the disk-full error ({rig['status']})")
        check(srv.call("GET", "/api/health")[0] == 200, "the server keeps serving on a full disk")
        check(srv.stop() == 0, "clean exit with a full disk")
    finally:
        subprocess.run(["umount", "-l", mnt])


async def hostile_inputs_scenario(srv):
    """Issue 9: requests that ended the server, framing errors, WebSocket abuse."""
    for target, status in [(b"/api/runs/%ff", b"404"), (b"/%ff", b"404"), (b"/api/runs?status=%ff", b"422"),
                           (b"/api/runs/%-1", b"404"), (b"?x", b"400"), (b"//etc/passwd", b"404")]:
        out = raw_request(srv.port, b"GET " + target + b" HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n")
        check(out.startswith(b"HTTP/1.1 " + status), f"GET {target!r} is a {status.decode()} ({out[:40]!r})")
    body = b'{"name": "a\xffb"}'
    out = raw_request(srv.port, b"PATCH /api/rig HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                      b"Connection: close\r\nContent-Length: %d\r\n\r\n%s" % (len(body), body))
    check(out.startswith(b"HTTP/1.1 400"), f"a body with a 0xFF byte is a 400 ({out[:40]!r})")
    check(srv.proc.poll() is None and srv.call("GET", "/api/health")[0] == 200, "the server is still up")
    out = raw_request(srv.port, b"GET /api/runs HTTP/1.1\r\nHost: evil.example:8080\r\nConnection: close\r\n\r\n")
    check(out.startswith(b"HTTP/1.1 403"), f"a loopback server refuses a foreign Host (DNS rebinding) ({out[:40]!r})")
    out = raw_request(srv.port, b"HEAD /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n")
    check(out.startswith(b"HTTP/1.1 200") and out.endswith(b"\r\n\r\n") and b"Content-Length: 5" in out,
          f"HEAD: the length, no body ({out!r})")
    for name, req, status in [
            ("16 KB URL", b"GET /api/health?" + b"a" * 16000 + b" HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n", b"414"),
            ("64 KiB of headers", b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nX-A: " + b"a" * 65536 + b"\r\n\r\n", b"431"),
            ("Transfer-Encoding: gzip, chunked", b"POST /api/runs HTTP/1.1\r\nHost: 127.0.0.1\r\n"
             b"Transfer-Encoding: gzip, chunked\r\n\r\n0\r\n\r\n", b"501"),
            ("9 KiB of headers", b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\n" + b"X-A: " + b"a" * 9216 + b"\r\n\r\n", b"431"),
            ("bad Content-Length", b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: abc\r\n\r\n", b"400"),
            ("Transfer-Encoding: gzip", b"POST /api/runs HTTP/1.1\r\nHost: 127.0.0.1\r\nTransfer-Encoding: gzip\r\n\r\nabc", b"501")]:
        out = raw_request(srv.port, req)
        check(out.startswith(b"HTTP/1.1 " + status), f"{name}: {status.decode()} before the close ({out[:40]!r})")
    url = f"ws://127.0.0.1:{srv.port}/ws"
    out = raw_request(srv.port, b"GET /ws HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                      b"Sec-WebSocket-Version: 13\r\nSec-WebSocket-Key: \r\n\r\n")
    check(out.startswith(b"HTTP/1.1 400"), f"an upgrade with an empty key is a 400 ({out[:40]!r})")
    # A 16 KiB client message is over the protocol's limit: close 1009, nothing buffered.
    ws = await websockets.connect(url, open_timeout=5)
    await ws.send("x" * 16384)
    try:
        while True:
            await asyncio.wait_for(ws.recv(), 5)
    except (websockets.ConnectionClosed, asyncio.TimeoutError):
        pass
    check(ws.close_code == 1009, f"an over-long message is closed with 1009 ({ws.close_code})")
    # every = 1e20 (a float-to-int overflow before): an error naming the field, the session goes on.
    ws = await websockets.connect(url, open_timeout=5)
    await ws.send(json.dumps({"type": "subscribe", "every": 1e20}))
    err = None
    for _ in range(50):
        msg = json.loads(await asyncio.wait_for(ws.recv(), 5))
        if msg["type"] == "error":
            err = msg
            break
    check(err is not None and "every" in err["detail"], f"a bad subscribe is answered with an error ({err})")
    await ws.send(json.dumps({"type": "subscribe", "rate_hz": 10}))
    await asyncio.sleep(0.3)
    check(not ws.closed, "the session stays open after a bad message")
    await ws.close()


async def capacity_scenario(tmp):
    """Connections and WebSocket sessions are capped; idle connections make room; the cap stays
    below the descriptor limit."""
    srv = Server(tmp, "--max-connections", "3", "--max-ws-sessions", "2")
    url = f"ws://127.0.0.1:{srv.port}/ws"
    a = await websockets.connect(url, open_timeout=5)
    b = await websockets.connect(url, open_timeout=5)
    c = await websockets.connect(url, open_timeout=5)
    code = None
    try:
        while True:
            await asyncio.wait_for(c.recv(), 5)
    except websockets.ConnectionClosed as e:
        code = e.rcvd.code if e.rcvd else None
    except asyncio.TimeoutError:
        pass
    check(code == 1013, f"a WebSocket session over the cap is closed with 1013 ({code})")
    idle = [socket.create_connection(("127.0.0.1", srv.port)) for _ in range(6)]
    time.sleep(0.5)
    st, _ = srv.call("GET", "/api/health")
    check(st == 200, f"health answers beside idle connections at the cap ({st})")
    evicted = 0
    for s in idle:
        s.settimeout(2)
        try:
            evicted += s.recv(1) == b""
        except (socket.timeout, ConnectionResetError):
            pass
        s.close()
    check(evicted >= 4, f"the longest-idle connections made room ({evicted} of 6 closed)")
    await a.close()
    await b.close()
    srv.stop()
    # Two WebSocket sessions fill a cap of two: nothing idle to close, so a new request is a 503.
    srv = Server(tmp, "--max-connections", "2")
    a = await websockets.connect(f"ws://127.0.0.1:{srv.port}/ws", open_timeout=5)
    b = await websockets.connect(f"ws://127.0.0.1:{srv.port}/ws", open_timeout=5)
    await asyncio.sleep(0.2)
    out = raw_request(srv.port, b"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
    check(out.startswith(b"HTTP/1.1 503") and b"Retry-After" in out, f"503 at the cap ({out[:60]!r})")
    await a.close()
    await asyncio.sleep(0.3)
    check(srv.call("GET", "/api/health")[0] == 200, "served again once a slot is free")
    await b.close()
    srv.stop()
    # Under a 128-descriptor limit the cap is 64: 120 idle connections never exhaust descriptors
    # (before: accept() failed with EMFILE in a tight loop and HTTP was unreachable).
    srv = Server(tmp, nofile=128)
    idle = [socket.create_connection(("127.0.0.1", srv.port)) for _ in range(120)]
    time.sleep(0.5)
    st, _ = srv.call("GET", "/api/health")
    check(st == 200, f"health under a 128-descriptor limit with 120 idle connections ({st})")
    for s in idle:
        s.close()
    srv.stop()
    log = open(os.path.join(tmp, "server.log")).read()
    check("accept:" not in log, "no accept errors")
    check("limits: 64 connections" in log, "the cap follows the descriptor limit")


def main():
    if FULL_DISK_ONLY:
        with tempfile.TemporaryDirectory() as tmp:
            full_disk_scenario(tmp)
        print(f"{passed} passed, {len(failures)} failed")
        return 1 if failures else 0
    with tempfile.TemporaryDirectory() as tmp:
        srv = Server(tmp)
        st, h = srv.call("GET", "/api/health")
        check(st == 200 and h["status"] == "ok", "health")
        asyncio.run(stream_scenario(srv))
        asyncio.run(stalled_client_scenario(srv))
        asyncio.run(rates_scenario(srv))
        asyncio.run(hostile_inputs_scenario(srv))
        locked_store_scenario(srv)
        # Error classes over real HTTP.
        check(srv.call("PATCH", "/api/rig", b"{oops")[0] == 400, "400 malformed JSON")
        st, p = srv.call("PATCH", "/api/rig", {"payload_kg": -3})
        check(st == 422 and p.get("field") == "payload_kg", "422 names the field")
        check(srv.call("GET", "/api/runs/999")[0] == 404, "404")
        check(srv.call("PUT", "/api/rig", {})[0] == 405, "405")
        check(srv.call("PATCH", "/api/rig", b"{" + b" " * 70000 + b"}")[0] == 413, "413")
        check(srv.call("GET", "/..%2f..%2fetc/passwd")[0] == 404, "no escape from the web root")
        # kill -9 mid-run, restart on the same store.
        st, body = srv.call("POST", "/api/runs")
        killed_run = body["run_id"]
        time.sleep(1.5)
        srv.stop(signal.SIGKILL)
        con = sqlite3.connect(srv.db)
        check(con.execute("PRAGMA integrity_check").fetchone()[0] == "ok", "integrity_check after kill -9")
        stored = con.execute("SELECT COUNT(*) FROM samples WHERE run_id = ?", (killed_run,)).fetchone()[0]
        con.close()
        check(stored > 500, f"committed samples survive kill -9 ({stored})")
        srv2 = Server(tmp)
        st, run = srv2.call("GET", f"/api/runs/{killed_run}")
        check(run["status"] == "interrupted", f"a run left running is interrupted at restart ({run['status']})")
        check(run["sample_count"] == stored, "no sample lost across the restart")
        rc = srv2.stop(signal.SIGINT)
        check(rc == 0, f"clean exit on SIGINT ({rc})")
        # Token.
        srv3 = Server(tmp, "--api-token", "t0k")
        check(srv3.call("POST", "/api/runs")[0] == 401, "401 without the token")
        check(srv3.call("GET", "/api/runs")[0] == 200, "reads need no token")
        check(srv3.call("PATCH", "/api/rig", {"payload_kg": 5}, token="t0k")[0] == 200, "the token opens changes")
        srv3.stop()
        asyncio.run(capacity_scenario(tmp))
    print(f"{passed} passed, {len(failures)} failed")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
