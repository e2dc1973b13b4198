#!/usr/bin/python3
"""A sweep through a real single-node Slurm cluster with accounting (Debian's slurmctld, slurmd,
munge, slurmdbd on a MariaDB server), started by this test in a temporary directory and stopped
again (also on failure). Checks that the Slurm path gives the same members as the local pool,
status while and after the arrays run (with real sacct answers for ended tasks), the import into
the run store, and the resubmission of a member that lost its result.

  /usr/bin/python3 tests/integration/test_sweep_slurm.py BUILD_DIR SOURCE_DIR [--harness-only] [--bench N]

--harness-only: start the cluster, run a two-task array of `true`, check sacct lists its tasks, stop.
--bench N:      no checks; N members of a 4 s experiment via Slurm and via the local pool, timed;
                with --duration S members of S s, with --scheduler-parameters P that line in slurm.conf
                (e.g. batch_sched_delay=0: Slurm's default delays batch scheduling up to 3 s).

Without the Slurm or MariaDB packages the test fails when CI=true and is skipped (exit 77) otherwise.
Every wait is bounded; a cluster that does not come up fails with the daemons' logs.
"""
import getpass
import gzip
import json
import os
import secrets
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from test_server import BUILD, SOURCE, check, failures  # noqa: E402  (and the argv it reads)
import test_server as ts  # noqa: E402  (its count of passed checks)

SIM = os.path.join(BUILD, "tools", "hydroarm-sim")
SKIP = 77  # ctest's SKIP_RETURN_CODE for this test
NODE_UP_TIMEOUT_S = 30.0  # measured: the node is idle ~1.5 s after the daemons start
SWEEP_TIMEOUT_S = 180.0  # 6 members of 3 s at 2 in parallel take ~20 s on 2 busy cores
DAEMON_STOP_TIMEOUT_S = 10.0
MAX_ARRAY_SIZE = 4  # task ids 0..3: a sweep of 6 members is two arrays
SLURM_PROGRAMS = ["munged", "slurmctld", "slurmd", "sbatch", "squeue", "sinfo", "scontrol", "scancel",
                  "slurmdbd", "sacct", "sacctmgr", "mariadbd", "mariadb-install-db", "mariadb"]
DB_UP_TIMEOUT_S = 60.0  # measured: MariaDB (install and start) 5-6 s, slurmdbd and the registration ~3 s
ACCT_TIMEOUT_S = 60.0  # slurmctld sends job records to slurmdbd asynchronously


def option(name, default=None):
    args = sys.argv[3:]
    return args[args.index(name) + 1] if name in args[:-1] else default


