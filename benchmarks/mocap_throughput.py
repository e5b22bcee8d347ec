"""Can the motion-capture path feed a swarm? External position for N simulated drones at the mocap rate through
the real cflib over UDP (`uploader.mocap.MocapStream` fed by `sim.mocap.SimMocap`), while the simulator keeps
real time and streams every drone's state log at 50 Hz as in a flight. Reports per drone the rate received by
the simulated drone and the largest gap between two packets it received, and whether the simulation kept up.

Run: .venv/bin/python benchmarks/mocap_throughput.py [--drones 20] [--rate 100] [--seconds 10]
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from _report import Report

from sim.mocap import SimMocap
from sim.server import SimSwarm, find_free_base_port
from uploader.link import CrazyflieLink
from uploader.mocap import MocapStream


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--drones", type=int, default=20)
    ap.add_argument("--rate", type=float, default=100.0, help="mocap frames per second")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--pose", action="store_true", help="extpose (position and orientation) instead of extpos")
    args = ap.parse_args()
    report = Report("mocap_throughput")
    n = args.drones
    positions = np.column_stack([0.5 * (np.arange(n) % 5), 0.5 * (np.arange(n) // 5), np.zeros(n)])
    cache = Path.home() / ".cache" / "mapfly" / "bench-mocap"
    with SimSwarm(positions=positions, base_port=find_free_base_port(n), localisation="external") as sim:
        names = [str(i + 1) for i in range(n)]
        stream = MocapStream(SimMocap(sim, names, rate=args.rate), pose=args.pose)
        assert not stream.match(names, positions, 0.25)
        with ThreadPoolExecutor(n) as pool:
            links = list(pool.map(lambda u: CrazyflieLink(u, 20.0, cache_dir=cache), sim.uris))
            list(pool.map(lambda link: link.connect(), links))
        for name, link in zip(names, links, strict=True):
            link.start_logging(20)
            stream.attach(name, link)
        sim_before, wall_before, _ = sim.load()
        time.sleep(args.seconds)
        sim_after, wall_after, busy = sim.load()
        received = sim.external_received()
        sent = stream.stats()
        stream.stop()
        est = sim.snapshot().est_pos
        for link in links:
            link.close()
    kind = "extpose" if args.pose else "extpos"
    report.line(f"{n} drones, {kind} at {args.rate:g} Hz for {args.seconds:g} s, state logs at 50 Hz; "
                f"simulation {sim_after - sim_before:.2f} s in {wall_after - wall_before:.2f} s wall "
                f"(stepping {busy / max(wall_after, 1e-9):.0%} of the time)")
    report.line("drone  received Hz  largest gap ms  sent Hz  estimate error mm")
    rates, gaps = [], []
    for i, name in enumerate(names):
        _, rate, gap = received.get(i, (0, 0.0, float("inf")))
        rates.append(rate)
        gaps.append(gap)
        err = 1e3 * float(np.linalg.norm(est[i] - positions[i]))
        report.line(f"{name:>5}  {rate:11.1f}  {1e3 * gap:14.1f}  {sent[name]['rate_hz']:7.1f}  {err:17.1f}")
    kept = abs((sim_after - sim_before) - (wall_after - wall_before)) < 0.1
    report.line(f"all: received {min(rates):.1f}..{max(rates):.1f} Hz (target {args.rate:g}), largest gap "
                f"{1e3 * max(gaps):.1f} ms; real time kept: {kept}")
    report.save()


if __name__ == "__main__":
    main()
