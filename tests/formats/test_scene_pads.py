"""Pads named in a scene file: an agent's `pad:` and the `pads:` list, read strictly, checked, carried into the
bundle and flown from (`compiler.pads`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from compiler.pads import bundle_pads
from compiler.pipeline import compile_schedule
from core.errors import InputError
from formats.scene import format_scene, parse_scene
from mapf.planning import plan
from mapfly.cli import main

SCENE = """\
arena: {lo: [0, 0, 0], hi: [1.8, 1.8, 2.0]}
obstacles:
  - {lo: [0.8, 0.8, 0.0], hi: [1.0, 1.0, 0.3]}
roadmap:
  lattice: {spacing: 0.3, connectivity: 26}
defaults: {speed: 0.4, body: crazyflie, obstacle_radius: 0.15, margin: 0.0}
agents:
  - {name: a, start: [0.45, 0.45, 0.55], goal: [1.35, 0.45, 0.55], pad: [0.3, 1.5]}
  - {name: b, start: [0.45, 1.35, 1.45], goal: [1.35, 1.35, 1.45]}
pads: [[1.5, 1.5], [1.5, 0.3, 0.0]]
"""


def _error(text: str) -> InputError:
    with pytest.raises(InputError) as info:
        parse_scene(text, "s.yaml")
    assert info.value.file == "s.yaml"
    return info.value


def test_pads_are_read_with_the_floor_as_default_height() -> None:
    scene = parse_scene(SCENE).scene
    assert scene is not None
    assert [(p.position.tolist(), p.drone) for p in scene.pads] == [
        ([0.3, 1.5, 0.0], "a"), ([1.5, 1.5, 0.0], None), ([1.5, 0.3, 0.0], None)]
    again = parse_scene(format_scene(parse_scene(SCENE)).replace("agents:", "defaults: {margin: 0}\nagents:"))
    assert [(p.position.tolist(), p.drone) for p in again.scene.pads] == [
        (p.position.tolist(), p.drone) for p in scene.pads]


@pytest.mark.parametrize(
    ("old", "new", "line", "words"),
    [
        ("pad: [0.3, 1.5]}", "pad: [0.3]}", 8, "agent a pad: expected [x, y] or [x, y, z], got 1 items"),
        ("pad: [0.3, 1.5]}", "pad: [2.3, 1.5]}", 8, "outside the arena's footprint"),
        ("pad: [0.3, 1.5]}", "pad: [0.9, 0.9]}", 8, "inside obstacle 1"),
        ("pad: [0.3, 1.5]}", "pads: [0.3, 1.5]}", 8, "unknown key 'pads'"),
        ("[1.5, 0.3, 0.0]]", "[1.6, 1.4]]", 10, "0.141 m from the pads entry on line 10; two drones cannot share"),
        ("1.35, 1.45]}", "1.35, 1.45], pad: [0.35, 1.5]}", 9,
         "agent b pad [0.35, 1.5, 0.0]: 0.05 m from agent a's pad on line 8; two drones cannot share a pad"),
        ("pads: [[1.5, 1.5], [1.5, 0.3, 0.0]]", "pads: {at: 1}", 10, "pads: expected a list"),
        ("pads: [[1.5, 1.5], [1.5, 0.3, 0.0]]", "pad: [[1.5, 1.5]]", 10, "unknown key 'pad'"),
    ],
)
def test_pad_errors_name_the_file_and_line(old: str, new: str, line: int, words: str) -> None:
    assert old in SCENE
    e = _error(SCENE.replace(old, new, 1))
    assert e.line == line and words in e.reason, str(e)


def test_pads_need_an_arena() -> None:
    text = "roadmap: {vertices: [[0, 0, 1], [1, 0, 1]], edges: [[0, 1]]}\n" \
           "agents: [{start: 0, goal: 1, pad: [0, 0]}]\n"
    e = _error(text)
    assert e.line == 2 and "pad: needs the scene's 'arena'" in e.reason


def test_two_drones_on_one_pad_exit_2_with_file_and_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "s.yaml"
    path.write_text(SCENE.replace("1.35, 1.45]}", "1.35, 1.45], pad: [0.3, 1.5]}"))
    code = main(["plan", "--scene", str(path), "-o", str(tmp_path / "x.schedule")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert f"{path}:9:" in err and "two drones cannot share a pad" in err


def test_the_pads_go_into_the_bundle_and_the_drones_fly_from_them(tmp_path: Path) -> None:
    """Compiled, the scene's pads are in the sealed manifest: drone a takes off from its own pad, drone b from a
    listed one, and both land on free pads of the scene's, never one for two."""
    problem = parse_scene(SCENE)
    schedule = plan(problem).schedule
    assert schedule is not None
    bundle = compile_schedule(schedule, mode="linear").write(tmp_path / "bundle")
    assert bundle.scene is not None and len(bundle.scene.pads) == 3
    pads = bundle_pads(bundle)
    assert pads.problem is None
    assert np.allclose(pads.pads[0], [0.3, 1.5, 0.0])
    listed = [p.position.tolist() for p in bundle.scene.pads]
    assert pads.pads[1].tolist() in listed[1:]
    assert all(spot.tolist() in listed for spot in pads.landings)
    assert pads.landings[0].tolist() != pads.landings[1].tolist()
