"""The abort contingency: planned and verified at compile time, stored in the bundle, re-verified before a flight."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from compiler import InfeasibleError, compile_schedule, phases
from compiler import contingency as planner
from compiler.pipeline import CompileResult
from core.errors import InputError
from core.model import Schedule
from formats.bundle import MANIFEST, read_bundle, seal
from formats.contingency import FILE
from formats.scene import load_scene
from mapf.planning import plan
from mapfly.cli import main
from uploader.run import recheck_for_flight

#: Two drones stacked 0.9 m apart fly side by side to (1.2, 1.2): landing straight down, the upper one lands on the
#: lower one.
TWO_LAYERS = """name: two_layers
arena: {lo: [0, 0, 0], hi: [1.8, 1.8, 2.0]}
roadmap:
  lattice: {spacing: 0.3, connectivity: 26}
limits: {vmax: 1.0, amax: 2.0}
defaults: {speed: 0.4, body: crazyflie, obstacle_radius: 0.15, margin: 0.05}
agents:
  - {name: "1", start: [0.6, 0.6, 0.55], goal: [1.2, 1.2, 0.55]}
  - {name: "2", start: [0.6, 0.6, 1.45], goal: [1.2, 1.2, 1.45]}
"""


@pytest.fixture(scope="module")
def schedule(tmp_path_factory: pytest.TempPathFactory) -> Schedule:
    path = tmp_path_factory.mktemp("two_layers") / "two_layers.yaml"
    path.write_text(TWO_LAYERS)
    result = plan(load_scene(path))
    assert result.schedule is not None
    return result.schedule


@pytest.fixture(scope="module")
def stacked(schedule: Schedule) -> CompileResult:
    return compile_schedule(schedule)


def _fleet(r: CompileResult) -> planner.Fleet:
    return planner.for_bundle(r.drones, r.limits, r.scene, r.verification.margin)


def test_every_instant_is_verified_and_the_upper_drone_moves_aside(stacked) -> None:
    c, check = stacked.contingency, stacked.contingency_check
    assert c is not None and check is not None and check.ok
    assert c.times[0] == 0.0 and c.times[-1] >= stacked.duration and np.diff(c.times).max() <= planner.GRID_DT + 1e-9
    assert check.min_separation >= 1.0 and check.lost_separation >= 1.0
    apart = np.linalg.norm(c.spot[:, 0, :2] - c.spot[:, 1, :2], axis=1)
    assert np.all(apart >= 0.29 - 1e-6)  # the envelope's 0.24 m plus the margin on the floor
    assert np.all(c.move > 0)
    again = planner.check(_fleet(stacked), c)  # the check is deterministic: what compile said
    assert again.ok and again.min_separation == check.min_separation


def test_landing_straight_down_is_refused_naming_the_instant_and_the_pair(stacked) -> None:
    c = stacked.contingency
    down = dataclasses.replace(c, spot=np.concatenate([c.hold[..., :2], np.zeros((*c.hold.shape[:2], 1))], axis=2),
                               move=np.zeros_like(c.move))
    check = planner.check(_fleet(stacked), down)
    assert not check.ok
    pairs = [u for u in check.unsafe if u.b is not None and "lost" not in u.what]  # with every drone obeying
    assert pairs and {pairs[0].a, pairs[0].b} == {0, 1} and "separation" in pairs[0].what
    assert "abort contingency not safe at t = " in check.describe(["1", "2"])


def test_a_brake_beyond_the_limits_is_refused(stacked) -> None:
    c = stacked.contingency
    check = planner.check(_fleet(stacked), dataclasses.replace(c, brake=np.full_like(c.brake, 0.2)))
    assert any("exceeds the limit" in u.what for u in check.unsafe)


def test_a_landing_through_a_lost_drones_hover_is_refused(stacked) -> None:
    """At the end the lower drone moves aside and the upper one descends through the lower one's goal: safe when
    both obey, not when the lower one is lost and hovers there."""
    c = stacked.contingency
    k = c.n_instants - 1
    spot = np.array(c.spot)
    hold = c.hold[k]
    spot[k, 0] = [hold[0, 0] - 0.6, hold[0, 1], 0.0]
    spot[k, 1] = [hold[1, 0], hold[1, 1], 0.0]
    move = np.array(c.move)
    move[k] = 2.0  # 0.6 m within the limits
    check = planner.check(_fleet(stacked), dataclasses.replace(c, spot=spot, move=move))
    assert [(u.a, u.b) for u in check.unsafe] == [(1, 0)] and "goal" in check.unsafe[0].what
    assert check.min_separation >= 1.0  # with every drone obeying it is safe


def test_compile_refuses_a_plan_with_no_safe_abort_unless_told(schedule, monkeypatch) -> None:
    monkeypatch.setattr(planner, "BRAKES", (0.2,))  # too hard for the limits while moving
    monkeypatch.setattr(planner, "MAX_WAIT", 0.5)  # and this flight lasts 2.1 s
    with pytest.raises(InfeasibleError, match=r"abort contingency not safe at t = .*drone"):
        compile_schedule(schedule)
    r = compile_schedule(schedule, unsafe_aborts=True)
    assert r.contingency_check is not None and not r.contingency_check.ok


def test_the_bundle_carries_it_and_a_flight_refuses_a_bundle_without_one(stacked, tmp_path, capsys) -> None:
    bundle = stacked.write(tmp_path / "b")
    c = bundle.manifest.contingency
    assert c is not None and (bundle.path / FILE).exists()
    assert np.array_equal(c.hold, stacked.contingency.hold) and np.array_equal(c.times, stacked.contingency.times)
    recheck_for_flight(bundle)
    assert main(["verify", str(bundle.path)]) == 0
    out = capsys.readouterr().out
    assert "abort contingency verified at" in out and "take-off and move-to-start abort contingency verified" in out
    assert "landing after the trajectories verified" in out
    assert [c.label for c in stacked.phase_checks] == [phases.ASCENT, phases.LANDING]
    assert all(c.ok for c in stacked.phase_checks)
    # changed after compiling: refused when read
    data = json.loads((bundle.path / FILE).read_text())
    data["spot"][3][1] = [*data["hold"][3][1][:2], 0.0]
    (bundle.path / FILE).write_text(json.dumps(data))
    with pytest.raises(InputError, match="changed since it was compiled"):
        read_bundle(bundle.path)
    # an older bundle, without one: read, and refused by a flight unless told
    manifest = json.loads((bundle.path / MANIFEST).read_text())
    del manifest["contingency"], manifest["content_sha256"]
    (bundle.path / MANIFEST).write_text(json.dumps(seal(manifest)))
    (bundle.path / FILE).unlink()
    old = read_bundle(bundle.path)
    assert old.manifest.contingency is None
    with pytest.raises(InputError, match="no abort contingency"):
        recheck_for_flight(old)
    recheck_for_flight(old, unsafe_aborts=True)
    assert main(["verify", str(Path(bundle.path))]) == 1
