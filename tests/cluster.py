"""A single-node SLURM (munge, slurmctld, slurmd) and an MLflow tracking server on PostgreSQL,
started in one temporary folder for the cluster system tests and stopped by PID.

Nothing outside that folder is touched: the daemons get their own config, key, sockets, state
and log files there and their own ports on 127.0.0.1; the commands find them through
SLURM_CONF. Starting needs root (slurmd runs jobs as the submitting user, PostgreSQL as the
``postgres`` user) and Debian's packages (slurmctld, slurmd, slurm-client, munge, postgresql);
:func:`missing` says what is not there, for the test's skip reason.
"""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

from processes import stop_process_group

BINARIES = ("munged", "slurmctld", "slurmd", "sbatch", "squeue", "scontrol", "sinfo", "initdb", "pg_ctl", "createdb")
PG_BIN = Path("/usr/lib/postgresql")


def _which(name: str) -> str | None:
    found = shutil.which(name) or shutil.which(name, path="/usr/sbin:/sbin")
    if found is None and PG_BIN.is_dir():
        versions = sorted(PG_BIN.glob(f"*/bin/{name}"))
        found = str(versions[-1]) if versions else None
    return found


def missing() -> str | None:
    """Why the cluster cannot be started here (one sentence), or None."""
    if os.geteuid() != 0:
        return "the cluster test starts slurmd and PostgreSQL, which needs root"
    absent = [b for b in BINARIES if _which(b) is None]
    if absent:
        return (f"not installed: {', '.join(absent)} (Debian: apt-get install slurmctld slurmd slurm-client munge "
                "postgresql)")
    try:
        import pwd

        pwd.getpwnam("postgres")
    except KeyError:
        return "there is no postgres user (Debian's postgresql package creates it)"
    for module in ("psycopg", "submitit"):
        try:
            __import__(module)
        except ImportError:
            return f"the Python package {module} is missing: pip install -e '.[dev,server]'"
    return None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(check, what: str, timeout: float, log: Path | None = None):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if check():
            return
        time.sleep(0.5)
    tail = log.read_text(errors="replace")[-2000:] if log and log.exists() else ""
    raise RuntimeError(f"{what} did not come up in {timeout:.0f} s\n{tail}")


