"""How fast the simulator runs, and how much room it has: over UDP with real cflib clients, and fast-forward.

    .venv/bin/python benchmarks/sim_speed.py [--seconds 10]

Over UDP the swarm runs as `mapfly go --sim` runs it, in a process of its own (sim.process.SimProcess), paced to
wall-clock time: "sim s / wall s" is 1.00 while it keeps up. Each drone has a cflib client in this process
streaming the uploader's three log blocks (state and set-point at 50 Hz, health at 10 Hz). "CPU" is the
simulation thread's CPU time per simulated second (stepping the physics and building the log packets), "per
drone-s" that over the drones; "drones on one core" extrapolates the 8- and 20-drone figures linearly to the
swarm that would use a whole core (headroom = 1 - CPU). The lag is the worst and the seconds more than 20 ms
behind (SimSwarm.lag), which a loaded machine shows.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import cflib.crtp
import numpy as np
from _report import Report
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig

from sim.commands import GoTo, Land, Takeoff
from sim.fastforward import fly
from sim.process import SimProcess
from sim.server import Lag, find_free_base_port
from uploader.link import HEALTH_VARS, SETPOINT_VARS, START_VAR, STATE_VARS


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


def udp(n: int, seconds: float) -> tuple[float, float, float, Lag]:
    """(sim s per wall s, simulation CPU s per sim s, log packets per second received, lag) for n drones."""
    cache = tempfile.mkdtemp()
    received = [0]
    with SimProcess(n=n, base_port=find_free_base_port(n), localisation="mocap") as swarm:
        links = [_connect(uri, cache) for uri in swarm.uris]
        for cf in links:
            for name, variables, period in (("state", STATE_VARS, 20), ("health", HEALTH_VARS, 100),
                                            ("setpoint", (*SETPOINT_VARS, START_VAR), 20)):
                config = LogConfig(name, period_in_ms=period)
                for var in variables:
                    config.add_variable(var, "float")
                cf.log.add_config(config)
                config.data_received_cb.add_callback(lambda *_: received.__setitem__(0, received[0] + 1))
                config.start()
            cf.high_level_commander.takeoff(1.0, 2.0)
        sim0, wall0, cpu0 = swarm.load()
        count0 = received[0]
        time.sleep(seconds / 2)
        for cf in links:
            cf.high_level_commander.go_to(0.5, 0.5, 0.0, 0.0, 2.0, relative=True)
        time.sleep(seconds / 2)
        sim1, wall1, cpu1 = swarm.load()
        count1 = received[0]
        lag = swarm.lag()
        for cf in links:
            cf.close_link()
    wall = wall1 - wall0
    return (sim1 - sim0) / wall, (cpu1 - cpu0) / (sim1 - sim0), (count1 - count0) / wall, lag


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
    report.line(f"load average at start {os.getloadavg()[0]:.1f} (2 cores shared with other work)")
    report.line("drones  UDP sim s/wall s   CPU   per drone-s  log pkt/s  worst lag  >20 ms   "
                "fast-forward (60 s flight): sim s/wall s  sim s/CPU s")
    cpu = {}
    for n in (1, 8, 20):
        pace, cpu[n], packets, lag = udp(n, args.seconds)
        per_wall, per_cpu = fast_forward(n, 60.0)
        report.line(f"{n:6d}  {pace:16.2f}  {cpu[n]:5.0%}  {1e3 * cpu[n] / n:8.1f} ms  {packets:9.0f}  "
                    f"{lag.worst:7.2f} s  {lag.behind:5.1f} s   {per_wall:38.1f}  {per_cpu:11.1f}")
    slope = (cpu[20] - cpu[8]) / 12
    on_one_core = 8 + (1 - cpu[8]) / slope
    report.line(f"drones kept in real time on one core (the 8 and 20 figures extrapolated): {on_one_core:.0f}; "
                f"20 drones leave {1 - cpu[20]:.0%} of a core")
    report.save()


if __name__ == "__main__":
    main()
