"""How fast the simulator runs: sim seconds per wall second over UDP with real cflib clients, and fast-forward.

    .venv/bin/python benchmarks/sim_speed.py [--seconds 10]

Over UDP the simulation is paced to wall-clock time, so "sim s / wall s" is 1.00 while it keeps up; "busy" is
the fraction of wall time spent stepping the physics and building log packets (headroom = 1 - busy). Each
drone has a cflib client connected in this process, streaming a 100 Hz log block, as the uploader would.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import cflib.crtp
import numpy as np
from _report import Report
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig

from sim.commands import GoTo, Land, Takeoff
from sim.fastforward import fly
from sim.server import SimSwarm, find_free_base_port


def _connect(uri: str, cache: str, timeout: float = 20.0) -> Crazyflie:
    cf = Crazyflie(rw_cache=cache)
    done = []
    cf.fully_connected.add_callback(lambda _: done.append(True))
    cf.open_link(uri)
    deadline = time.monotonic() + timeout
    while not done:
        if time.monotonic() > deadline:
            raise TimeoutError(f"{uri} did not connect in {timeout} s")
        time.sleep(0.01)
    return cf


def udp(n: int, seconds: float) -> tuple[float, float, float]:
    """(sim s per wall s, busy fraction, log packets per second received) for n drones over UDP."""
    cache = tempfile.mkdtemp()
    received = [0]
    with SimSwarm(n, base_port=find_free_base_port(n)) as swarm:
        links = [_connect(uri, cache) for uri in swarm.uris]
        for cf in links:
            config = LogConfig("speed", period_in_ms=10)
            for name in ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z", "pm.vbat"):
                config.add_variable(name)
            cf.log.add_config(config)
            config.data_received_cb.add_callback(lambda *_: received.__setitem__(0, received[0] + 1))
            config.start()
            cf.high_level_commander.takeoff(1.0, 2.0)
        sim0, wall0, busy0 = swarm.load()
        count0 = received[0]
        time.sleep(seconds / 2)
        for cf in links:
            cf.high_level_commander.go_to(0.5, 0.5, 0.0, 0.0, 2.0, relative=True)
        time.sleep(seconds / 2)
        sim1, wall1, busy1 = swarm.load()
        count1 = received[0]
        for cf in links:
            cf.close_link()
    wall = wall1 - wall0
    return (sim1 - sim0) / wall, (busy1 - busy0) / wall, (count1 - count0) / wall


def fast_forward(n: int, seconds: float) -> tuple[float, float]:
    """Sim seconds per wall second and per CPU second of the fast-forward API for n drones flying `seconds`."""
    rng = np.random.default_rng(0)
    starts = np.column_stack([rng.uniform(0, 5, n), rng.uniform(0, 5, n), np.zeros(n)])
    plan = [[Takeoff(0.0, 1.0, 2.0), GoTo(3.0, 1.0, 1.0, 1.0, 0.0, 4.0, relative=True),
             Land(seconds - 3.0, 0.0, 2.0)] for _ in range(n)]
    wall, cpu = time.perf_counter(), time.process_time()
    fly(plan, starts, duration=seconds)
    return seconds / (time.perf_counter() - wall), seconds / (time.process_time() - cpu)


def main() -> None:
    report = Report("sim_speed")
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="wall seconds per UDP measurement")
    args = parser.parse_args()
    cflib.crtp.init_drivers()
    report.line("drones  UDP sim s/wall s  busy   log pkt/s   fast-forward (60 s flight): sim s/wall s  sim s/CPU s")
    for n in (1, 8, 20):
        pace, busy, packets = udp(n, args.seconds)
        per_wall, per_cpu = fast_forward(n, 60.0)
        report.line(f"{n:6d}  {pace:16.2f}  {busy:5.0%}  {packets:10.0f}   {per_wall:38.1f}  {per_cpu:11.1f}")
    report.save()


if __name__ == "__main__":
    main()
