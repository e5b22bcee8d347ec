"""Benchmark (not a test): start skew measured from the drones' own start instants, for 8 and 20 drones, without
and with datagram loss (what `mapfly sim --loss P` sets).

Connects N simulated drones over cflib/UDP (retrying a connection that a lost reply hung), uploads and defines a
one-piece trajectory, then sends the synchronised start R times per mode (drones on the ground: start-trajectory
has no state check): one packet per link (`uploader.start.send_start`, "sequential" or "barrier"), or one
broadcast to the simulated channel (`uploader.start.broadcast_start` with FlightOptions' copies and spacing, as
`mapfly go` starts).
Each drone's start instant is the moment its simulator planner began the trajectory, which the drone logs
(`sim.tStart`) in its own clock; the link maps it to the PC clock. Prints the spread of those instants (the skew
as the uploader measures it, clock mapping included), the spread of the same instants on the simulation's clock
(true: `SimSwarm.plan_starts`), the spread of the PC send times, and how many starts were not reported within
0.2 s (lost, or their reports were). Usage:
    .venv/bin/python benchmarks/start_skew.py [--drones 8 20] [--loss 0 0.02] [--repeats 20]
                                              [--modes sequential barrier broadcast] [--out start_skew]
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from _report import Report

from core.trajectory import Trajectory
from sim.faults import Faults
from sim.server import SimSwarm, find_free_base_port
from uploader.errors import LinkError
from uploader.link import CrazyflieLink
from uploader.options import FlightOptions
from uploader.start import broadcast_start, send_start

OPTIONS = FlightOptions()
DEADLINE = OPTIONS.start_deadline  # s after the send within which a start must be reported


def _ready_link(uri: str, data: bytes, attempts: int = 15) -> CrazyflieLink:
    """A connected link with the trajectory uploaded and defined; lossy links are retried from scratch."""
    for _ in range(attempts):
        link = CrazyflieLink(uri, timeout=1.5)
        try:
            link.connect()
            link.start_logging(10)
            link.write_trajectory(data)
            link.set_param("hlCommander.groupmask", 1)
            link.hl.define_trajectory(1, 0, 1)
            link.hl.define_trajectory(1, 0, 1)  # fire-and-forget: twice, in case one is lost
            return link
        except LinkError:
            link.close()
    raise SystemExit(f"{uri}: could not connect in {attempts} attempts")


def _measure(n: int, loss: float, repeats: int, modes: list[str], report: Report) -> None:
    coeffs = np.zeros((1, 4, 8))
    coeffs[0, 2, 0] = 1.0  # hold (0, 0, 1) for a second
    data = Trajectory(coeffs, np.array([1.0])).poly4d_bytes()
    with SimSwarm(positions=np.column_stack([0.5 * np.arange(n), np.zeros((n, 2))]),
                  base_port=find_free_base_port(n), noise=0.0, faults=Faults(packet_loss=loss)) as swarm:
        with ThreadPoolExecutor(n) as pool:
            links = list(pool.map(lambda uri: _ready_link(uri, data), swarm.uris))
        commanders = [link.hl for link in links]
        channel = [(uri, str(swarm.broadcast_uri)) for uri in swarm.uris]
        for mode in modes:
            skew, true, sent, lost = [], [], [], 0
            for _ in range(repeats):
                before = [link.start_instant for link in links]
                began = swarm.plan_starts()
                if mode == "broadcast":
                    times = broadcast_start(swarm.uris, commanders, time.monotonic() + 0.02, 1, 1, broadcasts=channel,
                                            repeats=OPTIONS.broadcast_repeats, spacing=OPTIONS.broadcast_spacing)
                else:
                    times = send_start(commanders, time.monotonic() + 0.02, mode, 1, 1)  # type: ignore[arg-type]
                deadline = max(times) + DEADLINE
                while True:
                    now = [link.start_instant for link in links]
                    fresh = [a is not None and a != b for a, b in zip(now, before, strict=True)]
                    if all(fresh) or time.monotonic() > deadline:
                        break
                    time.sleep(0.002)
                applied = swarm.plan_starts()  # each copy of a broadcast restarts: the last one counts
                if all(a is not None and a != b for a, b in zip(applied, began, strict=True)):
                    true.append(1e3 * np.ptp([float(a) for a in applied if a is not None]))
                if all(fresh):
                    skew.append(1e3 * np.ptp([float(a) for a in now if a is not None]))
                else:
                    lost += len(fresh) - sum(fresh)
                sent.append(1e3 * np.ptp(times))
                time.sleep(0.25)  # late reports of this start arrive before the next one is sent
            report.line(f"  {n:3d} drones  loss {loss:4.2f}  {mode:10s}  skew {_spread(skew)}   true {_spread(true)}   "
                        f"send {_spread(sent)}   unconfirmed {lost}/{n * repeats}")
        for link in links:
            link.close()


def _spread(values: list[float]) -> str:
    if not values:
        return "   n/a /    n/a /    n/a"
    v = np.array(values)
    return f"{np.median(v):6.3f} / {np.percentile(v, 90):6.3f} / {v.max():6.3f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--drones", type=int, nargs="+", default=[8, 20])
    parser.add_argument("--loss", type=float, nargs="+", default=[0.0, 0.02])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--modes", nargs="+", default=["sequential", "barrier", "broadcast"],
                        choices=["sequential", "barrier", "broadcast"])
    parser.add_argument("--out", default="start_skew", help="results/<OUT>.txt")
    args = parser.parse_args()
    report = Report(args.out)
    report.line(f"{args.repeats} starts per row; skew = spread of the drones' own start instants as the uploader "
                "maps them to its clock, true = their spread on the simulation's clock, send = spread of the PC "
                "send times; ms, median / p90 / max")
    for n in args.drones:
        for loss in args.loss:
            _measure(n, loss, args.repeats, args.modes, report)
    report.save()


if __name__ == "__main__":
    main()
