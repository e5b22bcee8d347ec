"""A `SimSwarm` in a child process of its own, for flights whose client (cflib) runs in this one.

In one process the simulation thread shares Python's lock with cflib's threads (three per link) and the OS
schedules the two as one: on a busy machine the simulation falls behind wall time. In its own process it has a
scheduling share and an interpreter of its own. `SimProcess` answers what a flight needs of the swarm afterwards
(`truth`, `lag`) through a pipe; the child ignores Ctrl-C, SIGHUP and SIGTERM, so the drones fly on while the client
lands them, and ends when told to or when this process goes away.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import signal
import threading
from multiprocessing.connection import Connection
from types import TracebackType
from typing import Any

from core.errors import MapflyError
from sim.server import Lag, SimSwarm, TruthLog

#: s to wait for the child to import the simulator and bind its ports, and for it to stop
_START_TIMEOUT, _STOP_TIMEOUT = 60.0, 10.0
#: what the forkserver imports once, before forking each simulator
_PRELOAD = ["sim.server"]


def _child(conn: Connection, kwargs: dict[str, Any]) -> None:
    """The child process: run the swarm, answer "truth", "lag", "load" and "plan_starts" until "stop" or the pipe
    closes."""
    # Ctrl-C, a closed terminal (SIGHUP to the whole job) or SIGTERM make the client land the drones: they must fly
    # on meanwhile; the child ends when told to or when the client's end of the pipe closes
    for sig in (signal.SIGINT, signal.SIGHUP, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    try:
        swarm = SimSwarm(**kwargs)
        swarm.start()
    except (OSError, MapflyError) as exc:  # a port taken, or what SimSwarm refuses
        conn.send(("error", str(exc)))
        return
    conn.send(("ready", (swarm.uris, swarm.broadcast_uri, swarm.epoch)))
    try:
        while True:
            try:
                what = conn.recv()
            except EOFError:
                break
            if what == "truth":
                conn.send(swarm.truth())
            elif what == "lag":
                conn.send(swarm.lag())
            elif what == "load":
                conn.send(swarm.load())
            elif what == "plan_starts":
                conn.send(swarm.plan_starts())
            else:
                break
    finally:
        swarm.stop()
        conn.close()


class SimProcess:
    """`SimSwarm(**kwargs)` run in a child process; a context manager like SimSwarm, with its `uris`,
    `broadcast_uri`, `truth()` and `lag()`. `start()` raises OSError as SimSwarm's does (a port taken)."""

    def __init__(self, **kwargs: Any) -> None:
        self._kwargs = kwargs
        self.uris: list[str] = []
        self.broadcast_uri: str | None = None
        self.epoch = 0.0  # SimSwarm.epoch (the monotonic clock is this machine's, the same in both processes)
        self._lock = threading.Lock()
        self._conn: Connection | None = None
        self._process: multiprocessing.process.BaseProcess | None = None

    def __enter__(self) -> SimProcess:
        self.start()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()

    def start(self) -> None:
        """Start the child and wait until it serves. It is forked from a server process (multiprocessing's
        forkserver, started by the first flight and kept for the next): a fresh interpreter that has imported
        the simulator and runs no thread, so none of this one's is copied, and a flight after the first starts
        its simulator in a fraction of a second instead of an interpreter's start and imports (~1 s, or many
        more where this process's main script is heavy: spawn runs it again)."""
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(_PRELOAD)
        mine, theirs = context.Pipe()
        self._process = context.Process(target=_child, args=(theirs, self._kwargs), name="mapfly-sim", daemon=True)
        self._process.start()
        theirs.close()
        self._conn = mine
        if not mine.poll(_START_TIMEOUT):
            self.stop()
            raise OSError(f"the simulator process did not start within {_START_TIMEOUT:g} s")
        try:
            kind, value = mine.recv()
        except EOFError:
            kind, value = "error", "the simulator process ended at start"
        if kind != "ready":
            self.stop()
            raise OSError(value)
        uris, self.broadcast_uri, self.epoch = value
        self.uris = list(uris)

    def truth(self) -> TruthLog:
        """The true states recorded so far (SimSwarm.truth)."""
        result: TruthLog = self._ask("truth")
        return result

    def lag(self) -> Lag:
        """How far the simulation has run behind wall time (SimSwarm.lag)."""
        result: Lag = self._ask("lag")
        return result

    def load(self) -> tuple[float, float, float]:
        """(simulated s, wall s, CPU s of the simulation thread) since start (SimSwarm.load)."""
        result: tuple[float, float, float] = self._ask("load")
        return result

    def plan_starts(self) -> list[float | None]:
        """Per drone, the simulation time its current plan began (SimSwarm.plan_starts)."""
        result: list[float | None] = self._ask("plan_starts")
        return result

    def stop(self) -> None:
        """Stop the child and wait for it (idempotent); one that does not stop in time is terminated."""
        conn, process, self._conn, self._process = self._conn, self._process, None, None
        if conn is not None:
            with contextlib.suppress(OSError):
                conn.send("stop")
            conn.close()
        if process is not None:
            process.join(_STOP_TIMEOUT)
            if process.is_alive():
                process.terminate()
                process.join(_STOP_TIMEOUT)

    def _ask(self, what: str) -> Any:
        with self._lock:
            if self._conn is None:
                raise OSError("the simulator process is not running")
            self._conn.send(what)
            return self._conn.recv()
