"""One verdict: a flight `mapfly eval` calls UNSAFE is not ok for `simulate` (and `fly`, `go`: the same
`mapfly.judged`), with the same verdict in the RunResult's reason, run.json and eval's output."""

from __future__ import annotations

import json
from pathlib import Path

import mapfly
from mapfly import exitcodes
from mapfly.cli import main

MAPS = Path(__file__).resolve().parents[2] / "maps"


def test_a_flight_eval_calls_unsafe_is_not_ok_and_says_why(tmp_path: Path, capsys) -> None:
    """The thesis' two drones compiled with no margin, flown on Loco TDoA (20 cm errors, fast-forward, seed 0):
    drone 1's obstacle sphere goes 7 cm into the wall in truth; every drone landed, yet the run is not ok."""
    planned = mapfly.plan(mapfly.load(scene=MAPS / "aviary_4_1a.yaml"))
    bundle = mapfly.compile(planned.schedule, mapfly.CompileOptions(mode="linear", margin=0.0)).write(tmp_path / "b")
    run = mapfly.simulate(bundle, localisation="lps-tdoa", run_dir=tmp_path / "run")
    assert all(d.outcome == "ok" for d in run.drones)  # the uploader's part went well
    assert not run.ok and run.reason is not None and run.reason.startswith("UNSAFE: truth: 1 and the arena's")
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["outcome"] == "failed" and meta["reason"] == run.reason and not meta["verdict"]["safe"]
    assert main(["eval", str(tmp_path / "run"), "--json"]) == exitcodes.INVALID
    assert json.loads(capsys.readouterr().out)["runs"][0]["verdict"] == meta["verdict"]
