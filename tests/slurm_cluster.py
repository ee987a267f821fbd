"""A real one-node SLURM cluster for the tests: munged, MariaDB, slurmdbd, slurmctld and slurmd.

Everything lives in one temporary folder (configs, state, spool, sockets, logs) on free loopback
ports, so the system's own services (if any) are never touched. Job accounting goes through
slurmdbd into a private MariaDB, which gives Snakemake's SLURM executor its ``sacct`` and the
tests every job's state, elapsed time and peak memory. ``stop()`` ends the daemons by their PIDs.
"""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path

DAEMONS = ("munged", "mariadbd", "slurmdbd", "slurmctld", "slurmd")
CLUSTER = "liverstudy"
ACCOUNT = "liverstudy"


class ClusterUnavailable(RuntimeError):
    """SLURM cannot start here (not installed, not root)."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(what: str, ok, timeout: float = 30.0, log: Path | None = None) -> None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if ok():
            return
        time.sleep(0.2)
    tail = log.read_text()[-2000:] if log and log.exists() else ""
    raise RuntimeError(f"{what} did not come up within {timeout:.0f} s\n{tail}")


class SlurmCluster:
    def __init__(self, cpus: int | None = None, memory_mb: int | None = None):
        missing = [d for d in DAEMONS + ("sbatch", "sacct", "sacctmgr", "mungekey", "mariadb-install-db")
                   if shutil.which(d) is None and not Path(f"/usr/sbin/{d}").exists()]
        if missing:
            raise ClusterUnavailable(f"not installed: {', '.join(missing)} (make test-slurm installs them)")
        if os.geteuid() != 0:
            raise ClusterUnavailable("the test cluster's daemons run as root")
        self.dir = Path(tempfile.mkdtemp(prefix="ls-slurm-"))
        self.cpus = cpus or os.cpu_count()
        total_mb = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2**20
        self.memory_mb = memory_mb or int(0.8 * total_mb)
        self.host = socket.gethostname().split(".")[0]
        self.ports = {k: _free_port() for k in ("db", "dbd", "ctld", "d")}
        self.pids: dict[str, int] = {}
        self._mariadbd: subprocess.Popen | None = None

    # ------------------------------------------------------------------ environment
    @property
    def env(self) -> dict[str, str]:
        """What a client (sbatch, sacct, Snakemake) needs to talk to this cluster."""
        return {"SLURM_CONF": str(self.dir / "slurm.conf"), "USER": "root"}

    def run(self, *cmd: str, check: bool = True) -> str:
        proc = subprocess.run(cmd, env={**os.environ, **self.env}, capture_output=True, text=True)
        if check and proc.returncode:
            raise RuntimeError(f"{' '.join(cmd)}: {proc.stderr.strip()}")
        return proc.stdout

    # ------------------------------------------------------------------ start / stop
    def start(self) -> SlurmCluster:
        try:
            self._write_configs()
            self._start_munge()
            self._start_mariadb()
            self._start_slurmdbd()
            self._start(["slurmctld"], "slurmctld")
            self._start(["slurmd"], "slurmd")
            _wait("node idle in sinfo", lambda: self.run("sinfo", "-h", "-o", "%T", check=False).strip() == "idle",
                  log=self.dir / "slurmd.log")
        except Exception:
            self.stop()
            raise
        return self

    def stop(self) -> None:
        for name in reversed(DAEMONS):
            pid = self.pids.pop(name, None) or self._pid_from_file(name)
            if pid is None:
                continue
            try:
                os.kill(pid, signal.SIGTERM)
            except ProcessLookupError:
                continue
            if name == "mariadbd" and self._mariadbd is not None:     # our own child: reap it
                try:
                    self._mariadbd.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    self._mariadbd.kill()
                continue
            for _ in range(200):
                try:
                    os.kill(pid, 0)
                except ProcessLookupError:
                    break
                time.sleep(0.1)
            else:
                os.kill(pid, signal.SIGKILL)
        shutil.rmtree(self.dir, ignore_errors=True)

    def _pid_from_file(self, name: str) -> int | None:
        path = self.dir / f"{name}.pid"
        try:
            return int(path.read_text().split()[0])
        except (OSError, ValueError, IndexError):
            return None

    def _start(self, cmd: list[str], name: str) -> None:
        subprocess.run(cmd, env={**os.environ, **self.env}, check=True, capture_output=True)
        _wait(f"{name} pid file", lambda: self._pid_from_file(name) is not None, log=self.dir / f"{name}.log")
        self.pids[name] = self._pid_from_file(name)

    def _start_munge(self) -> None:
        m = self.dir / "munge"
        m.mkdir(mode=0o700)
        subprocess.run(["mungekey", "-c", "-k", str(m / "munge.key")], check=True, capture_output=True)
        subprocess.run(["munged", "--force", "-S", str(self.socket), "--key-file", str(m / "munge.key"),
                        "--pid-file", str(self.dir / "munged.pid"), "--log-file", str(m / "munged.log"),
                        "--seed-file", str(m / "munge.seed")], check=True, capture_output=True)
        _wait("munged", self.socket.exists)
        self.pids["munged"] = self._pid_from_file("munged")

    def _start_mariadb(self) -> None:
        db = self.dir / "db"
        subprocess.run(["mariadb-install-db", "--no-defaults", f"--datadir={db}", "--user=root",
                        "--auth-root-authentication-method=normal", "--skip-test-db"],
                       check=True, capture_output=True)
        sock = self.dir / "mysql.sock"
        self._mariadbd = subprocess.Popen(
            ["mariadbd", "--no-defaults", f"--datadir={db}", "--user=root", f"--socket={sock}",
             f"--port={self.ports['db']}", "--bind-address=127.0.0.1", "--skip-name-resolve",
             f"--pid-file={self.dir / 'mariadbd.pid'}", f"--log-error={self.dir / 'mariadb.log'}"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        client = ["mariadb", "--no-defaults", "-S", str(sock), "-uroot"]
        _wait("mariadbd", lambda: subprocess.run(client + ["-e", "select 1"], capture_output=True).returncode == 0,
              log=self.dir / "mariadb.log")
        self.pids["mariadbd"] = self._pid_from_file("mariadbd")
        subprocess.run(client + ["-e", "CREATE USER 'slurm'@'127.0.0.1' IDENTIFIED BY 'slurm'; "
                                 "CREATE DATABASE slurm_acct_db; "
                                 "GRANT ALL ON slurm_acct_db.* TO 'slurm'@'127.0.0.1';"], check=True)

    def _start_slurmdbd(self) -> None:
        subprocess.run(["slurmdbd"], env={**os.environ, **self.env}, check=True, capture_output=True)
        _wait("slurmdbd", lambda: subprocess.run(["sacctmgr", "-n", "show", "cluster"], capture_output=True,
                                                 env={**os.environ, **self.env}).returncode == 0,
              log=self.dir / "slurmdbd.log")
        self.pids["slurmdbd"] = self._pid_from_file("slurmdbd")
        self.run("sacctmgr", "-i", "add", "cluster", CLUSTER)
        self.run("sacctmgr", "-i", "add", "account", ACCOUNT, f"cluster={CLUSTER}")
        self.run("sacctmgr", "-i", "add", "user", "root", f"account={ACCOUNT}", f"cluster={CLUSTER}")

    @property
    def socket(self) -> Path:
        return self.dir / "munge" / "munge.socket"

    def _write_configs(self) -> None:
        d, p = self.dir, self.ports
        for sub in ("state", "spool"):
            (d / sub).mkdir()
        (d / "slurm.conf").write_text(f"""\
