"""Messages that name the numbers a user needs: distances, what is required, the margin's share, the fix."""

from __future__ import annotations

from pathlib import Path

import pytest
from _cli_helpers import one_line, run

from mapfly import exitcodes


def _scene(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "s.yaml"
    path.write_text(text)
    return path


def test_goals_too_close_name_distance_requirement_and_margin(tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    """Two Crazyflies 0.6 m apart vertically touch only with the 3 cm margin (envelope 0.6 m + 0.04 m)."""
    scene = _scene(tmp_path, "arena: {size: [3, 3, 2]}\nroadmap:\n  lattice: {spacing: 0.3}\nagents:\n"
                   "  - {name: a, start: {near: [0.3, 0.3, 0.5]}, goal: [2.4, 2.4, 0.55]}\n"
                   "  - {name: b, start: {near: [0.9, 0.3, 0.5]}, goal: [2.4, 2.4, 1.15]}\n")
    rc, _, err = run(capsys, "plan", "--scene", str(scene), "-o", str(tmp_path / "p.schedule"))
    assert rc == exitcodes.UNSOLVABLE
    one_line(err, "agents a and b: goal vertices", "[2.4, 2.4, 0.55]", "[2.4, 2.4, 1.15]", "0.600 m apart",
             "the 0.640 m their bodies need", "0.600 m where the bodies' envelopes touch",
             "0.040 m from the 0.03 m margin", "{near: [x, y, z]}", "lower the margin")
