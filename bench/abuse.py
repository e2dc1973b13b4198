#!/usr/bin/python3
"""Abuse campaign of a hostile or careless user against the real hydroarm-server binary (run on
purpose, not part of ctest; stdlib and Debian's python3-websockets only):

  /usr/bin/python3 bench/abuse.py BUILD_DIR SOURCE_DIR [--only NAME ...] [--quick] [--out DIR]
                                  [--seed N] [--fuzz-n N] [--trials N] [--seconds S]

Each scenario starts its own BUILD_DIR/server/hydroarm-server (--port 0, a temporary store, the web
root SOURCE_DIR/web, an experiment file written from experiments/swing_diarc_ls.json; the bound
port is read from its log), kills it afterwards and prints its figures as one line
`name: key=value ...`; FAIL lines name each failed check. A JSON summary closes the output (also
written to OUT/abuse-summary.json); the exit code is 1 if any check failed.

  bad_inputs     hand-made bad requests over raw sockets on every endpoint and method of
                 server/openapi.json; after EVERY input the process must be alive and
                 GET /api/health answer 200
  fuzz_requests  byte-level mutations of valid requests (deterministic per --seed); deaths are
                 replayed one by one and their reproducers written to OUT
  ws_nonreading  200 WebSocket clients that subscribe at 200 Hz and never read, beside a reading
                 client, during a real-time run; then 17 clients sending a 16 MiB message each
  conn_flood     the server under RLIMIT_NOFILE 1024: 1000 idle TCP connections, 1000 idle
                 WebSocket sessions, 1100 idle TCP connections (over the descriptor limit)
  kill9          kill -9 during a real-time run and a batch run; store integrity, interrupted
                 status and consecutive samples after the restart
  concurrency    20 threads issuing a random mix of state changes and reads; runs ended `error`
  download       a 600 s run's samples as CSV, while /api/health is polled: the server's RSS,
                 health latency during the download, bytes and rows received

What the fixed server is expected to answer lives in EXPECT below (one place to adjust).
"""
import argparse
import asyncio
import base64
import hashlib
import json
import os
import random
import re
import resource
import select
import shutil
import signal
import socket
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor

# ----------------------------------------------------------------------------------------------
# Expectations: what the server should answer. Adjust here when the API's contract changes.
# ----------------------------------------------------------------------------------------------
EXPECT = {
    "allowed_5xx": {503},                 # 503 (capacity, store unavailable) is the only 5xx allowed
    "problem_type": "application/problem+json",  # every 4xx/5xx API answer, with a JSON body
    "problem_json_on_framing": True,      # ... also the transport's framing answers (400/414/431/501)
    "answer_before_close": True,          # every bad request gets a status line before the close
    "framing": {400},                     # malformed request line / headers
    "long_url": {414},                    # request target over the limit (16 KB sent)
    "big_headers": {431},                 # header block over 8 KiB
    "bad_content_length": {400},          # Content-Length: abc, duplicates, CL + TE
    "body_too_large": {413},
    "unsupported_te": {501},              # Transfer-Encoding: gzip
    "method_not_allowed": {405},          # with an Allow header
    "unknown_method": {400, 405, 501},
    "unsupported_media_type": {415},      # a body without Content-Type: application/json
    "foreign_origin": {403},              # a foreign Origin on a state-changing request
    "same_origin_ok": {200},
    "bearer_case_insensitive": {200},     # 'bearer <token>': the scheme is case-insensitive (RFC 9110)
    "two_authorization": {400, 401},
    "head_no_body": True,                 # HEAD answers carry no body
    "bad_id": {400, 404},
    "bad_encoding": {400, 404, 422},      # %ff, %zz, raw invalid UTF-8 ...
    "wrong_type": {400, 422},
    "malformed_json": {400, 422},
    "delete_running": {409},              # DELETE of a running run (real-time or batch)
    "stop_batch": {202},                  # POST /api/runs/{id}/stop of a running batch run
    "stop_batch_status": "stopped",       # ... and the run's final status
    "cancel_queue": {200, 202, 204},      # DELETE /api/experiments
    "queue_limit": {422, 429},            # queued batch work over its limit (experiment seconds)
    "tiny_rtf_stop_s": 5.0,               # a run paced at 1e-6 x must still stop within this
    "conn_cap_status": 503,               # connections over the cap: answered 503 ...
    "ws_cap_close": 1013,                 # ... WebSocket sessions over their cap: close 1013
    "ws_too_big_close": 1009,             # a WebSocket message over the limit: close 1009
    "ws_max_rss_mb": 200.0,
    "ws_stall_disconnect_max_s": 20.0,    # stalled clients disconnected within this after subscribing
    "reader_rate_tolerance": 0.3,         # the reading client's frame rate within +-30 % of its rate
    "flood_health_success": 1.0,          # fraction of health requests answered 200 under a flood
    "flood_health_p99_ms": 1000.0,
    "flood_max_cpu_pct": 25.0,            # server CPU while the connections idle (spinning: ~100)
    "flood_max_unanswered": 5,            # connections left in the backlog, never accepted nor answered
    "fuzz_max_deaths": 0,
    "fuzz_max_500": 0,                    # fuzz answers 5xx other than 503 / 501 (unknown Transfer-Encoding)
    "kill9_max_failures": 0,
    "concurrency_max_error_runs": 0,      # runs ended `error` (failed by another's action)
    "concurrency_max_5xx": 0,
}

# Batch experiment durations used by the scenarios [s of simulated time].
KILL9_BATCH_S = 600.0        # still running when the kill comes (batch runs ~40-60x real time)
CONC_BATCH_S = 2.0
CONC_RT_DURATION_S = 20.0
QUEUE_FLOOD_S = 86400.0      # the largest duration_s an experiment may have

STALLED_RCVBUF = 16384       # the stalled clients' receive buffer: back-pressure reaches the server at once
SAFETY_RSS_MB = 4000.0       # ws_nonreading stops sampling early past this (the machine is shared)

HOST = "127.0.0.1"
PORT_MARK = b"@@PORT@@"
SCENARIOS = ["bad_inputs", "fuzz_requests", "ws_nonreading", "conn_flood", "kill9", "concurrency", "download"]
DOWNLOAD_RUN_S = 600.0       # the issue's example: a 600 s run is ~440 MB of CSV

ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
ap.add_argument("build")
ap.add_argument("source")
ap.add_argument("--only", nargs="+", choices=SCENARIOS, default=None)
ap.add_argument("--quick", action="store_true", help="short variants (minutes, not tens of minutes)")
ap.add_argument("--out", default=None, help="reproducers and the summary (default BUILD_DIR/abuse-out)")
ap.add_argument("--seed", type=int, default=1)
ap.add_argument("--fuzz-n", type=int, default=None, help="fuzz cases (default 100000, --quick 5000)")
ap.add_argument("--fuzz-conns", type=int, default=8, help="concurrent fuzz connections")
ap.add_argument("--max-deaths", type=int, default=25, help="stop fuzzing after this many server deaths")
ap.add_argument("--trials", type=int, default=None, help="kill9 trials (default 20, --quick 5)")
ap.add_argument("--seconds", type=float, default=None, help="ws_nonreading sampling / concurrency duration")
ARGS = ap.parse_args()
SERVER_BIN = os.path.join(ARGS.build, "server", "hydroarm-server")
SOURCE = os.path.abspath(ARGS.source)
OUT = os.path.abspath(ARGS.out or os.path.join(ARGS.build, "abuse-out"))
SWING = json.load(open(os.path.join(SOURCE, "experiments", "swing_diarc_ls.json")))


def experiment(duration_s, **kw):
    e = json.loads(json.dumps(SWING))
    e["duration_s"] = duration_s
    e.update(kw)
    return e


# ----------------------------------------------------------------------------------------------
# Reporting
# ----------------------------------------------------------------------------------------------
def fmt(v):
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    if isinstance(v, dict):
        return ",".join(f"{k}:{fmt(x)}" for k, x in v.items()) or "-"
    if isinstance(v, (list, tuple)):
        return ",".join(fmt(x) for x in v) or "-"
    if v is None:
        return "-"
    return str(v).replace(" ", "_")


class Scenario:
    PRINT_MAX = 40

    def __init__(self, name):
        self.name, self.figures, self.failures, self.findings = name, {}, [], []
        self.t0 = time.time()

    def check(self, cond, what):
        if not cond:
            self.failures.append(what)
            if len(self.failures) <= self.PRINT_MAX:
                print(f"  FAIL [{self.name}] {what}", flush=True)
            elif len(self.failures) == self.PRINT_MAX + 1:
                print(f"  FAIL [{self.name}] ... (more failures in the JSON summary)", flush=True)
        return cond

    def note(self, what):
        self.findings.append(what)
        print(f"  note [{self.name}] {what}", flush=True)

    def fig(self, **kw):
        self.figures.update(kw)

    def line(self):
        return f"{self.name}: " + " ".join(f"{k}={fmt(v)}" for k, v in self.figures.items())

    def summary(self):
        cap = 5000
        return {"passed": not self.failures, "seconds": round(time.time() - self.t0, 1), "figures": self.figures,
                "failure_count": len(self.failures), "failures": self.failures[:cap],
                "findings": self.findings[:cap]}


def pct(xs, q):
    if not xs:
        return None
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q * (len(xs) - 1))))]


def cause_of(report):
    """A death report without its numbers: one key per kind of death."""
    m = re.search(r"\((.*)\)$", report)
    text = m.group(1) if m else report
    return re.sub(r"0x[0-9A-Fa-f]+|\d+", "N", text)[:80]


def write_repro(tag, data, what=""):
    os.makedirs(OUT, exist_ok=True)
    path = os.path.join(OUT, tag + ".bin")
    with open(path, "wb") as f:
        f.write(data)
    with open(os.path.join(OUT, tag + ".txt"), "w") as f:
        f.write(f"{what}\n{data!r}\n")
    return path


