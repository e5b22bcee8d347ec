"""Benchmark (not a test): start skew of `uploader.flight.send_start`, sequential vs one thread per link.

Connects N simulated drones over cflib/UDP, uploads and defines a one-piece trajectory, then sends the
synchronised start R times per mode (drones on the ground: start-trajectory has no state check) and prints
the spread of the simulator's receipt times and of the send times. Usage:
    .venv/bin/python benchmarks/start_skew.py [--drones 8] [--repeats 30]
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from _report import Report

from compiler.trajectory import Trajectory
from sim.server import SimSwarm, find_free_base_port
from uploader.flight import Flight, send_start
from uploader.link import CrazyflieLink
from uploader.simlink import SimDrones


def main() -> None:
    report = Report("start_skew")
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--drones", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    n = args.drones
    coeffs = np.zeros((1, 4, 8))
    coeffs[0, 2, 0] = 1.0  # hold (0, 0, 1) for a second
    data = Trajectory(coeffs, np.array([1.0])).poly4d_bytes()
    with SimSwarm(positions=np.column_stack([0.5 * np.arange(n), np.zeros((n, 2))]),
                  base_port=find_free_base_port(n), noise=0.0) as swarm:
        sim = SimDrones(tuple(swarm.uris), swarm)
        links = [CrazyflieLink(uri) for uri in sim.uris]
        with ThreadPoolExecutor(n) as pool:
            list(pool.map(lambda link: link.connect(), links))
        for link in links:
            link.write_trajectory(data)
            link.hl.define_trajectory(1, 0, 1)
            link.set_param("hlCommander.groupmask", 1)
        commanders = [link.hl for link in links]
        report.line(f"{n} drones, {args.repeats} starts per mode; spread in ms (median / p90 / max)")
        for mode in ("sequential", "barrier"):
            receipt, sent = [], []
            for _ in range(args.repeats):
                before = sim.start_receipts()
                times = send_start(commanders, time.monotonic() + 0.02, mode, 1, 1)
                got = Flight._await_receipts(sim.start_receipts, before, patience=0.2)
                if got is None:
                    raise SystemExit("a start was not received")
                receipt.append(1e3 * np.ptp(got))
                sent.append(1e3 * np.ptp(times))
                time.sleep(0.05)
            for what, values in (("receipt", receipt), ("send", sent)):
                v = np.array(values)
                spread = f"{np.median(v):7.3f} / {np.percentile(v, 90):7.3f} / {v.max():7.3f}"
                report.line(f"  {mode:10s} {what:7s} {spread}")
        for link in links:
            link.close()
    report.save()


if __name__ == "__main__":
    main()