class Cluster:
    """The running services; :meth:`stop` ends each one it started, by PID, in reverse order."""

    def __init__(self):
        self.root = Path(tempfile.mkdtemp(prefix="crowd_pinn-cluster-"))
        self.root.chmod(0o755)  # the postgres user reads its data folder below it
        self.pids: list[tuple[str, int]] = []
        self.env = dict(os.environ, SLURM_CONF=str(self.root / "slurm.conf"))
        self.tracking_uri = ""

    # munge: the authentication SLURM's daemons and clients share
    def start_munge(self):
        key, sock = self.root / "munge.key", self.root / "munge.sock"
        key.write_bytes(os.urandom(1024))
        key.chmod(0o600)
        subprocess.run([_which("munged"), "--force", f"--key-file={key}", f"--socket={sock}",
                        f"--pid-file={self.root / 'munged.pid'}", f"--log-file={self.root / 'munged.log'}",
                        f"--seed-file={self.root / 'munged.seed'}"], check=True, capture_output=True, timeout=30)
        _wait(lambda: (self.root / "munged.pid").is_file(), "munged", 20, self.root / "munged.log")
        self.pids.append(("munged", int((self.root / "munged.pid").read_text().split()[0])))
        return sock

    def start_slurm(self, cpus: int):
        sock = self.start_munge()
        host = socket.gethostname().split(".")[0]
        (self.root / "state").mkdir()
        (self.root / "spool").mkdir()
        (self.root / "slurm.conf").write_text("\n".join([
            "ClusterName=crowdpinn", f"SlurmctldHost={host}", "SlurmUser=root", "SlurmdUser=root",
            f"SlurmctldPort={free_port()}", f"SlurmdPort={free_port()}", "AuthType=auth/munge", "CredType=cred/munge",
            f"AuthInfo=socket={sock}", f"StateSaveLocation={self.root / 'state'}", f"SlurmdSpoolDir={self.root / 'spool'}",
            f"SlurmctldPidFile={self.root / 'slurmctld.pid'}", f"SlurmdPidFile={self.root / 'slurmd.pid'}",
            f"SlurmctldLogFile={self.root / 'slurmctld.log'}", f"SlurmdLogFile={self.root / 'slurmd.log'}",
            "ProctrackType=proctrack/linuxproc", "TaskPlugin=task/none", "SelectType=select/cons_tres",
            "SelectTypeParameters=CR_Core", "SchedulerType=sched/backfill", "JobCompType=jobcomp/none",
            "AccountingStorageType=accounting_storage/none", "JobAcctGatherType=jobacct_gather/none",
            "MpiDefault=none", "ReturnToService=2", "SlurmdTimeout=300", "InactiveLimit=0", "KillWait=30",
            "MinJobAge=600",
            f"NodeName={host} CPUs={cpus} RealMemory=4000 State=UNKNOWN",
            "PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP", ""]))
        for daemon in ("slurmctld", "slurmd"):
            subprocess.run([_which(daemon), "-f", str(self.root / "slurm.conf")], check=True, env=self.env,
                           capture_output=True, timeout=60)
            pid_file = self.root / f"{daemon}.pid"
            _wait(pid_file.is_file, daemon, 30, self.root / f"{daemon}.log")
            self.pids.append((daemon, int(pid_file.read_text().split()[0])))

        def idle():
            r = subprocess.run([_which("sinfo"), "-h", "-o", "%T"], env=self.env, capture_output=True, text=True)
            return r.returncode == 0 and r.stdout.strip() == "idle"
        _wait(idle, "the SLURM node", 60, self.root / "slurmd.log")

    def start_postgres(self) -> str:
        data, port = self.root / "pg", free_port()
        data.mkdir()
        shutil.chown(data, "postgres", "postgres")
        run_as = ["runuser", "-u", "postgres", "--"]
        subprocess.run(run_as + [_which("initdb"), "-D", str(data), "-A", "trust", "-U", "postgres"], check=True,
                       capture_output=True, timeout=120)
        subprocess.run(run_as + [_which("pg_ctl"), "-D", str(data), "-l", str(data / "server.log"), "-w", "-t", "60",
                                 "-o", f"-p {port} -k {data} -c listen_addresses=127.0.0.1", "start"],
                       check=True, capture_output=True, timeout=120)
        self.pids.append(("postgres", int((data / "postmaster.pid").read_text().split()[0])))
        subprocess.run(run_as + [_which("createdb"), "-h", "127.0.0.1", "-p", str(port), "mlflow"], check=True,
                       capture_output=True, timeout=60)
        return f"postgresql://postgres@127.0.0.1:{port}/mlflow"

    def start_mlflow(self, store: str) -> str:
        port = free_port()
        log = self.root / "mlflow-server.log"
        mlflow = str(Path(sys.executable).parent / "mlflow")
        with open(log, "wb") as out:
            p = subprocess.Popen([mlflow, "server", "--backend-store-uri", store, "--artifacts-destination",
                                  (self.root / "artifacts").as_uri(), "--host", "127.0.0.1", "--port", str(port),
                                  "--workers", "1"], stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        self.pids.append(("mlflow server", p.pid))
        self.tracking_uri = f"http://127.0.0.1:{port}"

        def healthy():
            try:
                return urllib.request.urlopen(self.tracking_uri + "/health", timeout=2).status == 200
            except OSError:
                return False
        _wait(healthy, "the MLflow server", 180, log)
        return self.tracking_uri

    def squeue(self, *args: str) -> str:
        return subprocess.run([_which("squeue"), "-h", *args], env=self.env, capture_output=True, text=True).stdout

    def scontrol(self, *args: str):
        subprocess.run([_which("scontrol"), *args], env=self.env, check=True, capture_output=True, timeout=60)

    def stop(self):
        """SIGTERM to each service this cluster started (the MLflow server's whole process group),
        newest first, then SIGKILL to any still alive after 30 s."""
        for name, pid in reversed(self.pids):
            if name == "mlflow server":  # with the job consumers it spawns
                stop_process_group(pid, grace_s=60)
                continue
            try:
                os.kill(pid, signal.SIGINT if name == "postgres" else signal.SIGTERM)
            except ProcessLookupError:
                continue
            deadline = time.time() + 30
            while time.time() < deadline and _alive(pid):
                time.sleep(0.2)
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        self.pids.clear()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a child of ours that exited but was not reaped yet
        return os.waitpid(pid, os.WNOHANG) == (0, 0)
    except ChildProcessError:
        return True