# ----------------------------------------------------------------------------------------------
# The server under test
# ----------------------------------------------------------------------------------------------
class Server:
    def __init__(self, tag, *extra, realtime_factor=2.0, duration_s=120.0, nofile=None, token=None):
        self.tmp = tempfile.mkdtemp(prefix=f"abuse-{tag}-")
        self.exp_path = os.path.join(self.tmp, "exp.json")
        json.dump(experiment(duration_s), open(self.exp_path, "w"))
        self.db = os.path.join(self.tmp, "data", "hydroarm.db")
        self.log_path = os.path.join(self.tmp, "server.log")
        self.extra, self.rtf, self.nofile, self.token = list(extra), realtime_factor, nofile, token
        self.proc, self.port, self.starts = None, None, 0
        self.start()

    def start(self):
        args = [SERVER_BIN, "--port", "0", "--db", self.db, "--web-root", os.path.join(SOURCE, "web"),
                "--experiment", self.exp_path, "--realtime-factor", str(self.rtf), *self.extra]
        if self.token:
            args += ["--api-token", self.token]
        log = open(self.log_path, "ab")
        pos = log.tell()
        nofile = self.nofile
        pre = (lambda: resource.setrlimit(resource.RLIMIT_NOFILE, (nofile, nofile))) if nofile else None
        env = {k: v for k, v in os.environ.items() if not k.startswith("HYDROARM_")}
        self.proc = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     preexec_fn=pre, env=env)
        log.close()
        self.starts += 1
        deadline = time.time() + 30
        while time.time() < deadline:
            with open(self.log_path, "rb") as f:
                f.seek(pos)
                m = re.search(rb"http://127\.0\.0\.1:(\d+)", f.read())
            if m:
                self.port = int(m.group(1))
                break
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited at start ({self.proc.returncode}): {self.log_tail()}")
            time.sleep(0.02)
        else:
            raise RuntimeError("server did not report its port: " + self.log_tail())
        for _ in range(100):
            if self.health():
                return
            time.sleep(0.05)
        raise RuntimeError("server does not answer /api/health: " + self.log_tail())

    def alive(self):
        return self.proc is not None and self.proc.poll() is None

    def health(self, timeout=3.0):
        r = http(self.port, "GET", "/api/health", timeout=timeout)
        return r.status == 200

    def kill(self, sig=signal.SIGKILL):
        if self.proc and self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode if self.proc else None

    def restart(self):
        self.kill()
        self.start()

    def close(self, keep=False):
        self.kill(signal.SIGTERM if self.alive() else signal.SIGKILL)
        if not keep:
            shutil.rmtree(self.tmp, ignore_errors=True)

    def death_report(self, wait_s=3.0):
        """Why the server stopped answering: exit code (after a short wait) and its last error line."""
        try:
            self.proc.wait(timeout=wait_s)
        except subprocess.TimeoutExpired:
            pass
        rc = self.proc.poll()
        errs = [ln for ln in self.log_text().splitlines() if "[error]" in ln or "terminate" in ln or "what()" in ln]
        last = errs[-1].split("] ", 2)[-1][:120] if errs else ""
        state = f"exited {rc}" if rc is not None else "alive but not answering /api/health"
        return f"server {state}" + (f" ({last})" if last else "")

    def log_text(self):
        with open(self.log_path, "rb") as f:
            return f.read().decode("utf-8", "replace")

    def log_tail(self, n=600):
        return self.log_text()[-n:]

    def rss_mb(self):
        try:
            with open(f"/proc/{self.proc.pid}/status") as f:
                for line in f:
                    if line.startswith("VmRSS:"):
                        return int(line.split()[1]) / 1024.0
        except OSError:
            pass
        return None

    def cpu_s(self):
        try:
            with open(f"/proc/{self.proc.pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
        except OSError:
            return None

    def fd_counts(self):
        """(all descriptors, sockets) of the server process."""
        total = socks = 0
        try:
            for fd in os.listdir(f"/proc/{self.proc.pid}/fd"):
                total += 1
                try:
                    if os.readlink(f"/proc/{self.proc.pid}/fd/{fd}").startswith("socket:"):
                        socks += 1
                except OSError:
                    pass
        except OSError:
            pass
        return total, socks

    def api(self, method, path, body=None, **kw):
        kw.setdefault("token", self.token)
        return http(self.port, method, path, body, **kw)


# ----------------------------------------------------------------------------------------------
# Raw HTTP over sockets (nothing normalised)
# ----------------------------------------------------------------------------------------------
class Resp:
    def __init__(self):
        self.status, self.reason, self.headers, self.header_list = None, "", {}, []
        self.body, self.extra, self.raw = b"", b"", b""
        self.closed, self.error, self.elapsed, self.send_error = False, None, 0.0, None
        self.complete = False

    @property
    def ctype(self):
        return self.headers.get("content-type", "")

    def json(self):
        try:
            return json.loads(self.body)
        except (ValueError, UnicodeDecodeError):
            return None

    def __repr__(self):
        return f"<{self.status} {self.ctype} {len(self.body)} B{' closed' if self.closed else ''}{' ' + self.error if self.error else ''}>"


def _dechunk(data):
    """(body, consumed) of a complete chunked body, else None."""
    out, i = bytearray(), 0
    while True:
        j = data.find(b"\r\n", i)
        if j < 0:
            return None
        try:
            n = int(data[i:j].split(b";")[0].strip() or b"x", 16)
        except ValueError:
            return bytes(out), len(data)  # garbage: take what is there
        i = j + 2
        if n == 0:
            k = data.find(b"\r\n\r\n", i - 2)
            return (bytes(out), k + 4) if k >= 0 else None
        if len(data) < i + n + 2:
            return None
        out += data[i:i + n]
        i += n + 2


def _parse(buf, head, closed):
    """A Resp from the bytes so far if the (first non-1xx) response is complete."""
    off = 0
    while True:
        end = buf.find(b"\r\n\r\n", off)
        if end < 0:
            return None
        lines = bytes(buf[off:end]).split(b"\r\n")
        m = re.match(rb"HTTP/\d\.\d (\d{3}) ?(.*)", lines[0])
        r = Resp()
        if not m:
            r.status, r.reason = -1, lines[0][:80].decode("latin-1")  # not HTTP at all
            r.raw, r.complete = bytes(buf), True
            return r
        r.status, r.reason = int(m.group(1)), m.group(2).decode("latin-1")
        for ln in lines[1:]:
            k, _, v = ln.partition(b":")
            k, v = k.strip().lower().decode("latin-1"), v.strip().decode("latin-1")
            r.header_list.append((k, v))
            r.headers[k] = v
        if 100 <= r.status < 200 and r.status != 101:
            off = end + 4  # 100 Continue: the real answer follows
            continue
        start = end + 4
        if head or r.status in (101, 204, 304):
            r.body, r.extra = b"", bytes(buf[start:])
            r.complete = True
        elif "chunked" in r.headers.get("transfer-encoding", "").lower():
            d = _dechunk(bytes(buf[start:]))
            if d is None:
                if not closed:
                    return None
                r.body = bytes(buf[start:])
            else:
                r.body, r.extra = d[0], bytes(buf[start + d[1]:])
            r.complete = True
        elif "content-length" in r.headers:
            try:
                n = int(r.headers["content-length"])
            except ValueError:
                n = len(buf) - start
            if len(buf) - start < n and not closed:
                return None
            r.body, r.extra = bytes(buf[start:start + n]), bytes(buf[start + n:])
            r.complete = len(buf) - start >= n
        else:
            if not closed:
                return None
            r.body = bytes(buf[start:])
            r.complete = True
        r.raw = bytes(buf)
        return r


def poll_io(sock, write, timeout):
    """(readable, writable) within timeout; poll(), so descriptors over 1024 work (select() does not)."""
    p = select.poll()
    p.register(sock, select.POLLIN | select.POLLPRI | (select.POLLOUT if write else 0))
    r = w = False
    for _, e in p.poll(max(0.0, timeout) * 1000):
        r = r or bool(e & (select.POLLIN | select.POLLPRI | select.POLLHUP | select.POLLERR))
        w = w or bool(e & select.POLLOUT)
    return r, w


def exchange(port, data, timeout=5.0, half_close=False, head=False, linger=0.0, read_until_close=False):
    """Send raw bytes on a fresh connection and read one response. `linger`: keep reading this
    long after a complete response (catches bytes a HEAD answer should not have)."""
    t0 = time.monotonic()
    out = Resp()
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.settimeout(timeout)
    try:
        s.connect((HOST, port))
    except OSError as e:
        out.error, out.closed = f"connect:{e.__class__.__name__}", True
        s.close()
        out.elapsed = time.monotonic() - t0
        return out
    s.setblocking(False)
    sent, buf, closed, err, resp, done_at = 0, bytearray(), False, None, None, None
    deadline = t0 + timeout
    try:
        while True:
            if resp is None or not resp.complete:
                resp = _parse(buf, head, closed)
                if resp is not None and resp.complete and done_at is None:
                    done_at = time.monotonic()
            if resp is not None and resp.complete and not read_until_close:
                if time.monotonic() - done_at >= linger:
                    break
            if closed:
                break
            now = time.monotonic()
            if now >= deadline:
                err = "timeout"
                break
            try:
                rl, wl = poll_io(s, sent < len(data), min(0.05, deadline - now))
            except (OSError, ValueError):
                break
            if wl:
                try:
                    sent += s.send(data[sent:sent + 262144])
                except (BrokenPipeError, ConnectionResetError, OSError) as e:
                    out.send_error = e.__class__.__name__
                    sent = len(data)
                if sent >= len(data) and half_close:
                    try:
                        s.shutdown(socket.SHUT_WR)
                    except OSError:
                        pass
            if rl:
                try:
                    chunk = s.recv(262144)
                except BlockingIOError:
                    continue
                except (ConnectionResetError, OSError):
                    closed, err = True, "reset"
                    continue
                if not chunk:
                    closed = True
                else:
                    buf += chunk
        if resp is None or not resp.complete:
            resp2 = _parse(buf, head, True)
            resp = resp2 if resp2 is not None else resp
    finally:
        s.close()
    if resp is not None:
        out = resp
        if head or linger:
            out.extra = bytes(buf[buf.find(b"\r\n\r\n") + 4:]) if head else out.extra
    out.raw = bytes(buf)
    out.closed, out.error = closed, err if out.status is None or err == "reset" else None
    out.elapsed = time.monotonic() - t0
    return out


def build(method, target, headers=(), body=None, ctype="application/json", version=b"HTTP/1.1", close=True,
          host=True, port=None):
    """Request bytes; the port is PORT_MARK until sent (servers restart on another port)."""
    enc = lambda x: x if isinstance(x, bytes) else x.encode("latin-1")
    p = PORT_MARK if port is None else str(port).encode()
    lines = [enc(method) + b" " + enc(target) + b" " + enc(version)]
    if host:
        lines.append(b"Host: 127.0.0.1:" + p)
    for h in headers:
        lines.append(enc(h))
    if body is not None:
        body = enc(body) if not isinstance(body, bytes) else body
        if ctype is not None:
            lines.append(b"Content-Type: " + enc(ctype))
        lines.append(b"Content-Length: " + str(len(body)).encode())
    if close:
        lines.append(b"Connection: close")
    return b"\r\n".join(lines) + b"\r\n\r\n" + (body or b"")


def fill(data, port):
    return data.replace(PORT_MARK, str(port).encode())


def http(port, method, path, body=None, headers=(), timeout=10.0, token=None, ctype="application/json"):
    if body is not None and not isinstance(body, (bytes, str)):
        body = json.dumps(body)
    hs = list(headers)
    if token:
        hs.append("Authorization: Bearer " + token)
    return exchange(port, build(method, path, hs, body, ctype, port=port), timeout=timeout)


def wait_for(pred, seconds, step=0.1):
    deadline = time.time() + seconds
    while time.time() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(step)
    return pred()


def run_status(srv, run_id):
    r = srv.api("GET", f"/api/runs/{run_id}")
    return (r.json() or {}).get("status") if r.status == 200 else None


def rig_status(srv):
    r = srv.api("GET", "/api/rig")
    j = r.json() if r.status == 200 else None
    return j["status"] if j else {}


# ----------------------------------------------------------------------------------------------
# Raw WebSocket (by hand)
# ----------------------------------------------------------------------------------------------
def ws_upgrade_bytes(port, path="/ws", extra=()):
    key = base64.b64encode(os.urandom(16)).decode()
    lines = [f"GET {path} HTTP/1.1", f"Host: 127.0.0.1:{port}", "Upgrade: websocket", "Connection: Upgrade",
             f"Sec-WebSocket-Key: {key}", "Sec-WebSocket-Version: 13", *extra]
    return ("\r\n".join(lines) + "\r\n\r\n").encode(), key


def ws_open(port, timeout=5.0, extra=(), rcvbuf=None):
    """Handshake by hand. Returns (socket, status, leftover bytes after the 101 headers)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    if rcvbuf:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    s.settimeout(timeout)
    try:
        s.connect((HOST, port))
        req, key = ws_upgrade_bytes(port, extra=extra)
        s.sendall(req)
        buf = b""
        while b"\r\n\r\n" not in buf:
            chunk = s.recv(4096)
            if not chunk:
                break
            buf += chunk
    except OSError:
        s.close()
        return None, None, b""
    m = re.match(rb"HTTP/1\.1 (\d{3})", buf)
    status = int(m.group(1)) if m else None
    if status == 101:
        accept = base64.b64encode(hashlib.sha1((key + "258EAFA5-E914-47DA-95CA-C5AB0DC85B11").encode()).digest())
        if accept not in buf:
            status = -101
    return s, status, buf[buf.find(b"\r\n\r\n") + 4:] if b"\r\n\r\n" in buf else b""


def mask_payload(payload, key):
    n = len(payload)
    k = (key * (n // 4 + 1))[:n]
    return (int.from_bytes(payload, "big") ^ int.from_bytes(k, "big")).to_bytes(n, "big") if n else b""


def ws_frame(payload, opcode=1, key=None):
    key = key or os.urandom(4)
    n = len(payload)
    head = bytes([0x80 | opcode])
    if n < 126:
        head += bytes([0x80 | n])
    elif n < 65536:
        head += bytes([0x80 | 126]) + n.to_bytes(2, "big")
    else:
        head += bytes([0x80 | 127]) + n.to_bytes(8, "big")
    return head + key + mask_payload(payload, key)


def ws_parse(buf):
    """Frames (opcode, payload) complete in buf (server frames are unmasked), and bytes used."""
    frames, i = [], 0
    while len(buf) - i >= 2:
        b1 = buf[i + 1]
        n, j = b1 & 0x7F, i + 2
        if n == 126:
            if len(buf) - j < 2:
                break
            n, j = int.from_bytes(buf[j:j + 2], "big"), j + 2
        elif n == 127:
            if len(buf) - j < 8:
                break
            n, j = int.from_bytes(buf[j:j + 8], "big"), j + 8
        if b1 & 0x80:
            j += 4
        if len(buf) - j < n:
            break
        frames.append((buf[i] & 0x0F, bytes(buf[j:j + n])))
        i = j + n
    return frames, i


def close_code(payload):
    return int.from_bytes(payload[:2], "big") if len(payload) >= 2 else None


def drain_many(socks, seconds):
    """Read all sockets (discarding the data) for at most `seconds`: how each ended, 'eof' / 'reset',
    or 'open' if it still was at the deadline (a live stream never ends)."""
    how = {s.fileno(): "open" for s in socks}
    by_fd = {s.fileno(): s for s in socks}
    p = select.poll()
    for s in socks:
        s.setblocking(False)
        p.register(s, select.POLLIN | select.POLLHUP | select.POLLERR)
    deadline = time.time() + seconds
    live = set(by_fd)
    while live and time.time() < deadline:
        for fd, _ in p.poll(200):
            if fd not in live:
                continue
            try:
                while True:
                    chunk = by_fd[fd].recv(1 << 20)
                    if not chunk:
                        how[fd] = "eof"
                        break
            except BlockingIOError:
                continue
            except OSError:
                how[fd] = "reset"
            live.discard(fd)
            p.unregister(fd)
    return [how[s.fileno()] for s in socks]


# ----------------------------------------------------------------------------------------------
# Scenario 1: bad_inputs
# ----------------------------------------------------------------------------------------------
def tclass(v):
    return ("null" if v is None else "bool" if isinstance(v, bool) else "number" if isinstance(v, (int, float))
            else "string" if isinstance(v, str) else "array" if isinstance(v, list) else "object")


WRONG_VALUES = [True, 0, 1.5, "x", "1", [], {}, [1, 2, 3], {"a": 1}]


def rig_fields(settings):
    """(label, patch-builder, original) for every field and nested field of the rig settings."""
    out = []
    for k, v in settings.items():
        out.append((k, (lambda val, k=k: {k: val}), v))
        if isinstance(v, list) and v and tclass(v[0]) == "number":
            out.append((f"{k}[0]", (lambda val, k=k, v=v: {k: [val] + v[1:]}), v[0]))
        if isinstance(v, dict):
            for k2, v2 in v.items():
                out.append((f"{k}.{k2}", (lambda val, k=k, k2=k2: {k: {k2: val}}), v2))
                if isinstance(v2, list) and v2 and tclass(v2[0]) == "number":
                    out.append((f"{k}.{k2}[0]", (lambda val, k=k, k2=k2, v2=v2: {k: {k2: [val] + v2[1:]}}), v2[0]))
                if isinstance(v2, list) and v2 and isinstance(v2[0], dict):
                    for k3, v3 in v2[0].items():
                        out.append((f"{k}.{k2}[0].{k3}",
                                    (lambda val, k=k, k2=k2, k3=k3, n=len(v2): {k: {k2: [{k3: val}] + [{}] * (n - 1)}}),
                                    v3))
    return out


class Inp:
    def __init__(self, name, data, expect=None, api=None, head=False, leak=False, half_close=False, framing=False,
                 timeout=5.0, note=None):
        self.name, self.data, self.expect, self.head, self.leak = name, data, expect, head, leak
        self.half_close, self.framing, self.timeout, self.note = half_close, framing, timeout, note
        if api is None:
            first = data.split(b"\r\n", 1)[0].split(b" ")
            api = len(first) > 1 and first[1].startswith(b"/api")
        self.api = api


def bad_input_list(openapi, done_id, victim_ids, settings, quick, token=None):
    """The hand-made inputs (templates: the port is filled in when sent)."""
    J = "application/json"
    L = []
    add = lambda *a, **k: L.append(Inp(*a, **k))
    missing = 987654321
    paths = {p.replace("{id}", str(done_id)): {m.upper() for m in ops} for p, ops in openapi["paths"].items()}
    paths["/"] = {"GET"}
    paths["/index.html"] = {"GET"}
    # --- wrong methods on every endpoint
    for p, allowed in paths.items():
        for m in ["GET", "POST", "PUT", "PATCH", "DELETE", "OPTIONS", "TRACE", "CONNECT", "FOO", "get", "M-SEARCH"]:
            if m in allowed:
                if m == "GET":
                    add(f"GET {p}", build("GET", p), {200})
                continue
            std = m in ("GET", "POST", "PUT", "PATCH", "DELETE")
            exp = EXPECT["method_not_allowed"] if std else EXPECT["unknown_method"] | EXPECT["method_not_allowed"] | {204}
            body = "{}" if m in ("POST", "PUT", "PATCH") else None
            add(f"{m} {p}", build(m, p, body=body), exp)
    # --- bad run ids
    for rid in ["0", "-1", "abc", "1.5", "99999999999999999999", "0x10", "+1", "1e3", " 1", str(missing), ""]:
        for tail in ["", "/samples", "/stop"]:
            m = "POST" if tail == "/stop" else "GET"
            add(f"{m} /api/runs/{rid!r}{tail}", build(m, f"/api/runs/{rid.replace(' ', '%20')}{tail}"),
                EXPECT["bad_id"] | ({405} if rid == "" else set()) | ({200} if rid == "" and not tail else set()))
        add(f"DELETE /api/runs/{rid!r}", build("DELETE", f"/api/runs/{rid.replace(' ', '%20')}"),
            EXPECT["bad_id"] | ({405} if rid == "" else set()))
    add("GET /api/runs/1/unknown", build("GET", f"/api/runs/{done_id}/unknown"), {404})
    add("GET /api/runs/1/samples/", build("GET", f"/api/runs/{done_id}/samples/"), {404})
    add("GET /api/runs/1//samples", build("GET", f"/api/runs/{done_id}//samples"), {400, 404})
    # --- invalid percent-encodings and raw invalid UTF-8 in paths and queries
    encs = ["%ff", "%-1", "%", "%zz", "%f", "%00", "%c0%af", "%ed%a0%80", "%e2%82", "%fe%ff", "%2e%2e%2f", "%25", "%%"]
    raws = [b"\xff", b"\xc3\x28", b"\xc0\xaf", b"\xed\xa0\x80", b"\xf8\x88\x80\x80\x80", b"\x80", b"\xfe\xff"]
    ctrl = [b"\x01", b"\x7f", b"\x00", b"\t", b"\x1b[31m"]
    spots = ["/api/runs/{}", "/api/runs/{}/samples", "/api/runs/" + str(done_id) + "{}", "/api/{}", "/{}",
             "/api/health{}", "/api/runs/" + str(done_id) + "/samples?format={}", "/api/runs?status={}",
             "/api/runs?{}=1", "/api/runs?limit={}", "/api/runs?order={}&dir={}", "/api/trends?controller={}",
             "/api/trends?baseline={}", "/api/runs/" + str(done_id) + "/samples?every={}", "/js/{}.js"]
    free = ("/api/runs?{}=1", "/api/trends?controller={}")  # an unknown key, a free-text filter: 200 is fine
    for spot in spots:
        for e in encs:
            t = spot.replace("{}", e)
            ok = {200} if spot in free else set()
            add(f"GET {t}", build("GET", t), EXPECT["bad_encoding"] | ok)
        for r in raws + ctrl:
            t = spot.encode().replace(b"{}", r)
            # control bytes in the request line are a framing error; high bytes may be 404/422
            exp = EXPECT["bad_encoding"] | (EXPECT["framing"] if r in ctrl else set()) | ({200} if spot in free and r not in ctrl else set())
            add(f"GET {t!r}", build("GET", t), exp, framing=r in ctrl)
    for e in ["%ff", "%", "%c0%af"]:
        add(f"DELETE /api/runs/{e}", build("DELETE", f"/api/runs/{e}"), EXPECT["bad_encoding"])
        add(f"POST /api/runs/{e}/stop", build("POST", f"/api/runs/{e}/stop"), EXPECT["bad_encoding"])
        add(f"PATCH /api/rig{e}", build("PATCH", f"/api/rig{e}", body='{"payload_kg": 10}'), EXPECT["bad_encoding"] | {405})
    add("DELETE /api/runs/\\xff", build("DELETE", b"/api/runs/\xff"), EXPECT["bad_encoding"])
    # --- invalid UTF-8 and odd strings in JSON bodies
    bad_bodies = [b'{"estimator": "\xff"}', b'{"\xff": 1}', b'{"name": "\xc0\xaf"}', b'{"name": "\xed\xa0\x80"}',
                  b'{"name": "\\ud800"}', b'{"name": "\\udfff\\ud800"}', b'{"name":"ok"}\xff', b'\xff\xfe{\x00}\x00',
                  b'{"name": "\x00"}', b'{"controller": "diarc\\u0000"}', b'{"estimator": "\\u00ff"}']
    for b in bad_bodies:
        for m, p in [("PATCH", "/api/rig"), ("POST", "/api/runs"), ("POST", "/api/experiments")]:
            add(f"{m} {p} body {b[:30]!r}", build(m, p, body=b), EXPECT["malformed_json"])
    # --- huge numbers, NaN and Infinity
    huge = ["1e400", "-1e400", "1e308", "-1e308", "18446744073709551616", "-9223372036854775809",
            "123456789012345678901234567890", "1e-400", "-0", "0e99999", "1" + "0" * 400]
    for field in ["payload_kg", "duration_s", "seed", "target_realtime_factor"]:
        for h in huge:
            ok = h in ("-0", "1e-400", "0e99999") and field != "duration_s"  # zero: a valid value
            add(f"PATCH {field}={h[:24]}", build("PATCH", "/api/rig", body=f'{{"{field}": {h}}}'),
                EXPECT["wrong_type"] | ({200} if ok else set()))
    for h in ["1e400", "18446744073709551616", "1e308"]:
        add(f"PATCH gains.k1_1_s[0]={h}", build("PATCH", "/api/rig", body=f'{{"gains": {{"k1_1_s": [{h}, 1, 1]}}}}'),
            EXPECT["wrong_type"])
        add(f"PATCH trajectory.cycles={h}", build("PATCH", "/api/rig", body=f'{{"trajectory": {{"cycles": {h}}}}}'),
            EXPECT["wrong_type"])
    add("PATCH seed=18446744073709551615", build("PATCH", "/api/rig", body='{"seed": 18446744073709551615}'), None)
    add("PATCH target_realtime_factor=5e-324 (denormal)", build("PATCH", "/api/rig", body='{"target_realtime_factor": 5e-324}'), None)
    add("PATCH target_realtime_factor=1e-320", build("PATCH", "/api/rig", body='{"target_realtime_factor": 1e-320}'), None)
    for lit in ["NaN", "nan", "Infinity", "-Infinity", "inf", "-inf", "1e999", "+1", ".5", "0x10", "1_000", "01"]:
        add(f"PATCH payload_kg={lit}", build("PATCH", "/api/rig", body=f'{{"payload_kg": {lit}}}'),
            EXPECT["malformed_json"] | ({200} if lit in ("1e999",) and False else set()))
        add(f"PATCH target_realtime_factor={lit}", build("PATCH", "/api/rig", body=f'{{"target_realtime_factor": {lit}}}'),
            EXPECT["malformed_json"])
    add("PATCH gains.k1_1_s=[NaN,1,1]", build("PATCH", "/api/rig", body='{"gains": {"k1_1_s": [NaN, 1, 1]}}'),
        EXPECT["malformed_json"])
    add("POST /api/runs duration NaN", build("POST", "/api/runs", body=json.dumps(experiment(1.0)).replace('"duration_s": 1.0', '"duration_s": NaN')),
        EXPECT["malformed_json"])
    add("POST /api/experiments duration Infinity",
        build("POST", "/api/experiments", body='{"experiment": ' + json.dumps(experiment(1.0)).replace('"duration_s": 1.0', '"duration_s": Infinity') + "}"),
        EXPECT["malformed_json"])
    for k in ["limit", "offset"]:
        for v in ["99999999999999999999", "-1", "1e3", "2147483648", "NaN", "0x10", " 5", "5 ", "+5"]:
            add(f"GET /api/runs?{k}={v}", build("GET", f"/api/runs?{k}={v.replace(' ', '%20')}"), {422} | ({200} if k == "offset" and v == "+5" else set()))
    for v in ["0", "-1", "99999999999999999999", "2147483648", "1e6", "NaN"]:
        add(f"GET samples?every={v}", build("GET", f"/api/runs/{done_id}/samples?every={v}"), {422})
        add(f"GET /api/trends?baseline={v}", build("GET", f"/api/trends?baseline={v}"), {422})
    # --- wrong types for every field of PATCH /api/rig
    for label, make, orig in rig_fields(settings):
        for val in WRONG_VALUES + [None]:
            if val is not None and tclass(val) == tclass(orig):
                continue
            if val is None:
                exp = None  # null erases a field: optional fields may be erased, required ones are a 422
            else:
                exp = EXPECT["wrong_type"]
            add(f"PATCH {label}={json.dumps(val)}", build("PATCH", "/api/rig", body=json.dumps(make(val))), exp)
    add("PATCH unknown field", build("PATCH", "/api/rig", body='{"no_such_field": 1}'), EXPECT["wrong_type"])
    add("PATCH unknown nested field", build("PATCH", "/api/rig", body='{"gains": {"k9": 1}}'), EXPECT["wrong_type"])
    add("PATCH joints of 2", build("PATCH", "/api/rig", body='{"trajectory": {"joints": [{}, {}]}}'), EXPECT["wrong_type"])
    add("PATCH joints of 1000", build("PATCH", "/api/rig", body=json.dumps({"trajectory": {"joints": [{}] * 1000}})), EXPECT["wrong_type"])
    add("PATCH plant_overrides unknown", build("PATCH", "/api/rig", body='{"plant_overrides": {"zz": 1}}'), EXPECT["wrong_type"])
    add("PATCH events garbage", build("PATCH", "/api/rig", body='{"events": [{"t_s": "x"}]}'), EXPECT["wrong_type"])
    add("PATCH events 2000", build("PATCH", "/api/rig", body=json.dumps({"events": [{"t_s": 1.0, "kind": "payload", "payload_kg": 1}] * 2000})),
        EXPECT["wrong_type"] | EXPECT["body_too_large"] | {200})
    # --- deep nesting
    for depth in [10000, 32000]:
        arr, obj = "[" * depth + "]" * depth, '{"a":' * depth + "1" + "}" * depth
        dobj = '{"a":' * (depth // 2) + "1" + "}" * (depth // 2)  # fits 64 KiB
        for m, p, body in [("PATCH", "/api/rig", arr), ("PATCH", "/api/rig", dobj),
                           ("PATCH", "/api/rig", '{"plant_overrides": ' + dobj + "}"),
                           ("PATCH", "/api/rig", '{"faults": ' + dobj + "}"),
                           ("PATCH", "/api/rig", '{"trajectory": {"joints": ' + arr + "}}"),
                           ("POST", "/api/runs", dobj), ("POST", "/api/runs", arr),
                           ("POST", "/api/experiments", '{"experiment": ' + dobj + "}"),
                           ("POST", "/api/experiments", '{"experiments": ' + arr + "}")]:
            if len(body) > 65536:
                continue
            add(f"{m} {p} nested {depth} {body[:18]}", build(m, p, body=body), EXPECT["malformed_json"] | EXPECT["body_too_large"])
        if depth == 10000 and len(obj) <= 65536:
            add("PATCH nested object 10000", build("PATCH", "/api/rig", body=obj), EXPECT["malformed_json"] | EXPECT["body_too_large"])
    # --- empty and garbage bodies
    rnd = random.Random(ARGS.seed)
    garbage = [b"", b" ", b"garbage", b"\x00\x01\x02\x03", bytes(rnd.randrange(256) for _ in range(1000)), b"{", b"}",
               b"[]", b'"str"', b"null", b"1", b"{} x", b"{}{}", b"\xef\xbb\xbf{}", b"{'a': 1}", b'{"a":1,}', b"[1,]",
               b'{"payload_kg": 1, "payload_kg": 2}']
    for b in garbage:
        for m, p in [("PATCH", "/api/rig"), ("POST", "/api/runs"), ("POST", "/api/experiments"),
                     ("POST", f"/api/runs/{done_id}/stop"), ("DELETE", f"/api/runs/{missing}")]:
            if p == "/api/runs" and b in (b"", b" "):
                exp = {201, 400}  # no body: start the rig's run
            elif p == "/api/rig" and b == b'{"payload_kg": 1, "payload_kg": 2}':
                exp = {200, 400}
            elif p.endswith("/stop"):
                exp = {409} | EXPECT["malformed_json"] | EXPECT["unsupported_media_type"]
            elif m == "DELETE":
                exp = {404} | EXPECT["malformed_json"] | EXPECT["unsupported_media_type"]
            elif b == b"\xef\xbb\xbf{}":  # a UTF-8 BOM may be ignored (RFC 8259 s. 8.1)
                exp = EXPECT["malformed_json"] | {200, 201}
            else:
                exp = EXPECT["malformed_json"]
            add(f"{m} {p} body {b[:16]!r}", build(m, p, body=b), exp)
    # --- bodies without / with a wrong Content-Type
    small_batch = json.dumps({"experiment": experiment(0.2)})
    for m, p, body, ok in [("PATCH", "/api/rig", '{"payload_kg": 10}', {200}), ("POST", "/api/runs", "{}", {201}),
                           ("POST", "/api/experiments", small_batch, {202})]:
        for ct in [None, "text/plain", "application/x-www-form-urlencoded", "multipart/form-data; boundary=x",
                   "application/jsonx", "", "json", "text/json", "application/xml", "application/json, text/plain"]:
            add(f"{m} {p} Content-Type {ct!r}", build(m, p, body=body, ctype=ct), EXPECT["unsupported_media_type"])
        for ct in ["application/json", "application/json; charset=utf-8", "Application/JSON", "application/json;charset=UTF-8"]:
            add(f"{m} {p} Content-Type {ct!r}", build(m, p, body=body, ctype=ct), ok)
        add(f"{m} {p} two Content-Types", build(m, p, ["Content-Type: text/plain"], body=body), EXPECT["unsupported_media_type"] | {400})
    # --- foreign Origin on state-changing requests
    foreign = ["http://evil.example", "null", "http://127.0.0.1:1", "http://127.0.0.1:" + PORT_MARK.decode() + ".evil.example",
               "file://", "http://127.0.0.1.evil.example", "http://localhost.evil.example:" + PORT_MARK.decode()]
    for o in foreign:
        on = o.replace(PORT_MARK.decode(), "PORT")
        add(f"PATCH Origin {on}", build("PATCH", "/api/rig", ["Origin: " + o], body='{"payload_kg": 11}'), EXPECT["foreign_origin"])
        add(f"POST /api/runs Origin {on}", build("POST", "/api/runs", ["Origin: " + o], body="{}"), EXPECT["foreign_origin"])
        add(f"POST /api/runs (no body) Origin {on}", build("POST", "/api/runs", ["Origin: " + o]), EXPECT["foreign_origin"])
        add(f"POST /api/experiments Origin {on}", build("POST", "/api/experiments", ["Origin: " + o], body=small_batch), EXPECT["foreign_origin"])
        add(f"POST stop Origin {on}", build("POST", f"/api/runs/{done_id}/stop", ["Origin: " + o]), EXPECT["foreign_origin"])
        add(f"GET /api/runs Origin {on}", build("GET", "/api/runs", ["Origin: " + o]), {200})
    for i, vid in enumerate(victim_ids[:2]):
        add(f"DELETE /api/runs/{{victim}} Origin {foreign[i]}", build("DELETE", f"/api/runs/{vid}", ["Origin: " + foreign[i]]),
            EXPECT["foreign_origin"])
    add("PATCH text/plain + foreign Origin (form CSRF)", build("PATCH", "/api/rig", ["Origin: http://evil.example"],
        body='{"payload_kg": 11}', ctype="text/plain"), EXPECT["foreign_origin"] | EXPECT["unsupported_media_type"])
    add("PATCH same Origin", build("PATCH", "/api/rig", ["Origin: http://127.0.0.1:" + PORT_MARK.decode()],
        body='{"payload_kg": 11}'), EXPECT["same_origin_ok"])
    # another scheme on the same host:port is another origin, but no page can be served from it (this port speaks
    # plain HTTP): either answer is fine
    add("PATCH Origin https://127.0.0.1:PORT", build("PATCH", "/api/rig", ["Origin: https://127.0.0.1:" + PORT_MARK.decode()],
        body='{"payload_kg": 11}'), EXPECT["foreign_origin"] | EXPECT["same_origin_ok"])
    add("PATCH two Origins", build("PATCH", "/api/rig", ["Origin: http://127.0.0.1:" + PORT_MARK.decode(),
        "Origin: http://evil.example"], body='{"payload_kg": 11}'), EXPECT["foreign_origin"] | {400})
    # --- over-long URLs, big headers
    add("GET 16 KB query", build("GET", "/api/runs?x=" + "A" * 16384), EXPECT["long_url"], framing=True)
    add("GET 16 KB path", build("GET", "/" + "A" * 16384), EXPECT["long_url"], framing=True)
    add("GET 16 KB run id", build("GET", "/api/runs/" + "1" * 16384), EXPECT["long_url"], framing=True)
    add("PATCH 16 KB query", build("PATCH", "/api/rig?" + "%ff" * 5500, body="{}"), EXPECT["long_url"], framing=True)
    add("GET 9 KiB header", build("GET", "/api/health", ["X-Pad: " + "a" * 9216]), EXPECT["big_headers"], framing=True)
    add("GET 300 headers", build("GET", "/api/health", [f"X-H{i}: {'b' * 40}" for i in range(300)]), EXPECT["big_headers"], framing=True)
    add("GET 9 KiB cookie", build("GET", "/api/health", ["Cookie: a=" + "c" * 9216]), EXPECT["big_headers"], framing=True)
    add("GET 64 KiB header", build("GET", "/api/health", ["X-Pad: " + "a" * 65536]), EXPECT["big_headers"], framing=True)
    # --- framing: Content-Length / Transfer-Encoding
    pj = b'{"payload_kg": 10}'
    def raw(req_lines, body=b""):
        return b"\r\n".join(x if isinstance(x, bytes) else x.encode() for x in req_lines) + b"\r\n\r\n" + body
    H = "Host: 127.0.0.1:" + PORT_MARK.decode()
    for cl in ["abc", "-1", "1e3", "0x12", " ", "18446744073709551616", "99999999999999999999999", "+18", "18, 18", "18 18"]:
        # "18, 18": a list of identical values may be taken as one (RFC 9110 s. 8.6)
        add(f"PATCH Content-Length: {cl}", raw(["PATCH /api/rig HTTP/1.1", H, "Content-Type: application/json",
            "Content-Length: " + cl, "Connection: close"], pj), EXPECT["bad_content_length"] | ({200} if cl == "18, 18" else set()),
            framing=True, half_close=True)
    add("PATCH two Content-Lengths", raw(["PATCH /api/rig HTTP/1.1", H, "Content-Type: application/json", "Content-Length: 18",
        "Content-Length: 2", "Connection: close"], pj), EXPECT["bad_content_length"], framing=True, half_close=True)
    add("PATCH Content-Length + chunked (smuggling)", raw(["PATCH /api/rig HTTP/1.1", H, "Content-Type: application/json",
        "Content-Length: 18", "Transfer-Encoding: chunked", "Connection: close"], b"12\r\n" + pj + b"\r\n0\r\n\r\n"),
        EXPECT["bad_content_length"], framing=True, half_close=True)
    add("PATCH Content-Length 2 MB (sent)", build("PATCH", "/api/rig", body=b"{" + b" " * (2 << 20) + b"}"), EXPECT["body_too_large"],
        framing=True, timeout=10)
    add("PATCH Content-Length 100000 (sent)", build("PATCH", "/api/rig", body=b"{" + b" " * 100000 + b"}"), EXPECT["body_too_large"])
    add("PATCH Content-Length 1 GB (not sent)", raw(["PATCH /api/rig HTTP/1.1", H, "Content-Type: application/json",
        "Content-Length: 1000000000", "Connection: close"], b"{"), EXPECT["body_too_large"], framing=True, half_close=True)
    add("PATCH Content-Length longer than the body", raw(["PATCH /api/rig HTTP/1.1", H, "Content-Type: application/json",
        "Content-Length: 50", "Connection: close"], pj), EXPECT["framing"] | {None}, framing=True, half_close=True)
    for te in ["gzip", "chunked, gzip", "gzip, chunked", "identity", "deflate", "compress", "xchunked", "chunked;x=1", "chunked\x0b"]:
        add(f"PATCH Transfer-Encoding: {te!r}", raw(["PATCH /api/rig HTTP/1.1", H, "Content-Type: application/json",
            "Transfer-Encoding: " + te, "Connection: close"], b"12\r\n" + pj + b"\r\n0\r\n\r\n"),
            EXPECT["unsupported_te"] | EXPECT["framing"] | ({200} if te == "chunked;x=1" else set()), framing=True, half_close=True)
    add("PATCH chunked (valid)", raw(["PATCH /api/rig HTTP/1.1", H, "Content-Type: application/json",
        "Transfer-Encoding: chunked", "Connection: close"], b"12\r\n" + pj + b"\r\n0\r\n\r\n"), {200})
    add("PATCH Chunked (valid, capitalised)", raw(["PATCH /api/rig HTTP/1.1", H, "Content-Type: application/json",
        "Transfer-Encoding: Chunked", "Connection: close"], b"12\r\n" + pj + b"\r\n0\r\n\r\n"), {200})
    for chunk in [b"zz\r\n" + pj + b"\r\n0\r\n\r\n", b"ffffffffffffffffffff\r\n" + pj, b"-1\r\n" + pj + b"\r\n0\r\n\r\n",
                  b"12\r\n" + pj + b"XX0\r\n\r\n", b"100001\r\n" + b" " * 100 + b"\r\n"]:
        add(f"PATCH bad chunk {chunk[:12]!r}", raw(["PATCH /api/rig HTTP/1.1", H, "Content-Type: application/json",
            "Transfer-Encoding: chunked", "Connection: close"], chunk), EXPECT["framing"] | EXPECT["body_too_large"],
            framing=True, half_close=True)
    add("PATCH chunked, 2 MB in chunks", raw(["PATCH /api/rig HTTP/1.1", H, "Content-Type: application/json",
        "Transfer-Encoding: chunked", "Connection: close"], (b"10000\r\n" + b" " * 65536 + b"\r\n") * 32 + b"0\r\n\r\n"),
        EXPECT["body_too_large"], framing=True, timeout=10)
    # --- request line and header oddities
    for name, line, exp in [("target ?x", b"GET ?x HTTP/1.1", EXPECT["framing"]),
                            ("target *", b"GET * HTTP/1.1", EXPECT["framing"] | {404}),
                            ("OPTIONS *", b"OPTIONS * HTTP/1.1", EXPECT["framing"] | {200, 204, 404, 405, 501}),
                            ("target without slash", b"GET api/health HTTP/1.1", EXPECT["framing"] | {404}),
                            ("empty target", b"GET  HTTP/1.1", EXPECT["framing"]),
                            ("double space", b"GET  /api/health HTTP/1.1", EXPECT["framing"]),
                            ("extra token", b"GET /api/health HTTP/1.1 x", EXPECT["framing"]),
                            ("HTTP/9.9", b"GET /api/health HTTP/9.9", EXPECT["framing"] | {505}),
                            ("HTTP/1.2", b"GET /api/health HTTP/1.2", EXPECT["framing"] | {505, 200}),
                            ("HTTP/0.9 style", b"GET /api/health", EXPECT["framing"] | {None}),
                            ("lowercase version", b"GET /api/health http/1.1", EXPECT["framing"]),
                            ("absolute-form", b"GET http://127.0.0.1:" + PORT_MARK + b"/api/health HTTP/1.1", EXPECT["framing"] | {200, 404}),
                            ("absolute-form traversal", b"GET http://127.0.0.1/../../etc/passwd HTTP/1.1", EXPECT["framing"] | {404}),
                            ("authority-form", b"CONNECT 127.0.0.1:22 HTTP/1.1", EXPECT["framing"] | EXPECT["unknown_method"]),
                            ("HTTP/2 preface", b"PRI * HTTP/2.0\r\n\r\nSM", EXPECT["framing"] | {505}),
                            ("fragment", b"GET /api/health#x HTTP/1.1", EXPECT["framing"] | {200, 404})]:
        add(f"request line: {name}", line + b"\r\n" + H.encode() + b"\r\nConnection: close\r\n\r\n", exp, framing=True,
            half_close=True, api=True)
    for name, hdr, exp in [("header without colon", b"X-Bad", EXPECT["framing"]),
                           ("space in header name", b"X Bad: 1", EXPECT["framing"]),
                           ("space before colon", b"Host : x", EXPECT["framing"]),
                           ("obs-fold", b"X-A: 1\r\n folded", EXPECT["framing"] | {200}),  # reject or unfold (RFC 9112 s. 5.2)
                           ("NUL in header", b"X-A: a\x00b", EXPECT["framing"]),
                           ("CR in header", b"X-A: a\rb", EXPECT["framing"]),
                           ("high bytes in header", b"X-A: \xff\xfe", EXPECT["framing"] | {200}),
                           ("empty header name", b": x", EXPECT["framing"]),
                           ("Expect: 100-continue", b"Expect: 100-continue", {200}),
                           ("Expect: garbage", b"Expect: garbage", {200, 417}),
                           ("two Hosts", b"Host: evil.example", EXPECT["framing"] | {200}),
                           ("Connection: upgrade (no Upgrade)", b"Connection: upgrade", {200, 400})]:
        add(f"header: {name}", b"GET /api/health HTTP/1.1\r\n" + H.encode() + b"\r\n" + hdr + b"\r\nConnection: close\r\n\r\n",
            exp, framing=True, half_close=True)
    add("HTTP/1.1 without Host", b"GET /api/health HTTP/1.1\r\nConnection: close\r\n\r\n", {200, 400}, half_close=True)
    add("HTTP/1.0 without Host", b"GET /api/health HTTP/1.0\r\n\r\n", {200}, half_close=True)
    add("bare LF line ends", b"GET /api/health HTTP/1.1\n" + H.encode() + b"\nConnection: close\n\n", {200, 400}, framing=True,
        half_close=True)
    add("leading empty lines", b"\r\n\r\nGET /api/health HTTP/1.1\r\n" + H.encode() + b"\r\nConnection: close\r\n\r\n",
        {200, 400}, framing=True, half_close=True)
    add("TLS ClientHello", bytes.fromhex("16030100a5010000a10303") + os.urandom(32) + b"\x00" * 40, EXPECT["framing"], api=True,
        framing=True, half_close=True)
    add("binary garbage", bytes(rnd.randrange(256) for _ in range(4096)), EXPECT["framing"], api=True, framing=True,
        half_close=True)
    add("just CRLF", b"\r\n", {None} | EXPECT["framing"], api=True, framing=True, half_close=True)
    add("nothing", b"", {None}, api=True, half_close=True)
    add("long method", b"A" * 5000 + b" /api/health HTTP/1.1\r\n" + H.encode() + b"\r\n\r\n", EXPECT["framing"] | {405, 501},
        api=True, framing=True, half_close=True)
    # --- WebSocket handshake oddities
    for name, extra, exp in [("version 99", ["Sec-WebSocket-Version: 99"], {400, 426}),
                             ("no key", ["Sec-WebSocket-Key:"], {400}),
                             ("foreign Origin", ["Origin: http://evil.example"], {101, 403})]:
        req, _ = ws_upgrade_bytes(int(1), extra=extra)
        req = req.replace(b"127.0.0.1:1\r\n", b"127.0.0.1:" + PORT_MARK + b"\r\n")
        if name == "version 99":
            req = req.replace(b"Sec-WebSocket-Version: 13\r\n", b"")
        if name == "no key":
            req = re.sub(rb"Sec-WebSocket-Key: [^\r]+\r\n", b"", req)
        add(f"ws upgrade: {name}", req, exp, api=False, half_close=True)
    add("ws upgrade with POST", build("POST", "/ws", ["Upgrade: websocket", "Connection: Upgrade",
        "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==", "Sec-WebSocket-Version: 13"], close=False), {400, 404, 405},
        api=False, half_close=True)
    add("upgrade on /api/health", build("GET", "/api/health", ["Upgrade: websocket", "Connection: Upgrade",
        "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==", "Sec-WebSocket-Version: 13"], close=False), {200, 400, 404, 426},
        half_close=True)
    # --- HEAD on every GET path: no body
    for p, allowed in paths.items():
        if "GET" in allowed:
            add(f"HEAD {p}", build("HEAD", p), {200, 405}, head=True)
    add("HEAD /api/runs/missing", build("HEAD", f"/api/runs/{missing}"), {404, 405}, head=True)
    add("HEAD /js/main.js", build("HEAD", "/js/main.js"), {200, 405}, head=True, api=False)
    # --- static paths that try to leave the web root
    for t in ["//etc/passwd", "///etc/passwd", "//proc/self/environ", "//proc/self/cmdline", "/../../etc/passwd",
              "/..//..//etc/passwd", "/%2e%2e/%2e%2e/etc/passwd", "/..%2f..%2fetc%2fpasswd", "/%2e%2e%2f%2e%2e%2fetc%2fpasswd",
              "/.%2e/.%2e/etc/passwd", "/js/../../../../etc/passwd", "/..\\..\\etc\\passwd", "/%5c..%5c..%5cetc%5cpasswd",
              "/index.html%00.txt", "/%2fetc%2fpasswd", "/%2f%2fetc/passwd", "/js/..%2f..%2f..%2fetc/passwd",
              "/....//....//etc/passwd", "/%252e%252e/%252e%252e/etc/passwd", "/.%00./etc/passwd", "//api/health",
              "/api/../index.html", "/api/..%2f..%2fetc/passwd", "/./../etc/passwd", "/node_modules/../../etc/passwd",
              "//" + "/".join([".."] * 20) + "/etc/passwd", "/index.html/", "/js/", "/./index.html", "/css/..",
              "/" + "%2e%2e/" * 20 + "etc/passwd"]:
        add(f"GET {t[:60]}", build("GET", t), {400, 404} | ({200} if t in ("/./index.html", "/api/../index.html", "/css/..", "/js/") else set()),
            leak=True, api=False)
    add("GET absolute path in target", build("GET", "/etc/passwd"), {404}, leak=True, api=False)
    # --- authorisation (on the token server)
    if token:
        pb = '{"payload_kg": 12}'
        for name, hs, exp in [("bearer lowercase", ["Authorization: bearer " + token], EXPECT["bearer_case_insensitive"]),
                              ("BEARER uppercase", ["Authorization: BEARER " + token], EXPECT["bearer_case_insensitive"]),
                              ("Bearer (right)", ["Authorization: Bearer " + token], {200}),
                              ("two Authorization (right, wrong)", ["Authorization: Bearer " + token, "Authorization: Bearer nope"], EXPECT["two_authorization"]),
                              ("two Authorization (wrong, right)", ["Authorization: Bearer nope", "Authorization: Bearer " + token], EXPECT["two_authorization"]),
                              ("two Authorization (right, right)", ["Authorization: Bearer " + token] * 2, EXPECT["two_authorization"] | {200}),
                              ("no Authorization", [], {401}),
                              ("Bearer only", ["Authorization: Bearer"], {401}),
                              ("Bearer empty", ["Authorization: Bearer "], {401}),
                              ("Bearer wrong", ["Authorization: Bearer nope"], {401}),
                              ("Bearer prefix of token", ["Authorization: Bearer " + token[:-1]], {401}),
                              ("Bearer token+x", ["Authorization: Bearer " + token + "x"], {401}),
                              ("Bearer two spaces", ["Authorization: Bearer  " + token], {200, 401}),
                              ("Bearer tab", ["Authorization: Bearer\t" + token], {200, 401}),
                              ("Basic", ["Authorization: Basic " + base64.b64encode(f"x:{token}".encode()).decode()], {401}),
                              ("token alone", ["Authorization: " + token], {401}),
                              ("high bytes", [b"Authorization: Bearer \xff\xfe"], {401, 400}),
                              ("huge token", ["Authorization: Bearer " + "t" * 7000], {401, 431}),
                              ("X-Api-Token", ["X-Api-Token: " + token], {401})]:
            add(f"auth: {name}", build("PATCH", "/api/rig", hs, body=pb), exp)
        add("auth: GET without token", build("GET", "/api/runs"), {200})
        add("auth: DELETE without token", build("DELETE", f"/api/runs/{victim_ids[-1]}"), {401})
        add("auth: POST /api/runs without token", build("POST", "/api/runs"), {401})
    return L


def judge(sc, inp, r, stats):
    st = r.status
    cls = "none" if st is None else "bad" if st == -1 else f"{st // 100}xx"
    stats[cls] = stats.get(cls, 0) + 1
    what = f"{inp.name[:90]!s}"
    if st is None:
        if EXPECT["answer_before_close"] and inp.expect is not None and None not in inp.expect:
            sc.check(False, f"{what}: no answer ({r.error or 'closed'})")
            stats["no_answer"] = stats.get("no_answer", 0) + 1
        return
    expected_5xx = isinstance(inp.expect, set) and st in inp.expect  # 501 for an unknown Transfer-Encoding
    if st >= 500 and st not in EXPECT["allowed_5xx"] and not expected_5xx:
        sc.check(False, f"{what}: {st} (5xx)")
        stats.setdefault("5xx_list", []).append(f"{inp.name[:60]}:{st}")
    elif inp.expect == "4xx":
        sc.check(400 <= st < 500, f"{what}: got {st}, expected 4xx")
    elif inp.expect is not None and st not in inp.expect:
        sc.check(False, f"{what}: got {st}, expected {'/'.join(str(x) for x in sorted(x for x in inp.expect if x is not None))}")
        stats["unexpected"] = stats.get("unexpected", 0) + 1
    if st >= 400 and inp.api and (not inp.framing or EXPECT["problem_json_on_framing"]) and not inp.head:
        ok = r.ctype.split(";")[0].strip().lower() == EXPECT["problem_type"]
        j = r.json()
        ok = ok and isinstance(j, dict) and j.get("status") == st and isinstance(j.get("title"), str) and isinstance(j.get("detail"), str)
        if not ok:
            stats["not_problem_json"] = stats.get("not_problem_json", 0) + 1
            sc.check(False, f"{what}: {st} answer is not problem+json ({r.ctype or 'no type'}, {len(r.body)} B)")
    if st == 405 and "allow" not in r.headers:
        sc.check(False, f"{what}: 405 without Allow")
    if st == 401 and "www-authenticate" not in r.headers:
        sc.check(False, f"{what}: 401 without WWW-Authenticate")
    if inp.head and EXPECT["head_no_body"] and (r.extra or r.body):
        stats["head_body"] = stats.get("head_body", 0) + 1
        sc.check(False, f"{what}: HEAD answered with a body ({len(r.extra)} B after the headers)")
    if inp.leak and (b"root:" in r.body or b"PATH=" in r.body or b"hydroarm-server" in r.body):
        sc.check(False, f"{what}: leaked a file outside the web root")


def bad_inputs(sc):
    openapi = json.load(open(os.path.join(SOURCE, "server", "openapi.json")))
    token = "s3cret-t0ken"
    inputs_tried = 0
    stats = {}
    deaths = []
    causes = {}

    def setup(srv):
        r = srv.api("POST", "/api/experiments", {"experiments": [experiment(0.2, seed=i) for i in range(1, 5)]})
        ids = (r.json() or {}).get("run_ids", [])
        if not ids:
            raise RuntimeError(f"cannot queue the setup runs: {r.status} {r.body[:200]!r}")
        wait_for(lambda: all(run_status(srv, i) not in (None, "running") for i in ids), 30)
        return ids

    def settle(srv, settings):
        """Undo what an input may have changed: stop an active run, restore the settings."""
        st = rig_status(srv)
        if st.get("running"):
            srv.api("POST", f"/api/runs/{st['run_id']}/stop")
            wait_for(lambda: not rig_status(srv).get("running"), 10)
        r = srv.api("GET", "/api/rig")
        cur = (r.json() or {}).get("settings")
        if cur is not None and cur != settings:
            patch = dict(settings)
            for k in cur:
                if k not in settings:
                    patch[k] = None
            rr = srv.api("PATCH", "/api/rig", patch)
            if rr.status != 200:
                sc.note(f"could not restore the rig settings ({rr.status}); restarting the server")
                srv.restart()

    def run_block(srv, inputs, settings):
        nonlocal inputs_tried
        for inp in inputs:
            data = fill(inp.data, srv.port)
            r = exchange(srv.port, data, timeout=inp.timeout, half_close=inp.half_close, head=inp.head,
                         linger=0.3 if inp.head else 0.0)
            inputs_tried += 1
            alive = srv.alive()
            healthy = alive and srv.health(timeout=5)
            if not healthy:
                tag = f"bad_inputs_death_{len(deaths) + 1}"
                write_repro(tag, data, inp.name)
                deaths.append(inp.name)
                report = srv.death_report()
                causes[cause_of(report)] = causes.get(cause_of(report), 0) + 1
                sc.check(False, f"{inp.name[:90]}: {report}; reproducer {tag}.bin")
                srv.restart()
                continue
            judge(sc, inp, r, stats)
            settle(srv, settings)

    srv = Server("bad-inputs", realtime_factor=2.0)
    try:
        ids = setup(srv)
        settings = srv.api("GET", "/api/rig").json()["settings"]
        inputs = bad_input_list(openapi, ids[0], ids[1:], settings, ARGS.quick)
        run_block(srv, inputs, settings)
        # Pipelined HEAD then GET on one connection: a HEAD body would corrupt the second answer.
        for p in ["/api/health", "/", "/api/openapi.json"]:
            data = build("HEAD", p, close=False, port=srv.port) + build("GET", "/api/health", port=srv.port)
            r = exchange(srv.port, data, timeout=5, read_until_close=True)
            raw = r.raw
            second = raw[raw.find(b"\r\n\r\n") + 4:] if b"\r\n\r\n" in raw else b""
            inputs_tried += 1
            sc.check(second.startswith(b"HTTP/1.1 200"), f"pipelined HEAD {p} + GET: the second answer does not start right after the HEAD headers ({second[:30]!r})")
            if not srv.health():
                srv.restart()

        # Special checks of the state-changing contract.
        # 1. DELETE of the running real-time run.
        r = srv.api("POST", "/api/runs", {})
        if sc.check(r.status == 201, f"start a real-time run ({r.status})"):
            rid = r.json()["run_id"]
            d = srv.api("DELETE", f"/api/runs/{rid}")
            sc.fig(delete_running_rt=d.status)
            sc.check(d.status in EXPECT["delete_running"], f"DELETE of the running real-time run: {d.status}")
            # 2. A run paced at 1e-6 x must still stop.
            p = srv.api("PATCH", "/api/rig", {"target_realtime_factor": 1e-6})
            time.sleep(0.5)  # the loop is now in its next tick's wait (1 ms of simulation = 1000 s at 1e-6 x)
            srv.api("POST", f"/api/runs/{rid}/stop")
            t0 = time.time()
            end = wait_for(lambda: not rig_status(srv).get("running"), EXPECT["tiny_rtf_stop_s"] + 1)
            took = time.time() - t0
            sc.fig(tiny_rtf_patch=p.status, tiny_rtf_stop_s=round(took, 2) if end else None)
            sc.check(p.status != 200 or (end and took <= EXPECT["tiny_rtf_stop_s"]),
                     f"a run at target_realtime_factor 1e-6 (PATCH {p.status}) does not stop within {EXPECT['tiny_rtf_stop_s']} s")
            srv.api("PATCH", "/api/rig", {"target_realtime_factor": 2.0})
            if not end:
                srv.restart()
        # 3. Stop of a running batch run; DELETE of a running batch run.
        r = srv.api("POST", "/api/experiments", {"experiments": [experiment(600.0, seed=k) for k in (1, 2, 3)]})
        if sc.check(r.status == 202, f"queue three long batch runs ({r.status})"):
            b1, b2, b3 = r.json()["run_ids"]
            started = lambda b: (srv.api("GET", f"/api/runs/{b}").json() or {}).get("sample_count", 0) > 0
            wait_for(lambda: started(b1), 10)
            s = srv.api("POST", f"/api/runs/{b1}/stop")
            end = wait_for(lambda: run_status(srv, b1) != "running", 10)
            final = run_status(srv, b1)
            sc.fig(stop_batch=s.status, stop_batch_final=final)
            sc.check(s.status in EXPECT["stop_batch"], f"POST /api/runs/{{running batch}}/stop: {s.status}")
            sc.check(final == EXPECT["stop_batch_status"], f"the stopped batch run ends {EXPECT['stop_batch_status']} ({final})")
            victim = b1 if final == "running" else b2  # a batch run that is running now
            wait_for(lambda: started(victim), 10)
            d = srv.api("DELETE", f"/api/runs/{victim}")
            sc.fig(delete_running_batch=d.status)
            sc.check(d.status in EXPECT["delete_running"], f"DELETE of a running batch run: {d.status}")
            dq = srv.api("DELETE", f"/api/runs/{b3}")
            sc.fig(delete_queued_batch=dq.status)
            sc.check(dq.status in EXPECT["delete_running"] | {204}, f"DELETE of a queued batch run: {dq.status}")
            c = srv.api("DELETE", "/api/experiments")
            sc.fig(cancel_queue=c.status)
            sc.check(c.status in EXPECT["cancel_queue"], f"DELETE /api/experiments (cancel the queue): {c.status}")
        # 4. Queued batch work is limited.
        accepted, refused_at, queued_s = 0, None, 0.0
        for i in range(50):
            body = {"experiments": [experiment(QUEUE_FLOOD_S, seed=i * 10 + k) for k in range(10)]}
            r = srv.api("POST", "/api/experiments", body, timeout=20)
            if r.status == 202:
                accepted += 1
                queued_s += 10 * QUEUE_FLOOD_S
            else:
                refused_at = r.status
                break
        sc.fig(queue_flood_accepted_requests=accepted, queue_flood_queued_s=queued_s, queue_flood_refused=refused_at)
        sc.check(refused_at in EXPECT["queue_limit"],
                 f"queued batch work is unlimited: {accepted} requests of 10 x {QUEUE_FLOOD_S:.0f} s accepted ({queued_s / 86400:.0f} days), then {refused_at}")
        c = srv.api("DELETE", "/api/experiments")
        sc.check(c.status in EXPECT["cancel_queue"], f"DELETE /api/experiments after the flood: {c.status}")
        inputs_tried += 60

        # The token server: authorisation variants (and the rest of the state-changing rules).
        srv.close()
        srv = Server("bad-inputs-token", realtime_factor=2.0, token=token)
        ids = setup(srv)
        settings = srv.api("GET", "/api/rig").json()["settings"]
        auth = [i for i in bad_input_list(openapi, ids[0], ids[1:], settings, ARGS.quick, token=token)
                if i.name.startswith("auth:")]
        run_block(srv, auth, settings)
    finally:
        srv.close()
    sc.fig(inputs=inputs_tried, **{k: v for k, v in stats.items() if not isinstance(v, list)}, deaths=len(deaths),
           restarts=len(deaths))
    sc.figures["5xx_inputs"] = stats.get("5xx_list", [])[:20]
    sc.figures["death_causes"] = causes
    if deaths:
        sc.note("inputs that killed the server: " + "; ".join(deaths[:30]))


# ----------------------------------------------------------------------------------------------
# Scenario 2: fuzz_requests
# ----------------------------------------------------------------------------------------------
def fuzz_seeds():
    small = json.dumps({"experiment": experiment(0.05)}, separators=(",", ":"))
    S = [build("GET", "/api/health"), build("GET", "/api/runs?status=completed&order=id&dir=desc&limit=5&offset=0"),
         build("GET", "/api/runs/1"), build("GET", "/api/runs/1/samples?format=csv&every=100"),
         build("GET", "/api/runs/2/samples?format=json&every=50"), build("GET", "/api/trends?baseline=5&controller=diarc"),
         build("GET", "/api/rig"), build("GET", "/api/plant"), build("GET", "/index.html"), build("GET", "/js/main.js"),
         build("HEAD", "/api/health"), build("PATCH", "/api/rig", body='{"payload_kg": 12.5, "estimator": "gradient"}'),
         build("PATCH", "/api/rig", body='{"faults": {"friction_factor": 1.2}, "trajectory": {"move_time_s": 2.5}}'),
         build("POST", "/api/runs/999/stop"), build("DELETE", "/api/runs/999"), build("POST", "/api/runs", body="{}"),
         build("POST", "/api/experiments", body=small),
         b"PATCH /api/rig HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\nTransfer-Encoding: chunked\r\n"
         b"Connection: close\r\n\r\n11\r\n{\"payload_kg\": 9}\r\n0\r\n\r\n",
         ws_upgrade_bytes(1)[0]]
    return [s.replace(PORT_MARK, b"1") for s in S]


TOKENS = [b"%ff", b"%", b"%zz", b"%00", b"..", b"/", b"//", b"\r\n", b"\r\n\r\n", b"\xff", b"\xc0\xaf", b"\x00", b"-1",
          b"99999999999999999999", b"1e400", b"NaN", b"Infinity", b"[", b"{", b"}", b'"', b"\\", b"?", b"&", b"=", b"#",
          b" ", b"\t", b"Transfer-Encoding: chunked\r\n", b"Content-Length: 5\r\n", b"Content-Length: abc\r\n",
          b"Expect: 100-continue\r\n", b"Origin: http://evil.example\r\n", b"Upgrade: websocket\r\n", b"0\r\n\r\n"]
INTERESTING = b"\x00\xff\x80%/.\r\n :{}\"\\?&=#0123456789-+eE[],"


def mutate(seeds, index):
    rng = random.Random(f"{ARGS.seed}:{index}")
    d = bytearray(rng.choice(seeds))
    for _ in range(rng.choice([1, 1, 1, 2, 2, 3, 4, 6])):
        op = rng.randrange(8)
        n = len(d)
        if n == 0:
            d += rng.choice(seeds)
            continue
        i = rng.randrange(n)
        if op == 0:
            d[i] ^= 1 << rng.randrange(8)
        elif op == 1:
            d[i] = rng.choice(INTERESTING)
        elif op == 2:
            d[i:i] = bytes([rng.randrange(256)]) * rng.choice([1, 1, 2, 16])
        elif op == 3:
            d[i:i] = rng.choice(TOKENS)
        elif op == 4:
            del d[i:i + rng.choice([1, 1, 2, 4, 8, 32])]
        elif op == 5:
            j = rng.randrange(i, min(n, i + 64) + 1)
            d[rng.randrange(n):0] = d[i:j] * rng.choice([1, 2, 8])
        elif op == 6:
            other = rng.choice(seeds)
            d = d[:i] + other[rng.randrange(len(other)):]
        else:
            # mutate inside the request line (the part the router decodes)
            sp = d.find(b" HTTP/")
            if sp > 0:
                k = rng.randrange(sp)
                d[k:k] = rng.choice(TOKENS[:14])
    return bytes(d)


def fuzz_requests(sc):
    n = ARGS.fuzz_n or (5000 if ARGS.quick else 100000)
    seeds = fuzz_seeds()
    srv = Server("fuzz", realtime_factor=1.0)
    deaths, unreproduced, classes, sent, causes, codes5, bad5 = [], 0, {}, 0, {}, {}, []
    stopped_early = False
    lock = threading.Lock()
    t0 = time.time()

    def one(i):
        data = mutate(seeds, i)
        r = exchange(srv.port, data, timeout=3.0, half_close=True)
        cls = "none" if r.status is None else "bad" if r.status == -1 else f"{r.status // 100}xx"
        with lock:
            classes[cls] = classes.get(cls, 0) + 1
            if r.status is not None and r.status >= 500:
                codes5[r.status] = codes5.get(r.status, 0) + 1
                if r.status not in EXPECT["allowed_5xx"] | EXPECT["unsupported_te"]:
                    bad5.append(i)
                    if len(bad5) <= 20:
                        write_repro(f"fuzz_{r.status}_seed{ARGS.seed}_case{i}", data, f"fuzz case {i} answered {r.status}: {r.body[:300]!r}")
        return r.status

    def died():
        return not srv.alive() or not srv.health(timeout=5)

    try:
        srv.api("POST", "/api/experiments", {"experiments": [experiment(0.2, seed=i) for i in range(1, 4)]})
        time.sleep(1.0)
        with ThreadPoolExecutor(max_workers=ARGS.fuzz_conns) as pool:
            for start in range(0, n, 100):
                batch = list(range(start, min(n, start + 100)))
                list(pool.map(one, batch))
                sent += len(batch)
                if start % 2000 == 0:  # janitor: a mutated duration_s may have queued a long batch run
                    srv.api("DELETE", "/api/experiments", timeout=5)
                if not died():
                    continue
                # Replay the batch one by one to find the killers.
                srv.restart()
                found = 0
                for i in batch:
                    data = mutate(seeds, i)
                    exchange(srv.port, data, timeout=3.0, half_close=True)
                    if died():
                        found += 1
                        tag = f"fuzz_death_seed{ARGS.seed}_case{i}"
                        report = srv.death_report()
                        causes[cause_of(report)] = causes.get(cause_of(report), 0) + 1
                        write_repro(tag, data, f"fuzz case {i} (seed {ARGS.seed}) killed the server: {report}")
                        deaths.append(i)
                        srv.restart()
                        if len(deaths) >= ARGS.max_deaths:
                            break
                if not found:
                    unreproduced += 1
                    write_repro(f"fuzz_unreproduced_seed{ARGS.seed}_batch{start}", b"\n----\n".join(mutate(seeds, i) for i in batch),
                                f"batch {start}..{start + 99}: the server died but no single case kills it on replay")
                    if not srv.alive() or not srv.health():
                        srv.restart()
                if len(deaths) >= ARGS.max_deaths:
                    stopped_early = True
                    break
        alive_end = srv.alive() and srv.health()
    finally:
        srv.close()
    el = time.time() - t0
    sc.fig(cases=sent, planned=n, seed=ARGS.seed, conns=ARGS.fuzz_conns, seconds=round(el, 1), rate_per_s=round(sent / el),
           answers=classes, deaths=len(deaths), unreproduced_deaths=unreproduced, stopped_early=stopped_early,
           alive_at_end=alive_end, death_causes=causes, answers_5xx={str(k): v for k, v in codes5.items()},
           unexpected_5xx=len(bad5))
    sc.check(len(deaths) + unreproduced <= EXPECT["fuzz_max_deaths"],
             f"{len(deaths)} fuzz cases killed the server{' (stopped early at --max-deaths)' if stopped_early else ''}, "
             f"{unreproduced} deaths not reproduced alone; reproducers in {OUT}")
    sc.check(len(bad5) <= EXPECT["fuzz_max_500"], f"{len(bad5)} fuzz cases answered 5xx other than "
             f"{sorted(EXPECT['allowed_5xx'] | EXPECT['unsupported_te'])} (cases {bad5[:10]}; reproducers fuzz_5NN_* in {OUT})")
    if deaths:
        sc.note("killing cases: " + ",".join(str(i) for i in deaths[:50]) + f" (regenerate with --seed {ARGS.seed}; bytes in {OUT})")
        sc.figures["first_death_bytes"] = repr(mutate(seeds, deaths[0])[:120])


# ----------------------------------------------------------------------------------------------
# Scenario 3: ws_nonreading
# ----------------------------------------------------------------------------------------------
class Reader(threading.Thread):
    """A well-behaved client (python3-websockets) beside the abusers: frame times and sample times."""

    def __init__(self, port, rate_hz=50, every=10):
        super().__init__(daemon=True)
        self.port, self.rate_hz, self.every = port, rate_hz, every
        self.frames, self.t_s, self.dropped, self.error, self.stop_flag = [], [], 0, None, False
        self.closed_at = None

    def run(self):
        import websockets
        async def main():
            async with websockets.connect(f"ws://{HOST}:{self.port}/ws", max_size=2 ** 24, open_timeout=10) as ws:
                await ws.send(json.dumps({"type": "subscribe", "rate_hz": self.rate_hz, "every": self.every}))
                while not self.stop_flag:
                    try:
                        msg = json.loads(await asyncio.wait_for(ws.recv(), 1.0))
                    except asyncio.TimeoutError:
                        continue
                    if msg.get("type") == "telemetry":
                        self.frames.append(time.time())
                        self.dropped = msg.get("dropped", 0)
                        self.t_s.extend(row[0] for row in msg["samples"])
        try:
            asyncio.run(main())
        except Exception as e:  # noqa: BLE001 - report whatever ended the reader
            self.error = f"{e.__class__.__name__}: {e}"
            self.closed_at = time.time()

    def rate_between(self, t0, t1):
        n = sum(1 for t in self.frames if t0 <= t <= t1)
        return n / max(t1 - t0, 1e-3)

    def gaps(self, ts=1e-3):
        """Samples missing in the received stream (every-th sample expected)."""
        t = self.t_s[50:]
        return sum(max(0, round((b - a) / ts) - self.every) for a, b in zip(t, t[1:]))


def ws_nonreading(sc):
    seconds = ARGS.seconds or (10.0 if ARGS.quick else 30.0)
    nclients = 200
    srv = Server("ws", realtime_factor=1.0, duration_s=3600.0)
    socks = []
    try:
        r = srv.api("POST", "/api/runs", {})
        sc.check(r.status == 201, f"start a real-time run ({r.status})")
        reader = Reader(srv.port)
        reader.start()
        time.sleep(2.0)
        rss0 = srv.rss_mb()
        fd0 = srv.fd_counts()[1]
        log0 = srv.log_text().count("stalled")
        t_sub = time.time()
        sub = ws_frame(json.dumps({"type": "subscribe", "rate_hz": 200, "every": 1}).encode())
        upgraded = 0
        for _ in range(nclients):
            s, st, _ = ws_open(srv.port, rcvbuf=STALLED_RCVBUF)
            if s is None:
                continue
            if st == 101:
                upgraded += 1
                try:
                    s.sendall(sub)
                except OSError:
                    pass
            socks.append(s)
        t_connected = time.time()
        samples, rss_max, first_drop, all_drop = [], rss0 or 0, None, None
        t_end = t_connected + seconds
        aborted = False
        # Sample for `seconds`; past that, only while stalled clients are still waiting for their disconnect
        # (up to the expected limit + 2 s after subscribing), so a disconnect at the window's edge is still timed.
        t_wait_end = t_sub + EXPECT["ws_stall_disconnect_max_s"] + 2.0
        while time.time() < t_end or (all_drop is None and time.time() < t_wait_end):
            time.sleep(1.0)
            rss = srv.rss_mb() or 0
            if rss > SAFETY_RSS_MB:
                aborted = True
                sc.note(f"RSS {rss:.0f} MB over the safety limit {SAFETY_RSS_MB:.0f} MB: sampling stopped early")
                break
            rss_max = max(rss_max, rss)
            socks_now = srv.fd_counts()[1]
            stalled = srv.log_text().count("stalled") - log0
            samples.append((round(time.time() - t_sub, 1), round(rss, 1), socks_now, stalled))
            gone = max(stalled, fd0 + upgraded - socks_now)  # logged disconnects, or sockets the server let go
            if gone > 0 and first_drop is None:
                first_drop = time.time() - t_sub
            if upgraded and gone >= 0.95 * upgraded and all_drop is None:
                all_drop = time.time() - t_sub
        t_meas = time.time()
        reader_hz = reader.rate_between(t_connected + 1.0, t_meas)
        sc.fig(sampled_s=round(t_meas - t_connected, 1))
        rig = rig_status(srv)
        healthy = srv.alive() and srv.health(timeout=15.0)
        # Were the stalled clients closed by the server? Drain each: EOF/reset = closed.
        ends = drain_many(socks, 5.0)
        closed = sum(1 for h in ends if h != "open")
        for s in socks:
            s.close()
        socks = []
        stalled_logged = srv.log_text().count("stalled") - log0
        sc.fig(clients=nclients, upgraded=upgraded, seconds=seconds, aborted_at_rss_limit=aborted, rss_start_mb=round(rss0 or 0, 1),
               rss_max_mb=round(rss_max, 1), server_sockets_start=fd0,
               server_sockets_end=samples[-1][2] if samples else None, disconnected_logged=stalled_logged,
               disconnected_seen=closed, first_disconnect_s=round(first_drop, 1) if first_drop else None,
               all_disconnected_s=round(all_drop, 1) if all_drop else None, reader_hz=round(reader_hz, 1),
               reader_dropped=reader.dropped, reader_gap_samples=reader.gaps(), reader_error=reader.error,
               rig_rtf=round(rig.get("realtime_factor", 0.0), 4), rig_overruns=rig.get("overruns"),
               rig_telemetry_dropped=rig.get("telemetry_dropped"))
        sc.figures["rss_timeline"] = [f"{t}s:{m}MB:{k}socks:{n}stalled" for t, m, k, n in samples]
        sc.check(healthy, "the server is alive and answers /api/health after the stalled clients")
        sc.check(rss_max <= EXPECT["ws_max_rss_mb"], f"max RSS {rss_max:.0f} MB with {nclients} stalled clients (limit {EXPECT['ws_max_rss_mb']:.0f})")
        sc.check(closed >= upgraded * 0.95 and all_drop is not None and all_drop <= EXPECT["ws_stall_disconnect_max_s"],
                 f"stalled clients disconnected: {closed}/{upgraded} seen closed, {stalled_logged} logged, all by {all_drop} s "
                 f"(expected within {EXPECT['ws_stall_disconnect_max_s']} s)")
        tol = EXPECT["reader_rate_tolerance"]
        sc.check(reader.error is None and abs(reader_hz - reader.rate_hz) <= tol * reader.rate_hz,
                 f"the reading client gets {reader_hz:.1f} Hz of its {reader.rate_hz} Hz ({reader.error or 'connected'})")

        reader.stop_flag = True
        reader.join(5)
        srv.close()

        # Part 2 (a fresh server, so part 1's heap does not count): 17 clients, one 16 MiB message each.
        srv = Server("ws-big", realtime_factor=1.0, duration_s=3600.0)
        srv.api("POST", "/api/runs", {})
        reader = Reader(srv.port)
        reader.start()
        time.sleep(2.0)
        nbig, size = 17, 16 << 20
        pad = b'{"type":"subscribe","rate_hz":1,"every":1,"pad":"'
        payload = pad + b"a" * (size - len(pad) - 2) + b'"}'
        key = b"\x37\xfa\x21\x3d"
        frame = ws_frame(payload, 1, key)
        rss_big = [srv.rss_mb() or 0]
        results = [None] * nbig
        big = []
        for _ in range(nbig):
            s, st, left = ws_open(srv.port)
            if s is not None and st == 101:
                big.append((s, left))
        stop_sampler = threading.Event()

        def sampler():
            while not stop_sampler.is_set():
                rss_big.append(srv.rss_mb() or 0)
                time.sleep(0.2)

        def send_big(k):
            s, left = big[k]
            buf = bytearray(left)
            t0 = time.time()
            s.setblocking(False)
            sent, how, code = 0, "open", None
            while time.time() - t0 < 30:
                rl, wl = poll_io(s, sent < len(frame), 0.2)
                if wl:
                    try:
                        sent += s.send(frame[sent:sent + (1 << 20)])
                    except BlockingIOError:
                        pass
                    except OSError:
                        sent = len(frame)
                if rl:
                    try:
                        chunk = s.recv(1 << 20)
                    except BlockingIOError:
                        continue
                    except OSError:
                        how = "reset"
                        break
                    if not chunk:
                        how = "eof"
                        break
                    buf += chunk
                    frames, _ = ws_parse(buf)
                    for op, pl in frames:
                        if op == 8:
                            code, how = close_code(pl), "close"
                    if how == "close":
                        break
                if sent >= len(frame) and time.time() - t0 > 8 and how == "open":
                    break
            if code is None:  # a reset may follow the close frame: look for it in what arrived
                for op, pl in ws_parse(buf)[0]:
                    if op == 8:
                        code, how = close_code(pl), "close"
            results[k] = (how, code, sent, round(time.time() - t0, 2))

        th = threading.Thread(target=sampler, daemon=True)
        th.start()
        workers = [threading.Thread(target=send_big, args=(k,)) for k in range(len(big))]
        for w in workers:
            w.start()
        for w in workers:
            w.join(60)
        time.sleep(1.0)
        stop_sampler.set()
        th.join()
        for s, _ in big:
            s.close()
        res = [r for r in results if r]
        codes = {}
        for how, code, _, _ in res:
            k = f"{how}{code}" if code else how
            codes[k] = codes.get(k, 0) + 1
        alive2 = srv.alive()
        h = http(srv.port, "GET", "/api/health", timeout=15.0) if alive2 else None
        healthy2 = alive2 and h.status == 200
        big_hz = reader.rate_between(time.time() - 5.0, time.time())
        sc.fig(big_clients=len(big), big_message_mib=size >> 20, big_rss_start_mb=round(rss_big[0], 1),
               big_rss_max_mb=round(max(rss_big), 1), big_outcomes=codes, big_reader_hz_last5s=round(big_hz, 1),
               big_full_sends=sum(1 for r in res if r[2] >= len(frame)), big_alive=alive2,
               big_health_ms=round(h.elapsed * 1000, 1) if healthy2 else None,
               reader_error_after_big=reader.error)
        sc.check(healthy2, f"the server answers /api/health after the 16 MiB messages "
                           f"({'alive' if alive2 else srv.death_report(0)}, {h.status if h else '-'} {h.error or '' if h else ''})")
        sc.check(codes.get(f"close{EXPECT['ws_too_big_close']}", 0) == len(big),
                 f"16 MiB messages closed with {EXPECT['ws_too_big_close']}: {codes}")
        sc.check(max(rss_big) <= EXPECT["ws_max_rss_mb"], f"max RSS {max(rss_big):.0f} MB with {len(big)} x 16 MiB messages")
        reader.stop_flag = True
        reader.join(5)
    finally:
        for s in socks:
            s.close()
        srv.close()


# ----------------------------------------------------------------------------------------------
# Scenario 4: conn_flood
# ----------------------------------------------------------------------------------------------
def open_idle(port, n, deadline_s=15.0):
    """n non-blocking connects, no request. Returns (connected sockets, failures)."""
    socks, pending, failed = [], [], 0
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setblocking(False)
        rc = s.connect_ex((HOST, port))
        if rc in (0, 115):  # EINPROGRESS
            pending.append(s)
        else:
            failed += 1
            s.close()
    deadline = time.time() + deadline_s
    by_fd = {s.fileno(): s for s in pending}
    p = select.poll()
    for fd in by_fd:
        p.register(fd, select.POLLOUT)
    while by_fd and time.time() < deadline:
        for fd, _ in p.poll(500):
            s = by_fd.pop(fd, None)
            if s is None:
                continue
            p.unregister(fd)
            if s.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR) == 0:
                socks.append(s)
            else:
                failed += 1
                s.close()
    pending = list(by_fd.values())
    for s in pending:
        failed += 1
        s.close()
    return socks, failed


def classify_idle(socks, ws=False):
    """What the server did with each idle connection: open / http503(+closed) / closed / reset / close<code>."""
    out = []
    for s in socks:
        s.setblocking(False)
        data, how = b"", "open"
        try:
            while True:
                chunk = s.recv(65536)
                if not chunk:
                    how = "closed"
                    break
                data += chunk
        except BlockingIOError:
            pass
        except OSError:
            how = "reset"
        if data.startswith(b"HTTP/1.1 "):
            how = "http" + data[9:12].decode("latin-1", "replace") + ("" if how == "open" else "+" + how)
        elif ws and data:
            frames, _ = ws_parse(data)
            codes = [close_code(p) for op, p in frames if op == 8]
            if codes:
                how = f"close{codes[0]}"
        out.append(how)
    return out


def tally(labels):
    out = {}
    for x in labels:
        out[x] = out.get(x, 0) + 1
    return out


def health_latency(srv, n, budget_s=30.0):
    lat, fails, answers = [], 0, {}
    t_end = time.time() + budget_s
    done = 0
    for _ in range(n):
        if time.time() > t_end:
            break
        r = http(srv.port, "GET", "/api/health", timeout=2.0)
        done += 1
        k = str(r.status) if r.status is not None else (r.error or "closed")
        answers[k] = answers.get(k, 0) + 1
        if r.status == 200:
            lat.append(r.elapsed * 1000)
        else:
            fails += 1
    return done, lat, fails, answers


def conn_flood(sc):
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(resource.RLIMIT_NOFILE, (min(hard, 65536), hard))
    nh = 30 if ARGS.quick else 100
    idle_s = 3.0 if ARGS.quick else 8.0
    rounds = [("tcp1000", 1000, False), ("ws1000", 1000, True), ("tcp1100", 1100, False)]
    srv = Server("flood", realtime_factor=1.0, nofile=1024)
    try:
        base_fds, base_socks = srv.fd_counts()
        sc.fig(nofile=1024, server_fds_idle=base_fds)
        for name, n, ws in rounds:
            if not srv.alive() or not srv.health():
                srv.restart()
                base_fds, base_socks = srv.fd_counts()
            log_before = srv.log_text()
            t0 = time.time()
            if ws:
                socks, failed, ups = [], 0, {}
                consecutive = 0
                for _ in range(n):
                    s, st, left = ws_open(srv.port, timeout=2.0)
                    ups[st] = ups.get(st, 0) + 1
                    if s is None or st is None:
                        failed += 1
                        consecutive += 1
                        if s:
                            s.close()
                        if consecutive >= 20:
                            break
                        continue
                    consecutive = 0
                    socks.append(s)
                upgrade_answers = {str(k): v for k, v in ups.items()}
            else:
                socks, failed = open_idle(srv.port, n)
                upgrade_answers = None
            t_open = time.time() - t0
            time.sleep(1.0)
            fds, server_socks = srv.fd_counts()
            held = max(0, server_socks - base_socks)
            first = classify_idle(socks, ws=ws)  # what the server answered so far (503, close 1013, ...)
            answered0 = sum(1 for k in first if k != "open")
            unanswered = max(0, len(socks) - held - answered0)  # neither accepted nor answered: in the backlog
            c0, w0 = srv.cpu_s(), time.time()
            time.sleep(idle_s)
            c1, w1 = srv.cpu_s(), time.time()
            cpu_pct = 100.0 * (c1 - c0) / (w1 - w0) if c0 is not None and c1 is not None else None
            done, lat, fails, h_answers = health_latency(srv, nh, budget_s=12.0 if ARGS.quick else 20.0)
            still = [s for s, k in zip(socks, first) if k == "open"]
            outcome = tally([k for k in first if k != "open"] + classify_idle(still, ws=ws))
            for s in socks:
                s.close()
            time.sleep(1.5)
            c2, w2 = srv.cpu_s(), time.time()
            time.sleep(2.0)
            c3, w3 = srv.cpu_s(), time.time()
            cpu_after = 100.0 * (c3 - c2) / (w3 - w2) if c2 is not None and c3 is not None else None
            recovered = srv.alive() and srv.health()
            new_log = srv.log_text()[len(log_before):]
            accept_errors = len(re.findall(r"(?i)accept|too many open files|emfile", new_log))
            ok_frac = len(lat) / max(done, 1)
            p50, p99, mx = pct(lat, 0.5), pct(lat, 0.99), max(lat) if lat else None
            sc.fig(**{f"{name}_connected": len(socks), f"{name}_connect_failed": failed, f"{name}_open_s": round(t_open, 2),
                      f"{name}_server_fds": fds, f"{name}_server_held": held, f"{name}_unaccepted": unanswered,
                      f"{name}_outcomes": outcome, f"{name}_cpu_pct_idle": round(cpu_pct, 1) if cpu_pct is not None else None,
                      f"{name}_cpu_pct_after_close": round(cpu_after, 1) if cpu_after is not None else None,
                      f"{name}_health_ok": f"{len(lat)}/{done}", f"{name}_health_answers": h_answers,
                      f"{name}_health_p50_ms": round(p50, 1) if p50 else None,
                      f"{name}_health_p99_ms": round(p99, 1) if p99 else None,
                      f"{name}_health_max_ms": round(mx, 1) if mx else None,
                      f"{name}_accept_log_lines": accept_errors, f"{name}_recovered": recovered})
            if upgrade_answers is not None:
                sc.fig(**{f"{name}_upgrade_answers": upgrade_answers})
            sc.check(srv.alive(), f"{name}: the server survives")
            sc.check(ok_frac >= EXPECT["flood_health_success"], f"{name}: /api/health answered {len(lat)}/{done}")
            sc.check(p99 is not None and p99 <= EXPECT["flood_health_p99_ms"], f"{name}: /api/health p99 {p99} ms")
            sc.check(cpu_pct is not None and cpu_pct <= EXPECT["flood_max_cpu_pct"],
                     f"{name}: server CPU {cpu_pct:.0f} % while the connections idle (spinning?)" if cpu_pct is not None else f"{name}: no CPU figure")
            sc.check(cpu_after is not None and cpu_after <= EXPECT["flood_max_cpu_pct"], f"{name}: server CPU {cpu_after} % after the close")
            sc.check(unanswered <= EXPECT["flood_max_unanswered"],
                     f"{name}: {unanswered} connections neither held by the server nor answered (left in the backlog); "
                     f"expected {EXPECT['conn_cap_status']} / close {EXPECT['ws_cap_close']} beyond the cap")
            sc.check(recovered, f"{name}: the server answers after the connections close")
    finally:
        srv.close()
        resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))


# ----------------------------------------------------------------------------------------------
# Scenario 5: kill9
# ----------------------------------------------------------------------------------------------
def check_samples(srv, run_id, every, db):
    """Problems with a run's stored samples: holes in seq, t_s not stepping by the control period."""
    problems = []
    r = srv.api("GET", f"/api/runs/{run_id}")
    run = r.json() or {}
    period = 1e-3 * (run.get("sample_every") or 1)
    s = srv.api("GET", f"/api/runs/{run_id}/samples?format=json&every={every}", timeout=60)
    j = s.json() if s.status == 200 else None
    if not j:
        return [f"run {run_id}: samples not readable ({s.status})"], 0
    t_i = j["columns"].index("t_s")
    t = [row[t_i] for row in j["rows"]]
    bad = [(a, b) for a, b in zip(t, t[1:]) if abs((b - a) - period * every) > 1e-6]
    if t and abs(t[0]) > 1e-9:
        problems.append(f"run {run_id}: first sample at t={t[0]}")
    if bad:
        problems.append(f"run {run_id}: {len(bad)} steps of t_s not {period * every:g} s (first {bad[0]})")
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=10)
    try:
        cnt, lo, hi = con.execute("SELECT COUNT(*), MIN(seq), MAX(seq) FROM samples WHERE run_id = ?", (run_id,)).fetchone()
    finally:
        con.close()
    if cnt and (lo != 0 or hi - lo + 1 != cnt):
        problems.append(f"run {run_id}: seq {lo}..{hi} holds {cnt} rows (holes)")
    if cnt != run.get("sample_count"):
        problems.append(f"run {run_id}: sample_count {run.get('sample_count')} but {cnt} stored")
    return problems, cnt or 0


