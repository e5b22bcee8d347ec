"""Messages that name the numbers a user needs: distances, what is required, the margin's share, the fix."""

from __future__ import annotations

import re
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
    scene = _scene(tmp_path, "arena: {size: [3, 3, 2]}\nroadmap:\n  lattice: {spacing: 0.3}\n"
                   "defaults: {margin: 0.03}\nagents:\n"
                   "  - {name: a, start: {near: [0.3, 0.3, 0.5]}, goal: [2.4, 2.4, 0.55]}\n"
                   "  - {name: b, start: {near: [0.9, 0.3, 0.5]}, goal: [2.4, 2.4, 1.15]}\n")
    rc, _, err = run(capsys, "plan", "--scene", str(scene), "-o", str(tmp_path / "p.schedule"))
    assert rc == exitcodes.UNSOLVABLE
    one_line(err, "agents a and b: goal vertices", "[2.4, 2.4, 0.55]", "[2.4, 2.4, 1.15]", "0.600 m apart",
             "the 0.640 m their bodies need", "0.600 m where the bodies' envelopes touch",
             "0.040 m from the 0.03 m margin", "{near: [x, y, z]}", "lower the margin")


def test_start_near_a_wall_says_where_lattice_vertices_go(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A start 0.15 m from a wall: the grid lines, the 0.18 m (radius + margin) a vertex keeps, the inset fix."""
    scene = _scene(tmp_path, "arena: {size: [3, 3, 2]}\nroadmap:\n  lattice: {spacing: 0.5}\n"
                   "defaults: {margin: 0.03}\nagents:\n"
                   "  - {name: a, start: [0.15, 0.5, 0.5], goal: {near: [2.5, 2.5, 1.0]}}\n")
    rc, _, err = run(capsys, "plan", "--scene", str(scene), "-o", str(tmp_path / "p.schedule"))
    assert rc == exitcodes.BAD_INPUT
    one_line(err, f"{scene}:6: agent a start", "nearest 0 at [0.25, 0.25, 0.25], 0.367 m away",
             "without 'inset' centred in the arena, at least 0.18 m (obstacle radius + margin) from each wall",
             "x = 0.25, 0.75 … 2.75", "z = 0.25, 0.75 … 1.75", "is 0.15 m from the nearest wall or box",
             "set the lattice's inset", "{near: [x, y, z]}")


def test_schedule_for_another_scene_says_so(capsys: pytest.CaptureFixture[str]) -> None:
    """The thesis 4.1b schedule read with scene 4.1a: the file, the line, both positions and the fix."""
    from _cli_helpers import MAPS, SCHEDULE

    rc, _, err = run(capsys, "validate", "--scene", str(MAPS / "aviary_4_1a.yaml"), SCHEDULE)
    assert rc == exitcodes.BAD_INPUT
    one_line(err, f"{SCHEDULE}:8: kruhobot 1: plan ends at vertex 7 (at [1.6, 1.0, 1.0]), expected its goal 8 "
             "(at [1.6, 1.6, 1.0])", "does not match the scene", "mapfly plan")


def test_compile_explains_its_durations(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The thesis plan meets the limits at its own pace: the line says why it flies its makespan and what the
    uniform stretch and the time-optimal figures are."""
    from _cli_helpers import SCHEDULE, THESIS

    rc, out, _ = run(capsys, "compile", *THESIS, SCHEDULE, "-o", str(tmp_path / "b"))
    assert rc == exitcodes.OK
    first = out.splitlines()[0]
    assert re.search(r"duration 16\.414 s \(the schedule's makespan, flown at the plan's pace within the limits; "
                     r"never shorter without --fastest; the first smoothing, at the schedule's times, slowed "
                     r"uniformly to the limits would take \d+\.\d{3} s; "
                     r"time-optimal along the same paths \(toppra, what --fastest aims at\): "
                     r"\d+\.\d{3} s\)",
                     first), first
