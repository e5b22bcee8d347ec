"""Fixtures for the simulator's tests: cflib's drivers, an in-process swarm on free ports, bounded waits."""

from __future__ import annotations

import itertools
import threading
from collections.abc import Callable, Iterator

import cflib.crtp
import pytest
from _sim_helpers import WAIT, within
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

from sim.server import SimSwarm, find_free_base_port


@pytest.fixture(scope="session", autouse=True)
def cflib_drivers() -> None:
    """cflib's link drivers, initialised once (init_drivers appends to a global list)."""
    cflib.crtp.init_drivers()


@pytest.fixture
def make_swarm() -> Iterator[Callable[..., SimSwarm]]:
    """Start SimSwarms on free random ports; all are stopped at the end of the test."""
    started: list[SimSwarm] = []

    def make(n: int, **kwargs: object) -> SimSwarm:
        for attempt in itertools.count():  # another run may take the ports between the check and the bind
            swarm = SimSwarm(n, base_port=find_free_base_port(n), **kwargs)  # type: ignore[arg-type]
            try:
                swarm.start()
                break
            except OSError:
                if attempt >= 4:
                    raise
        started.append(swarm)
        return swarm

    yield make
    for swarm in started:
        swarm.stop()


@pytest.fixture
def connect(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Callable[[str], SyncCrazyflie]]:
    """Open a SyncCrazyflie to a URI and wait until it is fully connected (every parameter read)."""
    opened: list[SyncCrazyflie] = []
    cache = str(tmp_path_factory.mktemp("toc-cache"))

    def open_one(uri: str) -> SyncCrazyflie:
        scf = SyncCrazyflie(uri, cf=Crazyflie(rw_cache=cache))
        within(WAIT, scf.open_link)
        opened.append(scf)
        within(WAIT, scf.wait_for_params)
        return scf

    yield open_one
    closers = [threading.Thread(target=scf.close_link, daemon=True) for scf in opened]
    for thread in closers:
        thread.start()
    for thread in closers:
        thread.join(WAIT)