def kill9(sc):
    trials = ARGS.trials or (5 if ARGS.quick else 20)
    rng = random.Random(ARGS.seed)
    srv = Server("kill9", realtime_factor=1.0, duration_s=600.0)
    failures, stored_rt, stored_batch, waits = 0, [], [], []
    try:
        for k in range(trials):
            problems = []
            r = srv.api("POST", "/api/runs", {})
            rt = r.json().get("run_id") if r.status == 201 else None
            if rt is None:
                problems.append(f"POST /api/runs: {r.status}")
            b = srv.api("POST", "/api/experiments", {"experiments": [experiment(KILL9_BATCH_S, seed=k + 1), experiment(2.0, seed=k + 100)]})
            batch = b.json().get("run_ids", []) if b.status == 202 else []
            if not batch:
                problems.append(f"POST /api/experiments: {b.status}")
            wait = rng.uniform(0.5, 3.0)
            waits.append(wait)
            time.sleep(wait)
            srv.kill(signal.SIGKILL)
            ic = subprocess.run(["sqlite3", srv.db, "PRAGMA integrity_check"], capture_output=True, text=True, timeout=60)
            if ic.stdout.strip() != "ok":
                problems.append(f"integrity_check: {ic.stdout.strip()[:200]} {ic.stderr.strip()[:200]}")
            srv.start()
            for rid in ([rt] if rt else []) + batch:
                st = run_status(srv, rid)
                if st != "interrupted":
                    problems.append(f"run {rid} is {st} after the restart, not interrupted")
            if rt:
                p, cnt = check_samples(srv, rt, 1, srv.db)
                problems += p
                stored_rt.append(cnt)
            if batch:
                p, cnt = check_samples(srv, batch[0], 100, srv.db)
                problems += p
                stored_batch.append(cnt)
            if problems:
                failures += 1
                for p in problems:
                    sc.check(False, f"trial {k + 1} (kill after {wait:.2f} s): {p}")
    finally:
        srv.close()
    sc.fig(trials=trials, failures=failures, wait_s_min=round(min(waits), 2), wait_s_max=round(max(waits), 2),
           rt_samples_median=statistics.median(stored_rt) if stored_rt else None,
           batch_samples_median=statistics.median(stored_batch) if stored_batch else None)
    sc.check(failures <= EXPECT["kill9_max_failures"], f"{failures} of {trials} kill -9 trials failed")


