"""A real single-node Slurm cluster, with accounting, started and stopped on this machine.

For pytest fixtures (``from slurm_cluster import SlurmCluster, unavailable_reason`` with tests/ on
``sys.path``) and for manual use::

    python tests/slurm_cluster.py start DIR   # prints `export SLURM_CONF=...`, leaves it running
    python tests/slurm_cluster.py stop DIR    # stops what `start DIR` started

A session fixture (submitit calls sbatch and sacct with the submitting process's environment, so
SLURM_CONF must be in ``os.environ`` too)::

    @pytest.fixture(scope="session")
    def slurm(tmp_path_factory):
        if (reason := unavailable_reason()) is not None:
            pytest.skip(f"no Slurm cluster: {reason}")
        with SlurmCluster(tmp_path_factory.mktemp("slurm")) as cluster:
            with pytest.MonkeyPatch.context() as patch:
                patch.setenv("SLURM_CONF", cluster.env["SLURM_CONF"])
                yield cluster

The cluster is munged, MariaDB (database ``slurm_acct_db``), slurmdbd, slurmctld and one slurmd
(node ``localhost``, partition ``debug``), each started as a plain forked daemon with its
configuration, state, logs and pid files under DIR. Accounting is on because submitit reads job
states with ``sacct``: without it a job that ends without a result file makes ``job.result()``
wait forever. The scheduler settings are shortened for tests (credentials expire after 10 s, a
backfill pass every 5 s, SIGKILL 5 s after SIGTERM), so a requeued job restarts in about 11 s.

Needs: Linux, root, and the Debian packages slurmctld, slurmd, slurm-client, slurmdbd, munge and
mariadb-server (Debian 12: Slurm 22.05, MariaDB 10.11); `unavailable_reason` installs them with
apt-get when they are missing. No systemd and no cgroups are needed. The daemons listen on their
fixed ports (slurmctld 6817, slurmd 6818, slurmdbd 6819, MariaDB 3306 on 127.0.0.1) and MariaDB
on /run/mysqld/mysqld.sock, so one cluster runs on a machine at a time. A munged that already
answers on /run/munge/munge.socket.2 is reused and left running.

Costs (measured on a 2-core Debian 12 machine with two CPU-bound processes at nice 10 beside it):
installing the packages about 25 s, once; starting the cluster 7.5-8.5 s in a fresh directory
(MariaDB's system tables and the accounting database are created: about 3.5 s of it), about 2 s
again in the same directory; stopping it 1-3 s. A submitit job returns its result in about 2 s.
Processes left by this VM's pid 1 as zombies (<defunct>) after `stop` are dead: they hold no port.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

PACKAGES = ["slurmctld", "slurmd", "slurm-client", "slurmdbd", "munge", "mariadb-server"]
# The programs the cluster runs; a missing one means the packages are missing.
PROGRAMS = [
    "slurmctld",
    "slurmd",
    "slurmdbd",
    "sinfo",
    "sbatch",
    "srun",
    "sacct",
    "sacctmgr",
    "scontrol",
    "munged",
    "munge",
    "unmunge",
    "mariadbd",
    "mariadb",
    "mariadb-admin",
    "mariadb-install-db",
    "runuser",
]
MUNGE_RUN_DIR = Path("/run/munge")
MUNGE_SOCKET = MUNGE_RUN_DIR / "munge.socket.2"
MUNGE_PID_FILE = MUNGE_RUN_DIR / "munged.pid"
MUNGE_KEY = Path("/etc/munge/munge.key")
MUNGE_LOG = Path("/var/log/munge/munged.log")
# slurmdbd reaches MariaDB as "localhost", which the client library takes as this socket.
MYSQL_RUN_DIR = Path("/run/mysqld")
MYSQL_SOCKET = MYSQL_RUN_DIR / "mysqld.sock"
PORTS = {3306: "MariaDB", 6817: "slurmctld", 6818: "slurmd", 6819: "slurmdbd"}
DATABASE = "slurm_acct_db"
DB_USER = "slurm"
STOP_WAIT_S = 15.0
_SEARCH_PATH = ["/usr/sbin", "/usr/bin", "/sbin", "/bin"]


def _which(name: str) -> str | None:
    """The path of program `name` on PATH or in the system directories, or None."""
    path = os.pathsep.join([os.environ.get("PATH", ""), *_SEARCH_PATH])
    return shutil.which(name, path=path)


def _missing_programs() -> list[str]:
    return [name for name in PROGRAMS if _which(name) is None]


@functools.cache
def unavailable_reason() -> str | None:
    """Why a cluster cannot be started here, in one short line; None when it can.

    Needs Linux and root. When the Slurm, munge or MariaDB programs are missing, installs the
    Debian packages with apt-get (about 25 s); the answer is cached for the process.
    """
    if not sys.platform.startswith("linux"):
        return f"not Linux ({sys.platform})"
    if os.geteuid() != 0:
        return "not root (the Slurm, munge and MariaDB daemons are started as root)"
    if not _missing_programs():
        return None
    apt_get = _which("apt-get")
    if apt_get is None:
        return f"missing {', '.join(_missing_programs())} and no apt-get to install them"
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    install = [apt_get, "install", "-y", "-qq", "--no-install-recommends", *PACKAGES]
    for command in ([apt_get, "update", "-qq"], install):
        try:
            done = subprocess.run(
                command, env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True
            )
        except OSError as error:
            return f"{' '.join(command[:2])} failed: {error}"
        if done.returncode != 0:
            lines = (done.stderr or done.stdout).strip().splitlines() or ["no output"]
            return f"apt-get {command[1]} failed (exit {done.returncode}): {lines[-1]}"
    missing = _missing_programs()
    if missing:
        return f"apt-get installed {' '.join(PACKAGES)} but {', '.join(missing)} is still missing"
    return None


def _tail(path: Path, lines: int = 25) -> str:
    """The last `lines` lines of a log file, or a note that it is missing."""
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return f"(no log at {path})"
    last = text.rstrip().splitlines()[-lines:]
    return f"last lines of {path}:\n" + "\n".join(last) if last else f"({path} is empty)"


def _alive(pid: int) -> bool:
    """Whether process `pid` runs (a zombie counts as gone; a zombie child of ours is reaped)."""
    with contextlib.suppress(ChildProcessError, OSError):
        os.waitpid(pid, os.WNOHANG)
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[-1].split()[0] not in ("Z", "X")


def _exe_name(pid: int) -> str | None:
    """The file name of the program process `pid` runs, or None when it cannot be read."""
    try:
        target = os.readlink(f"/proc/{pid}/exe")
    except OSError:
        return None
    return os.path.basename(target.removesuffix(" (deleted)"))


def _program_files(programs: set[str]) -> set[str]:
    """The file names `programs` may run as: Debian's alternatives make slurmd slurmd-wlm."""
    names = set(programs)
    for program in programs:
        path = _which(program)
        if path is not None:
            names.add(os.path.basename(os.path.realpath(path)))
    return names