ClusterName={CLUSTER}
SlurmctldHost={self.host}(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket={self.socket}
CredType=cred/munge
StateSaveLocation={d}/state
SlurmdSpoolDir={d}/spool
SlurmctldPidFile={d}/slurmctld.pid
SlurmdPidFile={d}/slurmd.pid
SlurmctldPort={p['ctld']}
SlurmdPort={p['d']}
SlurmctldLogFile={d}/slurmctld.log
SlurmdLogFile={d}/slurmd.log
# no cgroups: processes tracked through /proc, no task binding
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/linux
JobAcctGatherFrequency=task=1
AccountingStorageType=accounting_storage/slurmdbd
AccountingStorageHost=127.0.0.1
AccountingStoragePort={p['dbd']}
AccountingStoragePass={self.socket}
AccountingStoreFlags=job_comment
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
# srun steps get PMIx, as on most clusters: Debian's Open MPI cannot start (even as a singleton) in an srun
# step without it ("OMPI was not built with SLURM's PMI support")
MpiDefault=pmix
ReturnToService=2
SchedulerParameters=sched_interval=2
NodeName={self.host} NodeAddr=127.0.0.1 CPUs={self.cpus} RealMemory={self.memory_mb} State=UNKNOWN
PartitionName=main Nodes=ALL Default=YES MaxTime=INFINITE State=UP
""")
        dbd = d / "slurmdbd.conf"
        dbd.write_text(f"""\
AuthType=auth/munge
AuthInfo=socket={self.socket}
DbdAddr=127.0.0.1
DbdHost=localhost
DbdPort={p['dbd']}
SlurmUser=root
PidFile={d}/slurmdbd.pid
LogFile={d}/slurmdbd.log
StorageType=accounting_storage/mysql
StorageHost=127.0.0.1
StoragePort={p['db']}
StorageUser=slurm
StoragePass=slurm
StorageLoc=slurm_acct_db
""")
        dbd.chmod(0o600)

    # ------------------------------------------------------------------ queries
    def jobs(self) -> list[dict]:
        """Every job the cluster ran: id, state, elapsed [s], comment (rule and wildcards), MaxRSS [MB]."""
        out = self.run("sacct", "-a", "--parsable2", "--noheader", "--starttime", "now-1days",
                       "--format=JobIDRaw,State,ElapsedRaw,Comment,MaxRSS")
        jobs: dict[str, dict] = {}
        for line in out.splitlines():
            jid, state, elapsed, comment, rss = line.split("|")
            main, _, step = jid.partition(".")
            job = jobs.setdefault(main, {"id": int(main), "max_rss_mb": 0.0})
            if not step:
                job.update(state=state.split()[0], elapsed_s=int(elapsed or 0), comment=comment)
            elif rss:
                job["max_rss_mb"] = max(job["max_rss_mb"], _megabytes(rss))
        return sorted(jobs.values(), key=lambda j: j["id"])


def _megabytes(text: str) -> float:
    units = {"K": 1 / 1024, "M": 1.0, "G": 1024.0, "T": 1024.0**2}
    return float(text[:-1]) * units[text[-1]] if text[-1] in units else float(text) / 2**20
