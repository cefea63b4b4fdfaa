"""A whole ensemble on this machine: a router, the aggregator and the workers.

:class:`Deployment` starts each as its own process (see :mod:`enslsr.deploy.process`),
records them in ``STATE/deploy.json`` (so a later command acts on exactly those
processes), keeps one log file per process under ``STATE/logs/``, and waits for members
through the aggregator's own roster. The command line, the demo, the benchmarks and the
tests drive deployments through this class.

Unless ``secure``, the router admits anyone who reaches its port (loopback) to do anything
on the project's keys: serve a member, answer plan queries, publish results. With
``secure`` (``enslsr deploy up --secure``) the deployment writes fresh credentials under
``STATE/secure/`` (:func:`enslsr.deploy.roles.write_secure`) and every process logs in
with its role's: the router's access control admits each role only its part of the
protocol. Clients then use ``STATE/secure/client.json5``.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from enslsr import wire
from enslsr.defaults import DEFAULT_ENSEMBLE, DEFAULT_PORT
from enslsr.deploy.process import Process, free_port, port_open, spawn, wait_port, wait_until
from enslsr.errors import (
    ConfigError,
    EnslsrError,
    RemoteError,
    TransportError,
    WireError,
    check_int,
)
from enslsr.runtime.transport import CONNECT_TIMEOUT_MS

STATE_FILE = "deploy.json"
LOCK_FILE = "deploy.lock"
SECURE_DIR = "secure"
READY_TIMEOUT_S = 120.0
LOCK_WAIT_S = 600.0  # how long a deploy command waits for another one on the same state


_HELD = threading.local()  # the state folders whose lock this thread holds (re-entry)


def _to_stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


@contextmanager
def state_lock(
    state: str | Path, *, wait: float = LOCK_WAIT_S, say=_to_stderr, create: bool = False
) -> Iterator[None]:
    """Hold ``STATE/deploy.lock`` (an exclusive ``flock``) while a command reads, changes
    and writes the deployment record, so that two commands on one state folder (two
    ``deploy add`` at once, or a script's :meth:`Deployment.add` beside one) run one after
    the other instead of the later write dropping the earlier one's worker from the
    record. A command that finds the lock held waits (``say`` is told once, with the
    holder's PID) up to ``wait`` seconds, then fails naming the holder. The lock ends with
    its holder's process, so a killed command leaves none behind; the services it starts
    do not inherit it. Re-entrant in one thread. ``create``: make the folder (``up``);
    otherwise a folder that does not exist is refused, so a mistyped ``--state`` creates
    nothing. A lock file that cannot be opened for writing (a read-only state folder) is
    locked for reading; one that cannot be opened at all is said and gone without, so
    that ``down`` still stops the processes."""
    import fcntl

    folder = Path(state).absolute()
    held = _HELD.__dict__.setdefault("folders", set())
    if folder in held:
        yield
        return
    if create:
        folder.mkdir(parents=True, exist_ok=True)
    elif not folder.is_dir():
        raise ConfigError(f"no deployment recorded in {folder}; bring one up first", "state")
    path = folder / LOCK_FILE
    fd, writable = None, True
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as e:
        writable = False
        try:
            fd = os.open(path, os.O_RDONLY)
        except OSError:
            say(f"cannot lock {path} ({e.strerror}); going on without the lock")
    held.add(folder)
    try:
        if fd is not None:
            deadline, told = time.monotonic() + wait, False
            while True:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
                    if time.monotonic() >= deadline:
                        raise ConfigError(
                            f"another deploy command (pid {holder}) holds {path} for more "
                            f"than {wait:.0f} s; wait for it or stop it",
                            "state",
                        ) from None
                    if say is not None and not told:
                        say(f"waiting for another deploy command on {folder} (pid {holder})")
                        told = True
                    time.sleep(0.1)
            if writable:
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        held.discard(folder)
        if fd is not None:
            os.close(fd)  # releases the lock


def dataset_fingerprint(slsrs: Sequence[Path]) -> str:
    """The one dataset fingerprint the S-LSRs share (a ConfigError naming both otherwise)."""
    from enslsr.worker.slsr import read_manifest
    from enslsr.worker.workspace import one_dataset

    fp = one_dataset((Path(p), read_manifest(p)) for p in slsrs)
    if fp is None:
        raise ConfigError(f"{slsrs[0]} records no dataset fingerprint", "slsr")
    return fp


def _copy(record: dict[str, list]) -> dict[str, list]:
    """A record's member or S-LSR lists, copied (to put back after a failed change)."""
    return {k: list(v) for k, v in record.items()}


def _last_line(log: str | Path) -> str:
    """The last non-empty line of a process's log (what it said before it exited)."""
    try:
        lines = [x for x in Path(log).read_text(errors="replace").splitlines() if x.strip()]
    except OSError:
        return "no log"
    return lines[-1].strip() if lines else "nothing logged"


class Deployment:
    """Router, aggregator and workers of one ensemble, recorded under ``state``."""

    keep_state = False  # a :func:`scratch` deployment whose folder (and logs) should stay
    # processes started by this object stop when this process exits, even by SIGKILL (the
    # demo's and the benchmarks' deployments; `deploy up`'s outlive the command)
    owned = False

    def __init__(
        self,
        state: str | Path,
        *,
        ensemble: str = DEFAULT_ENSEMBLE,
        port: int = DEFAULT_PORT,
        fingerprint: str | None = None,
        secure: bool = False,
    ) -> None:
        try:
            wire.check_name(ensemble, "ensemble")
        except WireError as e:
            raise ConfigError(e.message, "ensemble") from None
        self.state = Path(state).absolute()  # the record and the processes work from any folder
        self.ensemble = ensemble
        self.port = free_port() if port == 0 else int(port)
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.fingerprint = fingerprint
        self.secure = bool(secure)
        self.router: Process | None = None
        self.aggregator: Process | None = None
        self.workers: dict[str, Process] = {}  # by worker name
        self.members: dict[str, list[str]] = {}  # worker name -> its member ids
        self.slsrs: dict[str, list[str]] = {}  # worker name -> its S-LSR files

    # -- the state file ----------------------------------------------------------------------
    @property
    def state_file(self) -> Path:
        return self.state / STATE_FILE

    @property
    def logs(self) -> Path:
        return self.state / "logs"

    @property
    def secure_dir(self) -> Path:
        return self.state / SECURE_DIR

    def config(self, role: str) -> str | None:
        """The Zenoh config file of ``role`` (router, client, worker, aggregator) in a
        secure deployment, None otherwise."""
        return str(self.secure_dir / f"{role}.json5") if self.secure else None

    def write_credentials(self) -> None:
        """Fresh credentials and role configs under ``STATE/secure/`` (secure only)."""
        from enslsr.deploy.roles import write_secure

        write_secure(self.secure_dir, self.endpoint)

    def _transport(self, role: str) -> list[str]:
        cfg = self.config(role)
        return ["--config", cfg] if cfg else []

    def save(self) -> None:
        record = {
            "ensemble": self.ensemble,
            "endpoint": self.endpoint,
            "port": self.port,
            "fingerprint": self.fingerprint,
            "secure": self.secure,
            "router": self.router.to_dict() if self.router else None,
            "aggregator": self.aggregator.to_dict() if self.aggregator else None,
            "workers": {
                n: {**p.to_dict(), "members": self.members[n], "slsr": self.slsrs[n]}
                for n, p in self.workers.items()
            },
        }
        self.state.mkdir(parents=True, exist_ok=True)
        tmp = self.state_file.with_suffix(".tmp")
        tmp.write_text(json.dumps(record, indent=2) + "\n")
        os.replace(tmp, self.state_file)

    @classmethod
    def load(cls, state: str | Path) -> Deployment:
        path = Path(state) / STATE_FILE
        if not path.is_file():
            raise ConfigError(f"no deployment recorded in {path}; bring one up first", "state")
        try:
            rec = json.loads(path.read_text())
            dep = cls(state, ensemble=rec["ensemble"], port=rec["port"])
            dep.fingerprint = rec.get("fingerprint")
            dep.secure = bool(rec.get("secure", False))
            dep.router = Process.from_dict(rec["router"]) if rec.get("router") else None
            agg = rec.get("aggregator")
            dep.aggregator = Process.from_dict(agg) if agg else None
            for name, w in rec["workers"].items():
                dep.workers[name] = Process.from_dict(w)
                dep.members[name] = list(w["members"])
                dep.slsrs[name] = list(w["slsr"])
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise ConfigError(f"{path} is not a deployment record ({e})", "state") from e
        return dep

    # -- bringing it up ----------------------------------------------------------------------
    @classmethod
    def up(
        cls,
        slsrs: Sequence[str | Path],
        state: str | Path,
        *,
        ensemble: str = DEFAULT_ENSEMBLE,
        port: int = DEFAULT_PORT,
        members_per_worker: int = 1,
        timeout: float = READY_TIMEOUT_S,
        secure: bool = False,
        owned: bool = False,
    ) -> Deployment:
        """Start a router on 127.0.0.1:``port`` (0: a free port), the aggregator pinned to
        the S-LSRs' dataset fingerprint, and workers hosting ``members_per_worker`` S-LSRs
        each; return once every member is live, else stop everything and raise.
        ``secure``: every process logs in with its role's fresh credentials (see the
        module's docstring). ``owned``: the processes this object starts stop (SIGTERM)
        when the calling process exits, however it exits (Linux; the kernel ties them to
        the thread that starts them, so start and add them from one that lives as long)."""
        paths = [Path(p).resolve() for p in slsrs]
        if not paths:
            raise ConfigError("no S-LSR files to deploy", "slsr")
        check_int("members_per_worker", members_per_worker, 1)
        if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not timeout > 0:
            raise ConfigError(
                f"timeout must be a number of seconds > 0, got {timeout!r}", "timeout"
            )
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise ConfigError(f"port must be in [0, 65535] (0: a free one), got {port!r}", "port")
        fp = dataset_fingerprint(paths)
        with state_lock(state, create=True):
            return cls._up(
                paths, state, fp, ensemble, port, members_per_worker, timeout, secure, owned
            )

    @classmethod
    def _up(cls, paths, state, fp, ensemble, port, members_per_worker, timeout, secure, owned):
        state_file = Path(state) / STATE_FILE
        if state_file.is_file():
            old = cls.load(state)
            if any(p.alive() for p in old.processes().values()):
                raise ConfigError(
                    f"a deployment is running ({state_file}); bring it down first "
                    f"(enslsr deploy down --state {Path(state)})",
                    "state",
                )
        dep = cls(state, ensemble=ensemble, port=port, fingerprint=fp, secure=secure)
        dep.owned = bool(owned)
        if port_open(dep.port):
            raise ConfigError(f"port {dep.port} is taken; choose another (0: any free one)", "port")
        try:
            if dep.secure:
                dep.write_credentials()
            dep.start_router()
            dep.start_aggregator()
            for k in range(0, len(paths), members_per_worker):
                dep.start_worker(paths[k : k + members_per_worker])
            dep.wait_members(
                dep.member_ids(), timeout=timeout, processes=list(dep.processes().values())
            )
        except BaseException:
            dep.down()
            raise
        return dep

    def start_router(self, *extra: str) -> Process:
        """Start the router and wait until it listens."""
        argv = ["router", "--listen", self.endpoint, *self._transport("router"), *extra]
        self.router = spawn("router", argv, self.logs / "router.log", owned=self.owned)
        self.save()
        if not wait_port(self.port, 20) or not self.router.alive():
            raise EnslsrError(
                f"the router did not listen on {self.endpoint}; see {self.logs / 'router.log'}"
            )
        return self.router

    def start_aggregator(self, *extra: str) -> Process:
        argv = ["aggregator", "--ensemble", self.ensemble, "--connect", self.endpoint]
        argv += self._transport("aggregator")
        if self.fingerprint:
            argv += ["--fingerprint", self.fingerprint]
        self.aggregator = spawn(
            "aggregator", [*argv, *extra], self.logs / "aggregator.log", owned=self.owned
        )
        self.save()
        return self.aggregator

    def start_worker(
        self, slsrs: Sequence[str | Path], member: str | None = None, *extra: str
    ) -> Process:
        """Start one worker process serving ``slsrs`` (each its own member; ``member``
        renames a single one) without waiting for it to join."""
        paths = [str(Path(p).resolve()) for p in slsrs]
        ids = [member] if member else [Path(p).stem for p in paths]
        field = "member" if member else "slsr"
        if member and len(paths) != 1:
            raise ConfigError("a member id names one member; give one S-LSR with it", "member")
        for m in ids:
            try:
                wire.check_name(m, "member")
            except WireError as e:
                raise ConfigError(e.message, "member") from None
            running = self.worker_of(m)
            if running is not None and self.workers[running].alive():
                pid = self.workers[running].pid
                raise ConfigError(f"member {m} already runs (pid {pid})", field)
        name = ids[0] if len(ids) == 1 else self._free_worker_name()
        if name in self.workers and name not in self.members[name]:
            raise ConfigError(
                f"{name} names a worker of this deployment (hosting "
                f"{', '.join(self.members[name])}); choose another member id",
                field,
            )
        for m in ids:  # recorded under a worker that died: the new worker takes it over
            self._forget_member(m)
        self.members[name], self.slsrs[name] = ids, paths
        return self._spawn_worker(name, member, *extra)

    def _forget_member(self, member: str) -> None:
        """Take ``member`` out of the record of the (dead) worker that hosted it; a worker
        left with no member is forgotten."""
        name = self.worker_of(member)
        if name is None:
            return
        k = self.members[name].index(member)
        self.members[name].pop(k), self.slsrs[name].pop(k)
        if not self.members[name]:
            self.workers.pop(name), self.members.pop(name), self.slsrs.pop(name)

    @contextmanager
    def _changing(self, *, must_exist: bool = True) -> Iterator[None]:
        """Hold the state lock (:func:`state_lock`) and take up first what other commands
        recorded meanwhile (``must_exist``: refuse its absence, a deployment brought down
        meanwhile; without it, as for ``down``, a missing folder or an unreadable record
        leaves this object's own processes to act on)."""
        if not must_exist and not self.state.is_dir():  # the folder is gone: memory only
            yield
            return
        with state_lock(self.state):
            if self.state_file.is_file():
                try:
                    self._take_up(Deployment.load(self.state))
                except ConfigError:
                    if must_exist:
                        raise  # else a record that cannot be read: this object's own
            elif must_exist:
                raise ConfigError(
                    f"no deployment recorded in {self.state_file} (brought down meanwhile?)",
                    "state",
                )
            yield

    def _take_up(self, other: Deployment) -> None:
        """The record ``other`` (loaded now) in place of this one's; a process this object
        started keeps its handle (its exit status, its reaping)."""
        mine = {(p.pid, p.start): p for p in self.processes().values()}

        def kept(p: Process | None) -> Process | None:
            return None if p is None else mine.get((p.pid, p.start), p)

        self.fingerprint, self.secure = other.fingerprint, other.secure
        self.router, self.aggregator = kept(other.router), kept(other.aggregator)
        self.workers = {n: kept(p) for n, p in other.workers.items()}
        self.members, self.slsrs = other.members, other.slsrs

    def restart(self, names: Sequence[str] = (), *, timeout: float = READY_TIMEOUT_S) -> list:
        """Start again the recorded processes that are not running: ``names`` (router,
        aggregator, a worker's name or a member id), or every one that is down; the router
        first, then the aggregator, then the workers, each with its recorded settings. Wait
        until every recorded member is live; the names started."""
        with self._changing():
            return self._restart(names, timeout)

    def _restart(self, names: Sequence[str], timeout: float) -> list:
        procs = self.processes()
        wanted = []
        for n in names:
            w = n if n in procs else self.worker_of(n)
            if w is None:
                known = sorted(set(procs) | set(self.member_ids()))
                raise ConfigError(f"no process or member {n}; recorded: {known}", "name")
            if procs[w].alive():
                raise ConfigError(f"{w} runs (pid {procs[w].pid}); nothing to restart", "name")
            wanted.append(w)
        todo = wanted or [n for n, p in procs.items() if not p.alive()]
        order = sorted(set(todo), key=lambda n: (n != "router", n != "aggregator", n))
        if "aggregator" in order and "router" not in order and self.roster() is not None:
            raise ConfigError(  # it would refuse to start beside that one, and exit
                "an aggregator this deployment did not start serves the ensemble; stop it "
                "first (the recorded one would refuse to start beside it)",
                "name",
            )
        dead_members = [m for n in order if n in self.members for m in self.members[n]]
        if "router" not in order:
            self._await_free(dead_members, "name")
        for n in order:
            if n == "router":
                if port_open(self.port):
                    raise ConfigError(
                        f"port {self.port} is taken by a process this deployment did not "
                        "start (a router started by hand?); stop it first",
                        "name",
                    )
                self.start_router()
            elif n == "aggregator":
                self.start_aggregator()
            else:
                paths, ids = self.slsrs[n], self.members[n]
                renamed = len(ids) == 1 and Path(paths[0]).stem != ids[0]
                self._spawn_worker(n, ids[0] if renamed else None)
        if order:  # fails at once, naming it, when a process started here exits
            started = [self.processes()[n] for n in order]
            whole = {"router", "aggregator"} & set(order)
            want = self.member_ids() if whole else [m for n in order for m in self.members[n]]
            try:
                self.wait_members(want, timeout=timeout, processes=started)
            except EnslsrError as e:
                raise EnslsrError(f"started {', '.join(order)}, but {e}") from e
        return order

    def _await_free(self, members: Sequence[str], field: str, hint: str = "") -> None:
        """Before ``members`` are started (again), from one look at the aggregator's roster:
        wait (up to 15 s) until it no longer lists those a dead worker of this deployment
        hosted, so that seeing them listed afterwards means the new worker joined, not that
        the dead one's liveliness lease has not ended yet; then refuse any still listed
        while no live worker of this deployment hosts it: a process it did not start (one
        started by hand) serves it, and the new worker would exit on start while the old
        listing passed for it joining."""
        st = self.roster()
        if st is None:
            return
        listed = {i.member for i in st.members}
        stale = [m for m in members if (w := self.worker_of(m)) and not self.workers[w].alive()]
        if listed & set(stale):
            try:
                listed = {i.member for i in self.wait_members((), gone=stale, timeout=15.0).members}
            except EnslsrError:
                pass  # still listed after a lease's time: served by another process
        for m in members:
            w = self.worker_of(m)
            if m in listed and not (w and self.workers[w].alive()):
                raise ConfigError(
                    f"member {m} already serves ensemble {self.ensemble} from a process this "
                    f"deployment did not start; stop that one first{hint}",
                    field,
                )

    def _spawn_worker(self, name: str, member: str | None, *extra: str) -> Process:
        """Start the worker ``name`` with the S-LSRs its record holds; ``member``: the id
        given for a single one (``--member``)."""
        argv = ["worker", "--slsr", *self.slsrs[name], "--ensemble", self.ensemble]
        argv += ["--connect", self.endpoint, *self._transport("worker")]
        argv += [*(["--member", member] if member else []), *extra]
        # worker-NAME.log: NAME is the member of a single worker, worker-NN for a packed one;
        # the names are the record's keys, so no two workers share a log (a packed worker's
        # own worker-NN.log would be a member "NN"'s)
        self.workers[name] = spawn(name, argv, self.logs / f"worker-{name}.log", owned=self.owned)
        self.save()
        return self.workers[name]

    def _free_worker_name(self) -> str:
        k = 0
        while f"worker-{k:02d}" in self.workers:
            k += 1
        return f"worker-{k:02d}"

    # -- changing it while it runs -----------------------------------------------------------
    def add(self, slsr: str | Path, member: str | None = None, *, timeout=READY_TIMEOUT_S):
        """Start one more member and wait until the aggregator lists it. The S-LSR file is
        checked first (a readable artifact of this deployment's dataset); a worker that
        exits or does not join in time is stopped and forgotten, so the record keeps only
        the members that run."""
        with self._changing():
            return self._add(slsr, member, timeout)

    def _add(self, slsr: str | Path, member: str | None, timeout: float) -> Process:
        paths = [Path(slsr).resolve()]
        fp = dataset_fingerprint(paths)
        if self.fingerprint and fp != self.fingerprint:
            raise ConfigError(
                f"{paths[0]} was built on dataset {fp}; this deployment serves {self.fingerprint}",
                "slsr",
            )
        before = (dict(self.workers), _copy(self.members), _copy(self.slsrs))
        ids = [member] if member else [p.stem for p in paths]
        if member:
            self._await_free(ids, "member", ", or give another --member")
        else:
            self._await_free(ids, "slsr", ", or give this one another id (--member)")
        proc = self.start_worker(paths, member)
        name = next(n for n, p in self.workers.items() if p is proc)
        try:
            self.wait_members(self.members[name], timeout=timeout, processes=[proc])
        except BaseException:
            proc.stop()  # the record as it was: a member taken over from a dead worker too
            self.workers, self.members, self.slsrs = before
            self.save()
            raise
        return proc

    def remove(self, member: str, *, timeout: float = READY_TIMEOUT_S) -> list[str]:
        """Stop the worker of ``member`` (with every member it hosts: a worker started with
        several S-LSRs is one process) and wait until the aggregator no longer lists them;
        the members removed."""
        with self._changing():
            return self._remove(member, timeout)

    def _remove(self, member: str, timeout: float) -> list[str]:
        name = self.worker_of(member)
        if name is None:
            raise ConfigError(f"no member {member}; running: {self.member_ids()}", "member")
        gone = set(self.members[name])
        self.workers.pop(name).stop()
        self.members.pop(name), self.slsrs.pop(name)
        self.save()
        self.wait_members((), gone=gone, timeout=timeout)
        return sorted(gone)

    def down(self) -> dict[str, list[str]]:
        """Stop the workers, then the aggregator, then the router; forget the record. The
        names stopped, and those that had already ended (``gone``)."""
        with self._changing(must_exist=False):
            return self._down()

    def _down(self) -> dict[str, list[str]]:
        done: dict[str, list[str]] = {"stopped": [], "gone": []}
        procs = [*self.workers.items(), ("aggregator", self.aggregator), ("router", self.router)]
        for name, proc in procs:
            if proc is not None:
                done["stopped" if proc.alive() else "gone"].append(name)
                proc.stop()
        self.state_file.unlink(missing_ok=True)
        if self.secure:  # the credentials were made for this deployment only
            shutil.rmtree(self.secure_dir, ignore_errors=True)
        return {k: sorted(v) for k, v in done.items()}

    def __enter__(self) -> Deployment:
        """``with Deployment.up(...) as dep:`` brings it down on the way out."""
        return self

    def __exit__(self, *exc: object) -> None:
        self.down()

    # -- looking at it -----------------------------------------------------------------------
    def processes(self) -> dict[str, Process]:
        procs = {"router": self.router, "aggregator": self.aggregator, **self.workers}
        return {k: v for k, v in procs.items() if v is not None}

    def member_ids(self) -> list[str]:
        return sorted(m for ids in self.members.values() for m in ids)

    def worker_of(self, member: str) -> str | None:
        return next((n for n, ids in self.members.items() if member in ids), None)

    def client(self, connect_timeout: float = 30.0):
        """A client of this deployment. Its router was started here and listens, so the
        client may wait longer for it than the fail-fast default (on a loaded machine a
        3 s connect has timed out)."""
        from enslsr.client.api import Client

        return Client(
            self.endpoint,
            ensemble=self.ensemble,
            config_file=self.config("client"),
            connect_timeout=connect_timeout,
        )

    def roster(self, timeout: float = 2.0) -> wire.Status | None:
        """The aggregator's status reply, None when it cannot be reached (within the
        client's fail-fast connect timeout: a deployment that is down answers at once)."""
        try:
            with self.client(connect_timeout=CONNECT_TIMEOUT_MS / 1000) as c:
                return c.status(timeout=timeout)
        except (RemoteError, TransportError):
            return None

    def wait_members(
        self,
        want: Sequence[str],
        gone: Sequence[str] = (),
        *,
        timeout: float = READY_TIMEOUT_S,
        processes: Sequence[Process] = (),
    ) -> wire.Status:
        """Wait until the aggregator lists every member of ``want`` and none of ``gone``;
        fail at once when one of ``processes`` (those just started) exits."""
        want_s, gone_s = set(want), set(gone)
        last: list[wire.Status | None] = [None]
        try:
            with self.client(connect_timeout=min(30.0, max(timeout, 1.0))) as c:

                def ready():
                    for process in processes:
                        if process.alive():
                            continue
                        kind = "" if process.name in ("aggregator", "router") else "worker "
                        raise EnslsrError(
                            f"{kind}{process.name} exited before its members joined: "
                            f"{_last_line(process.log)}; log {process.log}"
                        )
                    try:
                        last[0] = c.status(timeout=1.0)
                    except (RemoteError, TransportError):
                        return None
                    have = {i.member for i in last[0].members}
                    return last[0] if want_s <= have and not (gone_s & have) else None

                st = wait_until(ready, timeout, interval=0.1)
        except TransportError as e:
            raise EnslsrError(f"members not ready: {e}; see logs under {self.logs}") from e
        if st is None:
            have = sorted(i.member for i in last[0].members) if last[0] else "no aggregator"
            raise EnslsrError(
                f"members not ready after {timeout:.0f} s: want {sorted(want_s)}, have "
                f"{have}; see logs under {self.logs}"
            )
        return st

    def status(self) -> dict:
        """Which processes run and which members the aggregator lists (JSON-ready)."""
        st = self.roster()
        live = {i.member for i in st.members} if st else set()
        return {
            "endpoint": self.endpoint,
            "ensemble": self.ensemble,
            "fingerprint": self.fingerprint,
            "secure": self.secure,
            **({"client_config": self.config("client")} if self.secure else {}),
            "router": bool(self.router and self.router.alive()),
            "aggregator": bool(self.aggregator and self.aggregator.alive()),
            "workers": {n: p.alive() for n, p in self.workers.items()},
            "live_members": sorted(live),
            "not_live": sorted(set(self.member_ids()) - live),
            "aggregator_answers": st is not None,
            "excluded": st.excluded if st else [],
            "counters": st.counters if st else {},
            **({} if st else {"error": "the aggregator does not answer"}),
        }

    def healthy(self, status: dict | None = None) -> bool:
        s = status or self.status()
        procs = s["router"] and s["aggregator"] and all(s["workers"].values())
        # every recorded member live; members started by hand beside them are welcome
        return bool(procs and set(self.member_ids()) <= set(s["live_members"]))

    def signal(self, name: str, sig: int = signal.SIGTERM) -> bool:
        """Send ``sig`` to one recorded process (router, aggregator or a worker)."""
        proc = self.processes().get(name)
        if proc is None:
            raise ConfigError(f"no process {name}; recorded: {sorted(self.processes())}", "name")
        return proc.send(sig)


@contextmanager
def scratch(slsrs: Sequence[str | Path], prefix: str, **kw) -> Iterator[Deployment]:
    """A throwaway deployment (the benchmarks'): its state folder is a fresh temporary one,
    brought down and removed on the way out; kept (its path printed on stderr, for the
    logs) when the body raised or set ``dep.keep_state``. ``kw``: as :meth:`Deployment.up`."""
    state = Path(tempfile.mkdtemp(prefix=prefix))
    dep, failed = None, True
    try:
        dep = Deployment.up(slsrs, state, **{"owned": True, **kw})
        yield dep
        failed = False
    finally:
        if dep is not None:
            dep.down()
        if failed or dep.keep_state:
            print(f"deployment logs kept in {state / 'logs'}", file=sys.stderr, flush=True)
        else:
            shutil.rmtree(state, ignore_errors=True)
