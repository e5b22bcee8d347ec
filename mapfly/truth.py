"""A simulated run's ground truth: the simulator's true states written into the run folder beside the estimate.

RUN/truth/<log file> holds, for each drone that has a log, the true position and velocity at every simulator
tick in the log's own format (header t,x,y,z,vx,vy,vz, t = seconds since the synchronised start), so
`mapfly eval` can judge what the drones really did as well as what they believed. Written once, after the
flight (the simulator keeps the states in memory), each file atomically; run.json gets the simulator's lag.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from sim.process import SimProcess
from sim.server import Lag, SimSwarm, TruthLog
from uploader.runlog import TRUTH_DIR, RunFolder, write_json_atomic


def record_simulation(run_dir: str | Path, names: Sequence[str], swarm: SimSwarm | SimProcess,
                      started_at: float | None) -> Lag:
    """After a flight on `swarm`: its true states into truth/ (`write_truth`) and how far it ran behind wall time
    into run.json ("sim_lag", `sim.server.Lag.to_json`); returns that lag."""
    lag = swarm.lag()
    write_truth(run_dir, names, swarm.truth(), started_at)
    path = Path(run_dir) / "run.json"
    meta = json.loads(path.read_text())
    write_json_atomic(path, {**meta, "sim_lag": lag.to_json()})
    return lag


def write_truth(run_dir: str | Path, names: Sequence[str], truth: TruthLog, started_at: float | None) -> int:
    """Write drone i's (bundle order, `names`) true states from `truth` for each drone run.json gives a log;
    `started_at` is the run's synchronised start (unix s). Returns the number of files written (0 when the
    flight never reached its start)."""
    root = Path(run_dir)
    if started_at is None or len(truth.unix) == 0:
        return 0
    meta = json.loads((root / "run.json").read_text())
    logs = {d["name"]: d.get("log") or f"{d['name']}.csv" for d in meta.get("drones", []) if isinstance(d, dict)}
    t = truth.unix - started_at
    run = RunFolder(root)
    written = 0
    for i, name in enumerate(names):
        if name not in logs or not (root / logs[name]).exists():
            continue
        run.write_states(Path(TRUTH_DIR) / Path(logs[name]).name, t, truth.pos[i], truth.vel[i])
        written += 1
    return written