def which(prog):
    return shutil.which(prog) or shutil.which(prog, path="/usr/sbin:/sbin")


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Cluster:
    """munged, mariadbd, slurmdbd -D, slurmctld -D and slurmd -D on this host, everything under one
    temporary directory. PID 1 is not systemd here and the packages' start scripts are denied: the
    daemons are started by hand, each with its own files, and stopped by PID (in reverse order)."""

    def __init__(self):
        self.dir = tempfile.mkdtemp(prefix="hydroarm-slurm-")
        os.chmod(self.dir, 0o755)  # munged: the socket's directories must be searchable by all
        self.conf = os.path.join(self.dir, "slurm.conf")
        self.sock = os.path.join(self.dir, "munge", "munge.socket")
        self.db_sock = os.path.join(self.dir, "mysql", "mysqld.sock")
        self.dbd_port = free_port()
        self.host = socket.gethostname().split(".")[0]
        self.procs = []
        # Marks every process started here (daemons, slurmstepd, job steps): leftovers are found by it.
        self.env = dict(os.environ, SLURM_CONF=self.conf, HYDROARM_TEST_SLURM=self.dir)

    def path(self, *p):
        return os.path.join(self.dir, *p)

    def write_conf(self):
        user = getpass.getuser()
        ctld_port, slurmd_port = free_port(), free_port()
        lines = [
            "ClusterName=hydroarmtest",
            f"SlurmctldHost={self.host}(127.0.0.1)",
            f"SlurmctldPort={ctld_port}",
            f"SlurmdPort={slurmd_port}",
            f"SlurmUser={user}",
            f"SlurmdUser={user}",
            "AuthType=auth/munge",  # as real clusters: with this test's munged
            "CredType=cred/munge",
            f"AuthInfo=socket={self.sock}",
            "MailProg=/bin/true",  # slurmctld refuses to start without a mail program
            f"StateSaveLocation={self.path('state')}",
            f"SlurmdSpoolDir={self.path('spool')}",
            f"SlurmctldPidFile={self.path('slurmctld.pid')}",
            f"SlurmdPidFile={self.path('slurmd.pid')}",
            f"SlurmctldLogFile={self.path('log', 'slurmctld.log')}",
            f"SlurmdLogFile={self.path('log', 'slurmd.log')}",
            "ProctrackType=proctrack/linuxproc",  # no cgroups in a container
            "TaskPlugin=task/none",
            "SelectType=select/cons_tres",
            "SelectTypeParameters=CR_CPU",  # one task per CPU, memory not scheduled
            "SlurmdParameters=config_overrides",  # CPUs=2 as written, whatever slurmd detects
            "JobAcctGatherType=jobacct_gather/none",  # sacct's JobID, State, ExitCode need no gathering
            # Accounting through this test's slurmdbd: sacct answers for ended tasks.
            "AccountingStorageType=accounting_storage/slurmdbd",
            "AccountingStorageHost=127.0.0.1",
            f"AccountingStoragePort={self.dbd_port}",
            # With munge, the socket of the munged that signs messages to slurmdbd (AuthInfo is
            # not used for them: without this line sacctmgr and slurmctld try /run/munge).
            f"AccountingStoragePass={self.sock}",
            "ReturnToService=2",
            # Small, so the 6-member sweep is split into two arrays (the second with an offset).
            f"MaxArraySize={MAX_ARRAY_SIZE}",
            f"NodeName={self.host} CPUs=2 State=UNKNOWN",
            f"PartitionName=test Nodes={self.host} Default=YES MaxTime=INFINITE State=UP",
        ]
        if option("--scheduler-parameters"):
            lines.append("SchedulerParameters=" + option("--scheduler-parameters"))
        with open(self.conf, "w") as f:
            f.write("\n".join(lines) + "\n")

    def spawn(self, name, argv):
        log = open(self.path("log", name + ".out"), "w")
        p = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=self.env, start_new_session=True)
        self.procs.append((name, p))
        return p

    def start_munge(self):
        os.makedirs(self.path("munge"), mode=0o755)
        key = self.path("munge", "munge.key")
        with open(key, "wb") as f:
            f.write(os.urandom(1024))
        os.chmod(key, 0o400)
        self.spawn("munged", [which("munged"), "--foreground", "--force", f"--socket={self.sock}", f"--key-file={key}",
                              f"--log-file={self.path('munge', 'munged.log')}", f"--pid-file={self.path('munge', 'munged.pid')}",
                              f"--seed-file={self.path('munge', 'munged.seed')}"])
        deadline = time.monotonic() + NODE_UP_TIMEOUT_S
        while time.monotonic() < deadline:
            r = subprocess.run([which("munge"), f"--socket={self.sock}", "-n"], capture_output=True, env=self.env)
            if r.returncode == 0:
                return
            time.sleep(0.1)
        raise RuntimeError("munged did not answer on " + self.sock)

    def wait_for(self, what, argv, timeout):
        """Until argv exits 0 (a daemon that exits first fails at once)."""
        deadline = time.monotonic() + timeout
        r = None
        while time.monotonic() < deadline:
            for name, p in self.procs:
                if p.poll() is not None:
                    raise RuntimeError(f"{name} exited with {p.returncode}")
            r = subprocess.run(argv, capture_output=True, text=True, env=self.env)
            if r.returncode == 0:
                return r
            time.sleep(0.2)
        raise RuntimeError(f"{what} not up after {timeout} s: {' '.join(argv)}: {r and (r.stderr or r.stdout).strip()}")

    def sql(self, statements):
        return self.run([which("mariadb"), "--no-defaults", f"--socket={self.db_sock}", "-uroot", "-e", statements])

    def start_mariadb(self):
        """A MariaDB server of its own: a fresh data directory, TCP on 127.0.0.1 only (slurmdbd
        connects by host and port), a database and user for slurmdbd."""
        t0 = time.monotonic()
        data = self.path("mysql", "data")
        os.makedirs(data)
        small = ["--innodb-log-file-size=8M", "--innodb-buffer-pool-size=64M"]  # not 100 MB of log files
        self.run([which("mariadb-install-db"), "--no-defaults", f"--user={getpass.getuser()}", f"--datadir={data}",
                  "--auth-root-authentication-method=normal", "--skip-test-db", *small], timeout=DB_UP_TIMEOUT_S)
        self.db_port = free_port()
        self.spawn("mariadbd", [which("mariadbd"), "--no-defaults", f"--datadir={data}", f"--socket={self.db_sock}",
                                f"--port={self.db_port}", "--bind-address=127.0.0.1", f"--user={getpass.getuser()}",
                                f"--pid-file={self.path('mysql', 'mysqld.pid')}", f"--log-error={self.path('log', 'mariadbd.err')}", *small])
        self.wait_for("mariadbd", [which("mariadb"), "--no-defaults", f"--socket={self.db_sock}", "-uroot", "-e", "SELECT 1"], DB_UP_TIMEOUT_S)
        self.db_pass = secrets.token_hex(16)
        # root without a password through the socket only (the install makes it for TCP too).
        self.sql(f"DROP USER IF EXISTS 'root'@'127.0.0.1', 'root'@'::1', 'root'@'{socket.gethostname()}'; "
                 "CREATE DATABASE slurm_acct_db; "
                 f"CREATE USER 'slurm'@'127.0.0.1' IDENTIFIED BY '{self.db_pass}'; "
                 "GRANT ALL ON slurm_acct_db.* TO 'slurm'@'127.0.0.1';")
        self.mariadb_s = time.monotonic() - t0

    def start_slurmdbd(self):
        """slurmdbd has no -f: it reads slurmdbd.conf beside $SLURM_CONF. Then the cluster is
        registered before slurmctld starts (slurmctld exits with "no TRES from it" when it cannot
        reach slurmdbd and has no state files)."""
        t0 = time.monotonic()
        conf = self.path("slurmdbd.conf")
        lines = [
            "AuthType=auth/munge",
            f"AuthInfo=socket={self.sock}",
            "DbdAddr=127.0.0.1",
            "DbdHost=localhost",
            f"DbdPort={self.dbd_port}",
            f"SlurmUser={getpass.getuser()}",
            f"LogFile={self.path('log', 'slurmdbd.log')}",
            f"PidFile={self.path('slurmdbd.pid')}",
            "StorageType=accounting_storage/mysql",
            "StorageHost=127.0.0.1",
            f"StoragePort={self.db_port}",
            "StorageLoc=slurm_acct_db",
            "StorageUser=slurm",
            f"StoragePass={self.db_pass}",
        ]
        fd = os.open(conf, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)  # slurmdbd refuses a readable one
        with os.fdopen(fd, "w") as f:
            f.write("\n".join(lines) + "\n")
        self.spawn("slurmdbd", [which("slurmdbd"), "-D"])
        self.wait_for("slurmdbd", ["sacctmgr", "-n", "-P", "list", "cluster"], DB_UP_TIMEOUT_S)
        self.run(["sacctmgr", "-i", "add", "cluster", "hydroarmtest"])
        self.slurmdbd_s = time.monotonic() - t0

    def start(self):
        t0 = time.monotonic()
        for d in ("state", "spool", "log"):
            os.makedirs(self.path(d))
        self.start_munge()
        self.write_conf()
        self.start_mariadb()
        self.start_slurmdbd()
        self.spawn("slurmctld", [which("slurmctld"), "-D", "-f", self.conf])
        self.spawn("slurmd", [which("slurmd"), "-D", "-f", self.conf])
        deadline = time.monotonic() + NODE_UP_TIMEOUT_S
        state = ""
        while time.monotonic() < deadline:
            for name, p in self.procs:
                if p.poll() is not None:
                    raise RuntimeError(f"{name} exited with {p.returncode}")
            r = subprocess.run(["sinfo", "-h", "-n", self.host, "-o", "%T"], capture_output=True, text=True, env=self.env)
            state = r.stdout.strip()
            if r.returncode == 0 and state == "idle":
                self.startup_s = time.monotonic() - t0
                return
            time.sleep(0.2)
        raise RuntimeError(f"node {self.host} not idle after {NODE_UP_TIMEOUT_S} s (sinfo: '{state}')")

    def print_logs(self):
        for root, _, files in os.walk(self.path("log")):
            for f in sorted(files):
                p = os.path.join(root, f)
                with open(p, errors="replace") as fh:
                    tail = fh.read().splitlines()[-40:]
                print(f"---- {p} (last {len(tail)} lines)\n" + "\n".join(tail), flush=True)

    def marked_pids(self):
        """Processes started under this cluster (the marker in their environment), but not us."""
        marker = f"HYDROARM_TEST_SLURM={self.dir}".encode()
        pids = []
        for d in os.listdir("/proc"):
            if not d.isdigit() or int(d) == os.getpid():
                continue
            try:
                with open(f"/proc/{d}/environ", "rb") as f:
                    if marker in f.read().split(b"\0"):
                        pids.append(int(d))
            except OSError:
                pass
        return pids

    def stop(self):
        subprocess.run(["scancel", "--full", "--user", getpass.getuser()], capture_output=True, env=self.env, timeout=30)
        deadline = time.monotonic() + DAEMON_STOP_TIMEOUT_S  # let slurmstepd end the cancelled jobs
        while time.monotonic() < deadline and self.run(["squeue", "-h", "-o", "%i"], check_rc=False).stdout.strip():
            time.sleep(0.2)
        for name, p in reversed(self.procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(DAEMON_STOP_TIMEOUT_S)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        deadline = time.monotonic() + DAEMON_STOP_TIMEOUT_S
        while time.monotonic() < deadline:  # slurmstepd and job steps that outlived slurmd
            leftovers = self.marked_pids()
            if not leftovers:
                break
            for pid in leftovers:
                try:
                    os.kill(pid, signal.SIGKILL)
                except OSError:
                    pass
            time.sleep(0.2)
        else:
            print("WARNING: processes of the test cluster still alive:", self.marked_pids(), flush=True)

    def run(self, argv, check_rc=True, timeout=120):
        r = subprocess.run(argv, capture_output=True, text=True, env=self.env, timeout=timeout)
        if check_rc and r.returncode != 0:
            raise RuntimeError(f"{' '.join(argv)}: exit {r.returncode}\n{r.stdout}\n{r.stderr}")
        return r


def harness_only(c):
    out = c.run(["sbatch", "--parsable", "--array=0-1", f"--output={c.path('log', 'true_%A_%a.out')}", "--wrap=true"]).stdout
    job = out.strip().split(";")[0]
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and c.run(["squeue", "-h", "-j", job, "-o", "%i"]).stdout.strip():
        time.sleep(0.2)
    check(not c.run(["squeue", "-h", "-j", job, "-o", "%i"]).stdout.strip(), "the array of `true` ran")
    rows = wait_sacct(c, job, lambda rows: len(rows) == 2 and all(r.endswith("|COMPLETED|0:0") for r in rows))
    check(rows == [f"{job}_0|COMPLETED|0:0", f"{job}_1|COMPLETED|0:0"], f"sacct lists the array's tasks as JOBID_TASK: {rows}")


def sacct_rows(c, job):
    """What the status asks sacct (sweep/slurm.cpp: query_sacct), for one job."""
    r = c.run(["sacct", "--noheader", "--parsable2", "--allocations", f"--jobs={job}", "--format=JobID,State,ExitCode"])
    return [line for line in r.stdout.splitlines() if line.strip()]


def wait_sacct(c, job, done, timeout=ACCT_TIMEOUT_S):
    """sacct's rows for job once done(rows) (slurmctld sends the records to slurmdbd a moment after)."""
    deadline = time.monotonic() + timeout
    rows = sacct_rows(c, job)
    while not done(rows) and time.monotonic() < deadline:
        time.sleep(0.5)
        rows = sacct_rows(c, job)
    print(f"sacct -j {job}:", rows, flush=True)
    return rows


def sweep_spec(path, duration_s, seeds, payloads):
    """payloads x seeds members of swing_diarc_ls shortened to duration_s, decimated every 10."""
    with open(os.path.join(SOURCE, "experiments", "swing_diarc_ls.json")) as f:
        base = json.load(f)
    base["duration_s"] = duration_s
    spec = {
        "name": "slurm test",
        "description": "the Slurm integration test",
        "base": base,
        "axes": [{"field": "payload_kg", "values": payloads}, {"field": "seed", "values": seeds}],
        "keep": {"mode": "decimated", "every": 10},
    }
    with open(path, "w") as f:
        json.dump(spec, f, indent=2)
    return len(payloads) * len(seeds)


def status(c, d):
    r = c.run([SIM, "sweep", "status", d, "--json"])
    return json.loads(r.stdout)


def wait_done(c, d, total, timeout=SWEEP_TIMEOUT_S):
    deadline = time.monotonic() + timeout
    seen = set()
    st = {}
    while time.monotonic() < deadline:
        st = status(c, d)
        seen.update(m["state"] for m in st["members"])
        if st["done"] + st["failed"] == total and st["running"] == 0 and st["pending"] == 0:
            return st, seen
        time.sleep(0.5)
    raise RuntimeError(f"{d}: not done after {timeout} s: {json.dumps(st)}")


def submit(c, spec, d, *extra):
    r = c.run([SIM, "sweep", "--spec", spec, "--out", d, "--slurm", *extra])
    return json.loads(r.stdout)


# Fields of a summary that measure the machine, not the run.
WALL_CLOCK = ("wall_time_s", "realtime_factor", "wall_s", "started_at", "finished_at", "elapsed_s")


def strip_wall(x):
    if isinstance(x, dict):
        return {k: strip_wall(v) for k, v in x.items() if k not in WALL_CLOCK}
    if isinstance(x, list):
        return [strip_wall(v) for v in x]
    return x


def store_runs(db):
    con = sqlite3.connect(db)
    rows = con.execute("SELECT kind, sweep_id, sweep_index, sweep_axes, summary FROM runs ORDER BY sweep_index").fetchall()
    con.close()
    return {r[2]: {"kind": r[0], "sweep_id": r[1], "axes": json.loads(r[3]), "summary": json.loads(r[4])} for r in rows}


def import_dir(c, d, db):
    return c.run([SIM, "import", d, "--db", db]).stdout


def member_file(d, i, name):
    return os.path.join(d, "members", f"{i:06d}", name)


def read_json(path):
    with open(path) as f:
        return json.load(f)


def wait_member(c, d, i, state, timeout=60):
    deadline = time.monotonic() + timeout
    m = {}
    while time.monotonic() < deadline:
        m = next((x for x in status(c, d)["members"] if x["index"] == i), {})
        if m.get("state") == state:
            break
        time.sleep(0.5)
    return m


def sweep_test(c, work):
    spec = os.path.join(work, "sweep.json")
    total = sweep_spec(spec, 3.0, [1, 2], [5.0, 22.5, 40.0])
    d1, d2 = os.path.join(work, "d1"), os.path.join(work, "d2")
    tail = total - MAX_ARRAY_SIZE  # members in the second array

    t0 = time.monotonic()
    sub = submit(c, spec, d1, "--max-parallel", "2", "--time", "00:05:00")
    check(sub.get("indices") == total and len(sub.get("job_ids", [])) == 2,
          f"{total} members in two arrays (MaxArraySize {MAX_ARRAY_SIZE}): {sub}")
    with open(os.path.join(d1, "slurm", "sweep.sbatch")) as f:
        script = f.read()
    check(f"#SBATCH --array=0-{MAX_ARRAY_SIZE - 1}%2" in script and "#SBATCH --time=00:05:00" in script
          and "#SBATCH --job-name=hydroarm-slurm_test" in script and "#SBATCH --partition" not in script,
          "the sbatch script's header:\n" + script)
    jobs = read_json(os.path.join(d1, "slurm", "jobs.json"))
    check([(j["offset"], j["indices"]) for j in jobs] == [(0, f"0-{MAX_ARRAY_SIZE - 1}"), (MAX_ARRAY_SIZE, f"{MAX_ARRAY_SIZE}-{total - 1}")]
          and [j["job_id"] for j in jobs] == sub.get("job_ids"), f"jobs.json: {jobs}")
    st, seen = wait_done(c, d1, total)
    print(f"Slurm: {total} members in {time.monotonic() - t0:.1f} s", flush=True)
    check(st["done"] == total and st["failed"] == 0, f"all {total} members done via Slurm: {json.dumps(st)}")
    check(seen & {"pending", "running"}, f"status saw queued or running members while the arrays ran: {seen}")
    check(st["job_ids"] == sub.get("job_ids"), "status lists the submitted job ids")
    check("slurm_note" not in st, f"squeue and sacct answered (no note): {st.get('slurm_note')}")
    first = sub["job_ids"][0] if sub.get("job_ids") else "?"
    rows = wait_sacct(c, first, lambda rows: len(rows) == MAX_ARRAY_SIZE)
    check(rows == [f"{first}_{t}|COMPLETED|0:0" for t in range(MAX_ARRAY_SIZE)],
          f"sacct (slurmdbd on MariaDB) lists the first array's tasks COMPLETED: {rows}")
    check(os.path.isfile(os.path.join(d1, "sweep.csv")), "status wrote sweep.csv")
    second = sub["job_ids"][1] if len(sub.get("job_ids", [])) == 2 else "?"
    check(read_json(member_file(d1, MAX_ARRAY_SIZE, "result.json")).get("slurm_job_id") == f"{second}_0",
          "the second array's task 0 ran member MaxArraySize (the offset)")
    logs = sorted(os.listdir(os.path.join(d1, "slurm", "logs")))
    check(len(logs) == total and f"{second}_{tail - 1}.out" in logs, f"one log per array task: {logs}")

    # sbatch's refusal is the error, naming sbatch and its words; a value that could end an
    # #SBATCH line is refused before anything runs. Neither adds to jobs.json.
    os.remove(member_file(d1, 0, "result.json"))
    r = c.run([SIM, "sweep", "--spec", spec, "--out", d1, "--slurm", "--partition", "nosuch"], check_rc=False)
    check(r.returncode == 1 and "sbatch" in r.stderr and "partition" in r.stderr.lower(),
          f"an unknown partition fails with sbatch's error: {r.returncode} {r.stderr.strip()}")
    r = c.run([SIM, "sweep", "--spec", spec, "--out", d1, "--slurm", "--partition", "test\n#SBATCH --wrap=id"], check_rc=False)
    check(r.returncode == 1 and "--partition" in r.stderr, f"a partition with a newline is refused: {r.stderr.strip()}")
    check(len(read_json(os.path.join(d1, "slurm", "jobs.json"))) == 2, "failed submissions add no job")
    c.run([SIM, "sweep", "--spec", spec, "--out", d1, "--index", "0"])  # member 0 again, here

    # Without Slurm's commands (a machine outside the cluster) the status is the files'.
    r = subprocess.run([SIM, "sweep", "status", d1, "--json"], capture_output=True, text=True, env=dict(c.env, PATH="/nonexistent"))
    st = json.loads(r.stdout) if r.returncode == 0 else {}
    check(st.get("done") == total and "squeue could not run" in st.get("slurm_note", ""),
          f"status without squeue: from the files, with a note: {r.returncode} {st} {r.stderr}")

    # Nothing left to do: a second --slurm submits nothing.
    again = submit(c, spec, d1)
    check(again.get("indices") == 0 and again.get("job_ids") == [], f"a finished sweep submits nothing: {again}")

    # A member that lost its result is submitted alone and runs again (in the second block: offset).
    lost = MAX_ARRAY_SIZE + 1
    os.remove(member_file(d1, lost, "result.json"))
    check(status(c, d1)["done"] == total - 1, "a member without result.json is not done")
    resub = submit(c, spec, d1, "--max-parallel", "2")
    check(resub.get("indices") == 1 and len(resub.get("job_ids", [])) == 1, f"only the lost member is resubmitted: {resub}")
    jobs = read_json(os.path.join(d1, "slurm", "jobs.json"))
    check(len(jobs) == 3 and jobs[2]["indices"] == str(lost) and jobs[2]["offset"] == MAX_ARRAY_SIZE,
          f"jobs.json records the resubmission: {jobs}")
    st, _ = wait_done(c, d1, total)
    check(st["done"] == total, f"the resubmitted member completed: {json.dumps(st)}")

    # Array tasks that end without a result are failed with Slurm's state: one exits 3 in place of
    # hydroarm-sim (FAILED), one is cancelled while it runs (CANCELLED).
    bad = os.path.join(work, "bad")
    shutil.copytree(d1, bad)
    victim = MAX_ARRAY_SIZE  # block 1, task 0
    for i in (lost, victim):
        shutil.rmtree(os.path.join(bad, "members", f"{i:06d}"))
    block, task = divmod(lost, MAX_ARRAY_SIZE)
    out = f"--output={os.path.join(bad, 'slurm', 'logs', '%A_%a.out')}"
    job = c.run(["sbatch", "--parsable", f"--array={task}", "--wrap=echo about to fail; exit 3", out]).stdout.strip().split(";")[0]
    job2 = c.run(["sbatch", "--parsable", "--array=0", "--wrap=echo about to be cancelled; exec sleep 300", out]).stdout.strip().split(";")[0]
    jobs.append({"job_id": job, "offset": block * MAX_ARRAY_SIZE, "indices": str(lost), "submitted_at": "2026-01-01T00:00:00Z"})
    jobs.append({"job_id": job2, "offset": victim, "indices": str(victim), "submitted_at": "2026-01-01T00:00:00Z"})
    with open(os.path.join(bad, "slurm", "jobs.json"), "w") as f:
        json.dump(jobs, f)
    m = wait_member(c, bad, lost, "failed")
    check(m.get("state") == "failed" and m.get("slurm_job_id") == f"{job}_{task}" and "FAILED exit 3" in m.get("error", "")
          and "about to fail" in m.get("error", ""), f"a task that exits 3 without a result is failed with Slurm's state and its log: {m}")
    m = wait_member(c, bad, victim, "running")
    check(m.get("state") == "running" and m.get("slurm_job_id") == f"{job2}_0", f"the task to cancel runs: {m}")
    c.run(["scancel", job2])
    # Real sacct: squeue says CANCELLED (exit 0:15, the signal), sacct "CANCELLED by UID" (exit 0:0).
    rows = wait_sacct(c, f"{job},{job2}", lambda rows: len(rows) == 2 and rows[1].startswith(f"{job2}_0|CANCELLED by "))
    check(rows == [f"{job}_{task}|FAILED|3:0", f"{job2}_0|CANCELLED by {os.getuid()}|0:0"],
          f"sacct: the task that exited 3 FAILED 3:0, the cancelled one CANCELLED by {os.getuid()}: {rows}")
    st = status(c, bad)
    m = {x["index"]: x for x in st["members"]}
    check(m.get(lost, {}).get("error", "").startswith("Slurm: FAILED exit 3:0\n")
          and m.get(victim, {}).get("error", "").startswith(f"Slurm: CANCELLED by {os.getuid()} exit 0:0\n")
          and "about to be cancelled" in m.get(victim, {}).get("error", "") and "slurm_note" not in st,
          f"sacct's state wins over squeue's for an ended task (CANCELLED by UID), no note: {json.dumps(st)}")
    # sacct alone (squeue not on PATH): the ended tasks' states are sacct's.
    only = os.path.join(work, "sacct-only")
    os.makedirs(only)
    os.symlink(which("sacct"), os.path.join(only, "sacct"))  # the real sacct, nothing else
    r = subprocess.run([SIM, "sweep", "status", bad, "--json"], capture_output=True, text=True, env=dict(c.env, PATH=only))
    st = json.loads(r.stdout) if r.returncode == 0 else {}
    m = {x["index"]: x for x in st.get("members", [])}
    check(m.get(lost, {}).get("error", "").startswith("Slurm: FAILED exit 3:0")
          and m.get(victim, {}).get("error", "").startswith(f"Slurm: CANCELLED by {os.getuid()} exit 0:0")
          and st.get("done") == total - 2 and "squeue could not run" in st.get("slurm_note", "") and "sacct" not in st.get("slurm_note", ""),
          f"without squeue, sacct's states: {json.dumps(st)} {r.stderr}")

    # Import twice: the second adds nothing.
    db1, db2 = os.path.join(work, "s1.db"), os.path.join(work, "s2.db")
    first = json.loads(import_dir(c, d1, db1))
    runs1 = store_runs(db1)
    check(first.get("imported") == total and len(runs1) == total, f"{total} runs imported: {first}")
    second = json.loads(import_dir(c, d1, db1))
    check(second.get("imported") == 0 and second.get("already") == total and len(store_runs(db1)) == total,
          f"a second import adds none: {second}")

    # The same sweep on the local pool: the same members.
    t0 = time.monotonic()
    c.run([SIM, "sweep", "--spec", spec, "--out", d2, "--jobs", "2"], timeout=SWEEP_TIMEOUT_S)
    print(f"local pool: {total} members in {time.monotonic() - t0:.1f} s", flush=True)
    import_dir(c, d2, db2)
    runs2 = store_runs(db2)
    check(sorted(runs1) == list(range(total)) and sorted(runs2) == list(range(total)), "both stores have members 0..N-1")
    differ = set()
    for i in range(total):
        a, b = runs1.get(i, {}).get("summary") or {}, runs2.get(i, {}).get("summary") or {}
        differ |= {k for k in set(a) | set(b) if a.get(k) != b.get(k)}
    print("summary fields that differ between Slurm and local:", sorted(differ), flush=True)
    check(differ <= set(WALL_CLOCK), f"only wall-clock fields differ: {sorted(differ)}")
    for i in range(total):
        a, b = runs1.get(i, {}), runs2.get(i, {})
        check(isinstance(a.get("summary"), dict) and a["summary"].get("sim_time_s"), f"member {i}: a summary in the store")
        check(a.get("kind") == "sweep" and a.get("sweep_id") and a.get("sweep_id") == b.get("sweep_id"),
              f"member {i}: kind sweep, one sweep id")
        check(a.get("axes") == b.get("axes"), f"member {i}: the same axes ({a.get('axes')} vs {b.get('axes')})")
        check(strip_wall(a.get("summary")) == strip_wall(b.get("summary")), f"member {i}: the same summary via Slurm and locally")
    for i in range(total):
        with gzip.open(member_file(d1, i, "samples.csv.gz")) as f1, gzip.open(member_file(d2, i, "samples.csv.gz")) as f2:
            check(f1.read() == f2.read(), f"member {i}: the same samples via Slurm and locally")


def bench(c, work, n, duration_s):
    spec = os.path.join(work, "bench.json")
    seeds = list(range(1, n // 2 + 1))
    total = sweep_spec(spec, duration_s, seeds, [10.0, 30.0])
    d1, d2 = os.path.join(work, "b1"), os.path.join(work, "b2")
    t0 = time.monotonic()
    c.run([SIM, "sweep", "--spec", spec, "--out", d2, "--jobs", "2"], timeout=1200)
    local = time.monotonic() - t0
    t0 = time.monotonic()
    submit(c, spec, d1, "--max-parallel", "2")
    wait_done(c, d1, total, timeout=1200)
    slurm = time.monotonic() - t0

    def walls(d):
        return [read_json(member_file(d, i, "result.json")).get("wall_s", 0.0) for i in range(total)]

    slots = 2
    for name, d, t in (("local pool", d2, local), ("Slurm", d1, slurm)):
        w = walls(d)
        print(f"bench: {name}: {total} members of {duration_s:g} s, {slots} at a time, in {t:.1f} s = {60 * total / t:.1f} members/min; "
              f"member wall mean {sum(w) / total:.2f} s; per member beyond its own wall {(slots * t - sum(w)) / total:.2f} s", flush=True)


def slurm_missing():
    """None when the Slurm programs are here; else the exit code (a failure in CI, a skip elsewhere)."""
    missing = [p for p in SLURM_PROGRAMS if not which(p)]
    if not missing:
        return None
    msg = "Slurm or MariaDB is not installed (missing " + ", ".join(missing) + "): scripts/install-deps.sh --test installs them"
    if os.environ.get("CI") == "true":
        print("FAIL:", msg, flush=True)
        return 1
    print("SKIP:", msg, flush=True)
    return SKIP


def main():
    if (rc := slurm_missing()) is not None:
        return rc
    if not os.path.isfile(SIM) and "--harness-only" not in sys.argv[3:]:
        print("FAIL: no", SIM, flush=True)
        return 1
    c = Cluster()
    ok = False
    try:
        c.start()
        print(f"cluster up in {c.startup_s:.1f} s (MariaDB {c.mariadb_s:.1f} s, slurmdbd {c.slurmdbd_s:.1f} s; {c.dir})", flush=True)
        work = c.path("work")
        os.makedirs(work)
        if "--harness-only" in sys.argv[3:]:
            harness_only(c)
        elif "--bench" in sys.argv[3:]:
            bench(c, work, int(option("--bench")), float(option("--duration", "4")))
        else:
            sweep_test(c, work)
        ok = not failures
    except Exception as e:  # noqa: BLE001 - any error fails the test with the cluster's logs
        failures.append(repr(e))
        print("FAIL:", e, flush=True)
    finally:
        if not ok:
            c.print_logs()
        c.stop()
        if ok:
            shutil.rmtree(c.dir, ignore_errors=True)
        else:
            print("kept for inspection:", c.dir, flush=True)
    print(f"{ts.passed} checks passed, {len(failures)} failed", flush=True)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