def _read_pid(path: Path) -> int | None:
    try:
        return int(path.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def _port_in_use(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.settimeout(0.5)
        return probe.connect_ex(("127.0.0.1", port)) == 0


def _munge_works() -> bool:
    """Whether a running munged answers: `munge -n | unmunge` succeeds."""
    munge, unmunge = _which("munge"), _which("unmunge")
    if munge is None or unmunge is None or not MUNGE_SOCKET.exists():
        return False
    try:
        credential = subprocess.run([munge, "-n"], capture_output=True, timeout=10)
        if credential.returncode != 0:
            return False
        decoded = subprocess.run(
            [unmunge], input=credential.stdout, capture_output=True, timeout=10
        )
    except (OSError, subprocess.TimeoutExpired):
        return False
    return decoded.returncode == 0


def _chown(path: Path, user: str) -> None:
    shutil.chown(path, user, user)


class _StartError(RuntimeError):
    """A start step failed; the message already holds the log's last lines."""


class SlurmCluster:
    """A single-node Slurm cluster with accounting whose files all live under one directory.

    `base` is a scratch directory (created if missing): etc/ holds slurm.conf and slurmdbd.conf,
    run/ the pid files and cluster.json, log/ the daemon logs, state/ and spool/ Slurm's state,
    mysql/ MariaDB's data. `stop` needs nothing but `base`, so a cluster started by one process
    (``python tests/slurm_cluster.py start DIR``) can be stopped by another.
    """

    def __init__(self, base: str | os.PathLike[str]) -> None:
        self.base = Path(base).absolute()
        self.etc = self.base / "etc"
        self.run_dir = self.base / "run"
        self.log_dir = self.base / "log"
        self.state_dir = self.base / "state"
        self.spool_dir = self.base / "spool"
        self.datadir = self.base / "mysql"
        self.mysql_run_dir = self.run_dir / "mysqld"
        self.conf_path = self.etc / "slurm.conf"
        self.dbd_conf_path = self.etc / "slurmdbd.conf"
        self.state_path = self.run_dir / "cluster.json"
        self.env: dict[str, str] = {"SLURM_CONF": str(self.conf_path)}
        self.start_seconds: float | None = None
        self._mariadb: subprocess.Popen[bytes] | None = None
        self._db_password = ""
        self._deadline: float | None = None  # while starting: clients wait no longer than this

    # -- public -----------------------------------------------------------------------------

    def start(self, timeout_s: float = 120) -> float:
        """Start munged, MariaDB, slurmdbd, slurmctld and slurmd, in that order; return seconds.

        Each daemon is waited for (``mariadb-admin ping``, ``sacctmgr -n show cluster``,
        ``scontrol ping``, ``sinfo`` showing the node idle) and the cluster is checked with
        ``srun -t 1 hostname``, all within `timeout_s`. On any failure stops what it started and
        raises RuntimeError with the last lines of the failing daemon's log.
        """
        reason = unavailable_reason()
        if reason is not None:
            raise RuntimeError(f"cannot start a Slurm cluster here: {reason}")
        begin = time.monotonic()
        deadline = begin + timeout_s
        self._check_nothing_running()
        self._deadline = deadline
        try:
            self._make_dirs()
            self._write_configs()
            self._start_munged(deadline)
            self._start_mariadb(deadline)
            self._start_slurmdbd(deadline)
            self._start_slurmctld(deadline)
            self._start_slurmd(deadline)
            self._check_srun(deadline)
        except BaseException as error:
            self._deadline = None
            self.stop()
            if isinstance(error, _StartError):
                raise RuntimeError(f"starting the Slurm cluster in {self.base}: {error}") from None
            if isinstance(error, Exception):
                raise RuntimeError(f"starting the Slurm cluster in {self.base}: {error}") from error
            raise
        self._deadline = None
        self.start_seconds = time.monotonic() - begin
        return self.start_seconds

    def stop(self) -> None:
        """Stop the daemons in reverse order by their pid files; safe to call again.

        Cancels jobs still queued or running first, then SIGTERMs slurmd, slurmctld, slurmdbd,
        MariaDB and (only when this cluster started it) munged, each waited for up to 15 s before
        SIGKILL. Never stops a process by name, nor one whose pid file names another program.
        """
        state = self._read_state()
        self._cancel_jobs()
        self._stop_pid_file(self.run_dir / "slurmd.pid", {"slurmd"})
        self._stop_pid_file(self.run_dir / "slurmctld.pid", {"slurmctld"})
        self._stop_pid_file(self.run_dir / "slurmdbd.pid", {"slurmdbd"})
        self._stop_pid_file(self.mysql_run_dir / "mysqld.pid", {"mariadbd", "mysqld"})
        if self._mariadb is not None:  # started but died or was stopped before its pid file
            if self._mariadb.poll() is None:
                self._stop_pid(self._mariadb.pid, {"mariadbd", "mysqld"})
            self._mariadb.wait()
            self._mariadb = None
        if state.get("munged_started"):
            self._stop_pid_file(Path(state.get("munged_pid_file", MUNGE_PID_FILE)), {"munged"})
            self._write_state(munged_started=False)

    def __enter__(self) -> SlurmCluster:
        if self.start_seconds is None:
            self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    # -- start steps ------------------------------------------------------------------------

    def _check_nothing_running(self) -> None:
        """Refuse to start beside another cluster or MariaDB: the ports and socket are fixed."""
        for port, daemon in PORTS.items():
            if _port_in_use(port):
                raise RuntimeError(
                    f"port {port} ({daemon}) on 127.0.0.1 is already in use: another Slurm "
                    "cluster or MariaDB runs here (`python tests/slurm_cluster.py stop DIR`)"
                )
        if MYSQL_SOCKET.exists() and self._mariadb_admin_ping():
            raise RuntimeError(f"a MariaDB already answers on {MYSQL_SOCKET}")

    def _make_dirs(self) -> None:
        self.base.mkdir(parents=True, exist_ok=True)
        for path in (self.etc, self.run_dir, self.log_dir, self.state_dir, self.spool_dir):
            path.mkdir(exist_ok=True)
            path.chmod(0o755)
        for path in (self.datadir, self.mysql_run_dir, MYSQL_RUN_DIR):
            path.mkdir(parents=True, exist_ok=True)
            _chown(path, "mysql")
            path.chmod(0o755)
        # MariaDB runs as user mysql and exits silently when it cannot reach its datadir, so
        # every directory above it must be traversable (a `mktemp -d` directory is 0700).
        for path in [self.base, *self.base.parents]:
            mode = path.stat().st_mode
            if mode & 0o055 != 0o055:
                path.chmod((mode & 0o7777) | 0o755)

    def _node_line(self) -> str:
        """The NodeName line for this machine, from `slurmd -C`, for the node `localhost`."""
        done = subprocess.run(
            [_which("slurmd") or "slurmd", "-C"],
            capture_output=True,
            text=True,
            timeout=30,
            stdin=subprocess.DEVNULL,
        )
        line = next((x for x in done.stdout.splitlines() if x.startswith("NodeName=")), None)
        if line is None:
            raise _StartError(f"`slurmd -C` printed no NodeName line:\n{done.stdout}{done.stderr}")
        fields = dict(item.split("=", 1) for item in line.split() if "=" in item)
        keys = ["CPUs", "Boards", "SocketsPerBoard", "CoresPerSocket", "ThreadsPerCore"]
        hardware = " ".join(
            f"{key}={fields[key]}" for key in [*keys, "RealMemory"] if key in fields
        )
        return f"NodeName=localhost NodeAddr=127.0.0.1 {hardware} State=UNKNOWN"

    def _write_configs(self) -> None:
        base = self.base
        slurm_conf = f"""\
# Written by tests/slurm_cluster.py: a single-node cluster for tests.
ClusterName=ci
SlurmctldHost=localhost
AuthType=auth/munge
AuthInfo=cred_expire=10
SlurmUser=root
SlurmdUser=root
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
SchedulerParameters=bf_interval=5
MpiDefault=none
SwitchType=switch/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/slurmdbd
AccountingStorageHost=localhost
JobCompType=jobcomp/none
MailProg=/bin/true
ReturnToService=2
KillWait=5
StateSaveLocation={base}/state
SlurmdSpoolDir={base}/spool
SlurmctldPidFile={base}/run/slurmctld.pid
SlurmdPidFile={base}/run/slurmd.pid
SlurmctldLogFile={base}/log/slurmctld.log
SlurmdLogFile={base}/log/slurmd.log
{self._node_line()}
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
"""
        self.conf_path.write_text(slurm_conf)
        self._db_password = secrets.token_hex(12)
        dbd_conf = f"""\
# Written by tests/slurm_cluster.py.
AuthType=auth/munge
DbdHost=localhost
SlurmUser=root
StorageType=accounting_storage/mysql
StorageHost=localhost
StorageUser={DB_USER}
StoragePass={self._db_password}
StorageLoc={DATABASE}
LogFile={base}/log/slurmdbd.log
PidFile={base}/run/slurmdbd.pid
"""
        # slurmdbd refuses a slurmdbd.conf that others can read.
        with contextlib.suppress(FileNotFoundError):
            self.dbd_conf_path.unlink()
        fd = os.open(self.dbd_conf_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as out:
            out.write(dbd_conf)

    def _start_munged(self, deadline: float) -> None:
        if _munge_works():
            self._write_state(munged_started=False)
            return
        MUNGE_RUN_DIR.mkdir(exist_ok=True)
        _chown(MUNGE_RUN_DIR, "munge")
        MUNGE_RUN_DIR.chmod(0o755)
        for path in (Path("/var/lib/munge"), Path("/var/log/munge")):
            path.mkdir(parents=True, exist_ok=True)
            _chown(path, "munge")
        if not MUNGE_KEY.exists():
            self._run_logged("mungekey", ["mungekey", "--create", "--keyfile", str(MUNGE_KEY)])
            _chown(MUNGE_KEY, "munge")
            MUNGE_KEY.chmod(0o600)
        self._write_state(munged_started=True)
        with contextlib.suppress(FileNotFoundError):
            MUNGE_PID_FILE.unlink()  # stale: no munged answers
        self._run_logged(
            "munged", ["runuser", "-u", "munge", "--", _which("munged") or "munged"], MUNGE_LOG
        )
        self._wait(deadline, "munged to answer", _munge_works, MUNGE_LOG, MUNGE_PID_FILE)

    def _start_mariadb(self, deadline: float) -> None:
        error_log = self.datadir / "mariadb.err"
        if not (self.datadir / "mysql").is_dir():
            self._run_logged(
                "mariadb-install-db",
                [
                    "mariadb-install-db",
                    "--no-defaults",
                    "--user=mysql",
                    f"--datadir={self.datadir}",
                    "--skip-test-db",
                    "--auth-root-authentication-method=socket",
                ],
                timeout=max(1.0, deadline - time.monotonic()),
            )
        out = (self.log_dir / "mariadbd.out").open("ab")
        with out:
            self._mariadb = subprocess.Popen(
                [
                    _which("mariadbd") or "mariadbd",
                    "--no-defaults",
                    "--user=mysql",
                    f"--datadir={self.datadir}",
                    f"--socket={MYSQL_SOCKET}",
                    f"--pid-file={self.mysql_run_dir / 'mysqld.pid'}",
                    "--bind-address=127.0.0.1",
                    "--skip-log-bin",
                    "--innodb-buffer-pool-size=64M",
                    f"--log-error={error_log}",
                ],
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        process = self._mariadb

        def ready() -> bool:
            if process.poll() is not None:
                raise _StartError(
                    f"mariadbd exited with status {process.returncode}\n{_tail(error_log)}"
                )
            return self._mariadb_admin_ping()

        self._wait(deadline, "MariaDB to answer `mariadb-admin ping`", ready, error_log)
        password = self._db_password
        sql = (
            f"CREATE DATABASE IF NOT EXISTS {DATABASE};"
            f"CREATE OR REPLACE USER '{DB_USER}'@'localhost' IDENTIFIED BY '{password}';"
            f"CREATE OR REPLACE USER '{DB_USER}'@'127.0.0.1' IDENTIFIED BY '{password}';"
            f"GRANT ALL PRIVILEGES ON {DATABASE}.* TO '{DB_USER}'@'localhost';"
            f"GRANT ALL PRIVILEGES ON {DATABASE}.* TO '{DB_USER}'@'127.0.0.1';"
            "FLUSH PRIVILEGES;"
        )
        command = ["mariadb", "--no-defaults", f"--socket={MYSQL_SOCKET}", "-u", "root", "-e", sql]
        done = subprocess.run(command, capture_output=True, text=True, timeout=30)
        if done.returncode != 0:
            raise _StartError(f"creating {DATABASE} and its user failed:\n{done.stderr.strip()}")

    def _start_slurmdbd(self, deadline: float) -> None:
        log = self.log_dir / "slurmdbd.log"
        self._launch("slurmdbd", ["slurmdbd"], log)
        self._wait(
            deadline,
            "slurmdbd to answer `sacctmgr -n show cluster`",
            lambda: self._client(["sacctmgr", "-n", "show", "cluster"]).returncode == 0,
            log,
            self.run_dir / "slurmdbd.pid",
        )

    def _start_slurmctld(self, deadline: float) -> None:
        log = self.log_dir / "slurmctld.log"
        self._launch("slurmctld", ["slurmctld"], log)
        self._wait(
            deadline,
            "slurmctld to answer `scontrol ping`",
            lambda: "UP" in self._client(["scontrol", "ping"]).stdout,
            log,
            self.run_dir / "slurmctld.pid",
        )

    def _start_slurmd(self, deadline: float) -> None:
        log = self.log_dir / "slurmd.log"
        self._launch("slurmd", ["slurmd", "-N", "localhost"], log)
        self._wait(
            deadline,
            "the node to be idle in `sinfo -h -o %T`",
            lambda: self._client(["sinfo", "-h", "-o", "%T"]).stdout.strip() == "idle",
            log,
            self.run_dir / "slurmd.pid",
        )

    def _check_srun(self, deadline: float) -> None:
        remaining = max(5.0, deadline - time.monotonic())
        done = self._client(["srun", "-t", "1", "hostname"], timeout=min(60.0, remaining))
        if done.returncode != 0:
            raise _StartError(
                f"`srun -t 1 hostname` failed (exit {done.returncode}): {done.stderr.strip()}\n"
                + _tail(self.log_dir / "slurmd.log")
            )

    # -- helpers ----------------------------------------------------------------------------

    def _client_env(self) -> dict[str, str]:
        return {**os.environ, **self.env}

    def _client(self, command: list[str], timeout: float = 10.0) -> subprocess.CompletedProcess:
        """Run a Slurm client with this cluster's SLURM_CONF; a timeout reads as exit 124."""
        if self._deadline is not None:
            timeout = max(1.0, min(timeout, self._deadline - time.monotonic()))
        try:
            return subprocess.run(
                command,
                env=self._client_env(),
                capture_output=True,
                text=True,
                timeout=timeout,
                stdin=subprocess.DEVNULL,
            )
        except subprocess.TimeoutExpired:
            return subprocess.CompletedProcess(command, 124, "", f"timed out after {timeout} s")

    def _mariadb_admin_ping(self) -> bool:
        command = ["mariadb-admin", "--no-defaults", f"--socket={MYSQL_SOCKET}", "ping"]
        try:
            done = subprocess.run(command, capture_output=True, timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            return False
        return done.returncode == 0

    def _launch(self, name: str, command: list[str], log: Path) -> None:
        """Start Slurm daemon `name`, removing a stale pid file first (nothing listens: checked)."""
        with contextlib.suppress(FileNotFoundError):
            (self.run_dir / f"{name}.pid").unlink()
        self._run_logged(name, command, log)

    def _run_logged(
        self, name: str, command: list[str], log: Path | None = None, timeout: float = 60.0
    ) -> None:
        """Run a command that returns at once (a daemon forks) with its output in log/NAME.out.

        Output goes to a file, not a pipe: a forked daemon that kept the pipe open would hold
        the call until it exits.
        """
        out_path = self.log_dir / f"{name}.out"
        with out_path.open("ab") as out:
            process = subprocess.Popen(
                command,
                env=self._client_env(),
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        try:
            returncode = process.wait(timeout=timeout)
        except BaseException as error:
            # Kill the command's whole process group: mariadb-install-db runs a bootstrap
            # mariadbd that would outlive a kill of the script alone.
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGKILL)
            process.wait()
            if isinstance(error, subprocess.TimeoutExpired):
                raise _StartError(
                    f"`{' '.join(command)}` did not return in {timeout:.0f} s\n{_tail(out_path)}"
                ) from None
            raise
        if returncode != 0:
            raise _StartError(
                f"`{' '.join(command)}` failed (exit {returncode})\n{_tail(out_path)}"
                + (f"\n{_tail(log)}" if log is not None else "")
            )

    def _wait(
        self,
        deadline: float,
        what: str,
        ready: Callable[[], bool],
        log: Path,
        pid_file: Path | None = None,
    ) -> None:
        """Poll `ready` until it is true; fail at the deadline or when the daemon has exited."""
        while True:
            if ready():
                return
            if pid_file is not None:
                pid = _read_pid(pid_file)
                if pid is not None and not _alive(pid):
                    raise _StartError(
                        f"the daemon of {pid_file} exited while waiting for {what}\n{_tail(log)}"
                    )
            if time.monotonic() > deadline:
                raise _StartError(f"timed out waiting for {what}\n{_tail(log)}")
            time.sleep(0.25)

    def _cancel_jobs(self) -> None:
        """Cancel this cluster's jobs, so that no job step outlives slurmd; up to ~15 s."""
        pid = _read_pid(self.run_dir / "slurmctld.pid")
        if pid is None or not _alive(pid) or _exe_name(pid) not in _program_files({"slurmctld"}):
            return
        jobs = self._client(["squeue", "-h", "-o", "%i"]).stdout.split()
        if not jobs:
            return
        self._client(["scancel", *jobs])
        deadline = time.monotonic() + STOP_WAIT_S
        while time.monotonic() < deadline:
            done = self._client(["squeue", "-h", "-o", "%i"])
            if done.returncode != 0 or not done.stdout.split():
                return
            time.sleep(0.5)

    def _stop_pid_file(self, pid_file: Path, programs: set[str]) -> None:
        pid = _read_pid(pid_file)
        if pid is not None:
            self._stop_pid(pid, programs)
        with contextlib.suppress(FileNotFoundError):
            pid_file.unlink()

    @staticmethod
    def _stop_pid(pid: int, programs: set[str]) -> None:
        """SIGTERM `pid` if it runs one of `programs`, wait up to 15 s, then SIGKILL it."""
        if not _alive(pid):
            return
        exe = _exe_name(pid)
        if exe not in _program_files(programs):
            print(
                f"slurm_cluster: not stopping pid {pid}: it runs {exe}, not {programs}",
                file=sys.stderr,
            )
            return
        for sig, wait_s in ((signal.SIGTERM, STOP_WAIT_S), (signal.SIGKILL, 5.0)):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, sig)
            deadline = time.monotonic() + wait_s
            while time.monotonic() < deadline:
                if not _alive(pid):
                    return
                time.sleep(0.1)

    def _read_state(self) -> dict:
        try:
            return json.loads(self.state_path.read_text())
        except (OSError, ValueError):
            return {}

    def _write_state(self, munged_started: bool) -> None:
        state = {
            "munged_started": munged_started,
            "munged_pid_file": str(MUNGE_PID_FILE),
            "slurm_conf": str(self.conf_path),
        }
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.state_path.write_text(json.dumps(state, indent=1) + "\n")


def main(argv: list[str] | None = None) -> int:
    """`start DIR` starts a cluster in DIR and leaves it running; `stop DIR` stops it."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=["start", "stop"])
    parser.add_argument("dir", help="the cluster's scratch directory")
    parser.add_argument("--timeout", type=float, default=120, help="start timeout, seconds")
    args = parser.parse_args(argv)
    cluster = SlurmCluster(args.dir)
    if args.action == "stop":
        cluster.stop()
        print(f"stopped the Slurm cluster in {cluster.base}")
        return 0
    try:
        seconds = cluster.start(timeout_s=args.timeout)
    except RuntimeError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    print(f"export SLURM_CONF={cluster.conf_path}")
    print(f"# started in {seconds:.1f} s; stop: python {sys.argv[0]} stop {cluster.base}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