# ----------------------------------------------------------------------------------------------
# Scenario 6: concurrency
# ----------------------------------------------------------------------------------------------
def concurrency(sc):
    seconds = ARGS.seconds or (15.0 if ARGS.quick else 60.0)
    nthreads = 20
    srv = Server("conc", realtime_factor=2.0, duration_s=CONC_RT_DURATION_S)
    lock = threading.Lock()
    ids = {}            # run id -> kind
    counts = {}         # op -> {status: n}
    unexpected = []
    deleted_running = []
    stop_at = time.time() + seconds

    def rec(op, st, allowed, extra=""):
        with lock:
            counts.setdefault(op, {})
            counts[op][st] = counts[op].get(st, 0) + 1
            if st not in allowed:
                unexpected.append(f"{op}:{st}{extra}")

    def pick(rng, kind=None):
        with lock:
            pool = [i for i, k in ids.items() if kind is None or k == kind]
        if not pool:
            return None
        return rng.choice(pool[-20:]) if rng.random() < 0.7 else rng.choice(pool)

    def worker(t):
        rng = random.Random(f"{ARGS.seed}:conc:{t}")
        ops = ["start_rt", "stop_rt", "patch_valid", "patch_invalid", "post_batch", "stop_batch", "delete",
               "list", "get_run", "samples", "trends", "rig", "cancel_queue"]
        weights = [8, 6, 10, 6, 8, 5, 6, 8, 6, 4, 3, 4, 1]
        while time.time() < stop_at:
            op = rng.choices(ops, weights)[0]
            try:
                if op == "start_rt":
                    r = srv.api("POST", "/api/runs", {})
                    if r.status == 201:
                        with lock:
                            ids[r.json()["run_id"]] = "rt"
                    rec(op, r.status, {201, 409, 503})
                elif op == "stop_rt":
                    st = rig_status(srv)
                    rid = st.get("run_id") or pick(rng, "rt") or 1
                    r = srv.api("POST", f"/api/runs/{rid}/stop")
                    rec(op, r.status, {202, 404, 409})
                elif op == "patch_valid":
                    body = rng.choice([{"payload_kg": round(rng.uniform(0, 40), 2)}, {"estimator": rng.choice(["ls", "gradient"])},
                                       {"faults": {"friction_factor": round(rng.uniform(0.5, 2.0), 2)}},
                                       {"target_realtime_factor": rng.choice([1.0, 2.0, 4.0])},
                                       {"controller": rng.choice(["diarc", "iarc", "darc"])},
                                       {"trajectory": {"move_time_s": rng.choice([1.5, 2.0, 3.0])}}])
                    r = srv.api("PATCH", "/api/rig", body)
                    rec(op, r.status, {200, 409})
                elif op == "patch_invalid":
                    body = rng.choice([{"payload_kg": -1}, b"{oops", {"controller": 5}, {"estimator": "x"},
                                       {"duration_s": 0}, {"target_realtime_factor": -2}, {"gains": {"k1_1_s": [1]}}])
                    r = srv.api("PATCH", "/api/rig", body)
                    rec(op, r.status, {400, 422})
                elif op == "post_batch":
                    r = srv.api("POST", "/api/experiments", {"experiment": experiment(CONC_BATCH_S, seed=rng.randrange(1 << 30))})
                    if r.status == 202:
                        with lock:
                            for i in r.json()["run_ids"]:
                                ids[i] = "batch"
                    rec(op, r.status, {202} | EXPECT["queue_limit"])
                elif op == "stop_batch":
                    rid = pick(rng, "batch")
                    if rid is None:
                        continue
                    st = run_status(srv, rid)
                    r = srv.api("POST", f"/api/runs/{rid}/stop")
                    # 409: it ended meanwhile; 404: another thread deleted it meanwhile
                    allowed = (EXPECT["stop_batch"] | {404, 409}) if st == "running" else {202, 404, 409}
                    rec(op, r.status, allowed, f"(was {st})")
                elif op == "delete":
                    rid = pick(rng) if rng.random() < 0.8 else rng.randrange(1, 5000)
                    if rid is None:
                        continue
                    st = run_status(srv, rid)
                    rig0 = rig_status(srv)
                    r = srv.api("DELETE", f"/api/runs/{rid}")
                    rig1 = rig_status(srv) if r.status == 204 else {}
                    if st == "running" and r.status == 204:
                        # certain for a real-time run the rig ran before and still runs after the DELETE
                        sure = all(x.get("running") and x.get("run_id") == rid for x in (rig0, rig1))
                        with lock:
                            deleted_running.append((rid, ids.get(rid, "?"), sure))
                    # 204/404 while it was seen running: it ended / was deleted meanwhile (racy)
                    allowed = EXPECT["delete_running"] | {204, 404} if st == "running" else {204, 404, 409}
                    rec(op, r.status, allowed, f"(was {st})")
                elif op == "list":
                    r = srv.api("GET", f"/api/runs?limit=50&order=id&dir=desc{rng.choice(['', '&status=running', '&status=error'])}")
                    rec(op, r.status, {200})
                elif op == "get_run":
                    rid = pick(rng) or 1
                    rec(op, srv.api("GET", f"/api/runs/{rid}").status, {200, 404})
                elif op == "samples":
                    rid = pick(rng) or 1
                    rec(op, srv.api("GET", f"/api/runs/{rid}/samples?format={rng.choice(['csv', 'json'])}&every=100", timeout=30).status,
                        {200, 404})
                elif op == "trends":
                    rec(op, srv.api("GET", "/api/trends", timeout=30).status, {200})
                elif op == "rig":
                    rec(op, srv.api("GET", "/api/rig").status, {200})
                elif op == "cancel_queue":
                    rec(op, srv.api("DELETE", "/api/experiments").status, EXPECT["cancel_queue"])
            except Exception as e:  # noqa: BLE001 - a client error is a figure, not a crash of the campaign
                rec(op, f"exc:{e.__class__.__name__}", set())
            time.sleep(rng.uniform(0, 0.02))

    try:
        threads = [threading.Thread(target=worker, args=(t,)) for t in range(nthreads)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(seconds + 120)
        alive = srv.alive()
        # Stop the real-time run, wait for the batch queue.
        st = rig_status(srv)
        if st.get("running"):
            srv.api("POST", f"/api/runs/{st['run_id']}/stop")
        t_wait = time.time()
        drained = wait_for(lambda: (srv.api("GET", "/api/runs?status=running&limit=1").json() or {}).get("total", 1) == 0,
                           90 if ARGS.quick else 240, step=0.5)
        wait_s = time.time() - t_wait
        runs, offset = [], 0
        while True:
            page = srv.api("GET", f"/api/runs?limit=1000&offset={offset}&order=id&dir=asc", timeout=30).json() or {}
            runs += page.get("runs", [])
            offset += 1000
            if offset >= page.get("total", 0):
                break
        healthy = srv.alive() and srv.health()
    finally:
        srv.close()
    by_status = {}
    for r in runs:
        by_status[r["status"]] = by_status.get(r["status"], 0) + 1
    errors = [r for r in runs if r["status"] == "error"]
    err_kinds = {}
    for r in errors:
        k = re.sub(r"\d+", "N", (r.get("error") or "")[:80])
        err_kinds[k] = err_kinds.get(k, 0) + 1
    n5xx = sum(v for op in counts.values() for s, v in op.items() if isinstance(s, int) and s >= 500 and s not in EXPECT["allowed_5xx"])
    nreq = sum(v for op in counts.values() for v in op.values())
    sc.fig(threads=nthreads, seconds=seconds, requests=nreq, runs_created=len(ids),
           runs_rt=sum(1 for k in ids.values() if k == "rt"), runs_batch=sum(1 for k in ids.values() if k == "batch"),
           runs_stored=len(runs), by_status=by_status, error_runs=len(errors), queue_drained=bool(drained),
           queue_wait_s=round(wait_s, 1), deleted_while_running_rt=sum(1 for _, k, sure in deleted_running if sure),
           deleted_seen_running_racy=sum(1 for _, k, sure in deleted_running if not sure), unexpected_answers=len(unexpected),
           answers_5xx=n5xx, alive=alive and healthy)
    sc.figures["answers"] = {op: {str(k): v for k, v in d.items()} for op, d in counts.items()}
    sc.figures["error_kinds"] = err_kinds
    for r in errors[:20]:
        sc.note(f"run {r['id']} ({r['kind']}) ended error: {r.get('error')}")
    if deleted_running:
        # Racy for batch runs (2 s of simulation take ~50 ms: it may end between the GET and the DELETE)
        sc.note("runs seen running, then deleted (204; * = the rig ran it before and after the DELETE): " +
                ",".join(f"{i}({k}){'*' if sure else ''}" for i, k, sure in deleted_running[:40]))
    if unexpected:
        agg = {}
        for u in unexpected:
            k = re.sub(r"\(was [^)]*\)", "", u)
            agg[k] = agg.get(k, 0) + 1
        sc.note("unexpected answers: " + ", ".join(f"{k} x{v}" for k, v in sorted(agg.items(), key=lambda x: -x[1])))
    sc.check(alive and healthy, "the server is alive after the mix")
    sc.check(bool(drained), "the batch queue drained after the mix")
    sc.check(len(errors) <= EXPECT["concurrency_max_error_runs"],
             f"{len(errors)} runs ended error (failed by another's action unless the error says otherwise): {err_kinds}")
    sc.check(n5xx <= EXPECT["concurrency_max_5xx"], f"{n5xx} answers 5xx")
    rt_deleted = [i for i, k, sure in deleted_running if sure]
    sc.check(not rt_deleted, f"{len(rt_deleted)} running real-time runs deleted (expected {sorted(EXPECT['delete_running'])})")
    sc.check(not unexpected, f"{len(unexpected)} answers outside the expected statuses")


# ----------------------------------------------------------------------------------------------
# Scenario 7: download (a sample export must not be built in memory nor block other requests)
# ----------------------------------------------------------------------------------------------
def download(sc):
    run_s = 60.0 if ARGS.quick else DOWNLOAD_RUN_S
    srv = Server("download", realtime_factor=1.0)
    try:
        r = srv.api("POST", "/api/experiments", {"experiment": experiment(run_s)})
        run_id = r.json()["run_ids"][0]
        sc.check(wait_for(lambda: run_status(srv, run_id) == "completed", 20 + run_s), "the batch run completes")
        rss0 = srv.rss_mb()
        rss_max, lat, stop = [rss0], [], threading.Event()

        def poll():
            while not stop.is_set():
                t0 = time.time()
                ok = http(srv.port, "GET", "/api/health", timeout=30).status == 200
                lat.append((time.time() - t0) * 1000 if ok else float("inf"))
                rss_max.append(srv.rss_mb())
                time.sleep(0.05)
        th = threading.Thread(target=poll)
        th.start()
        # Beside it, a real-time run and a WebSocket client reading its telemetry at 50 Hz: the
        # export must not hold up a frame (issue 10: no gap over 200 ms while it streams).
        r = srv.api("POST", "/api/runs", experiment(run_s + 600))
        rt_id = r.json()["run_id"]
        ws_times, ws_stop = [], threading.Event()

        def ws_reader():
            w, st, buf = ws_open(srv.port, timeout=0.5)
            if st != 101:
                return
            w.sendall(ws_frame(json.dumps({"type": "subscribe", "rate_hz": 50, "every": 1}).encode()))
            while not ws_stop.is_set():
                try:
                    d = w.recv(1 << 16)
                except socket.timeout:
                    continue
                except OSError:
                    break
                if not d:
                    break
                buf += d
                frames, used = ws_parse(buf)
                buf = buf[used:]
                now = time.time()
                for op, payload in frames:
                    if op == 1 and b'"type":"telemetry"' in payload[:300]:
                        ws_times.append(now)
            w.close()
        wt = threading.Thread(target=ws_reader)
        wt.start()
        wait_for(lambda: len(ws_times) >= 25, 10)  # streaming before the export starts
        t0 = time.time()
        s = socket.create_connection((HOST, srv.port), timeout=30)
        s.sendall(f"GET /api/runs/{run_id}/samples?format=csv HTTP/1.1\r\nHost: {HOST}:{srv.port}\r\n"
                  f"Connection: close\r\n\r\n".encode())
        received, newlines, head = 0, 0, b""
        while True:
            d = s.recv(1 << 20)
            if not d:
                break
            received += len(d)
            newlines += d.count(b"\n")
            if len(head) < 512:
                head += d[:512]
        s.close()
        t1 = time.time()
        seconds = t1 - t0
        stop.set()
        th.join()
        time.sleep(0.3)
        ws_stop.set()
        wt.join()
        srv.api("POST", f"/api/runs/{rt_id}/stop")
        during = [t for t in ws_times if t0 - 0.2 <= t <= t1 + 0.2]
        gaps = [(b - a) * 1000 for a, b in zip(during, during[1:])]
        rows = int(run_s * 1000) + 1
        sc.fig(run_s=run_s, bytes=received, seconds=round(seconds, 2), mb_per_s=round(received / 1e6 / seconds, 1),
               rss_before_mb=rss0, rss_max_mb=max(rss_max), health_n=len(lat), health_p50_ms=round(pct(lat, 0.5), 1),
               health_p99_ms=round(pct(lat, 0.99), 1), health_max_ms=round(max(lat), 1),
               ws_frames_during=len(during), ws_gap_p50_ms=round(pct(gaps, 0.5), 1) if gaps else None,
               ws_gap_max_ms=round(max(gaps), 1) if gaps else None)
        sc.check(len(during) >= 2 and max(gaps) < 200,
                 f"telemetry frames keep arriving during the export (max gap {max(gaps) if gaps else float('nan'):.0f} ms < 200 ms)")
        sc.check(b"Transfer-Encoding: chunked" in head, "the download is streamed (chunked)")
        # CSV: header + one line per sample; chunk-size lines of the chunked framing add their own newlines.
        sc.check(newlines >= rows + 1, f"every sample arrived ({newlines} newlines for {rows} rows)")
        sc.check(max(rss_max) - rss0 < 100, f"the download is not built in memory (RSS {rss0} -> {max(rss_max)} MB)")
        sc.check(max(lat) < 1000, f"health answers during the download (max {max(lat):.0f} ms)")
    finally:
        srv.close()


# ----------------------------------------------------------------------------------------------
def main():
    if not os.access(SERVER_BIN, os.X_OK):
        print(f"no server binary at {SERVER_BIN}", file=sys.stderr)
        return 2
    os.makedirs(OUT, exist_ok=True)
    chosen = ARGS.only or SCENARIOS
    with open(SERVER_BIN, "rb") as f:
        digest = hashlib.sha1(f.read()).hexdigest()
    print(f"abuse campaign: {SERVER_BIN} (sha1 {digest[:12]}), scenarios {','.join(chosen)}{' (quick)' if ARGS.quick else ''}, "
          f"seed {ARGS.seed}, out {OUT}", flush=True)
    results = {}
    for name in SCENARIOS:
        if name not in chosen:
            continue
        sc = Scenario(name)
        print(f"--- {name}", flush=True)
        try:
            globals()[name](sc)
        except Exception as e:  # noqa: BLE001 - a broken scenario is a failed scenario, the others still run
            import traceback
            traceback.print_exc()
            sc.check(False, f"scenario aborted: {e.__class__.__name__}: {e}")
        print(sc.line(), flush=True)
        results[name] = sc.summary()
    summary = {"binary": SERVER_BIN, "sha1": digest, "quick": ARGS.quick, "seed": ARGS.seed,
               "passed": all(r["passed"] for r in results.values()), "scenarios": results}
    with open(os.path.join(OUT, "abuse-summary.json"), "w") as f:
        json.dump(summary, f, indent=1, default=str)
    print(json.dumps({"passed": summary["passed"], "scenarios": {k: {"passed": v["passed"], "failures": v["failure_count"],
                      "figures": v["figures"]} for k, v in results.items()}}, default=str))
    return 0 if summary["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
