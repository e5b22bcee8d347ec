"""The demo's lines without flying: the table keeps mission names and labels whole at 80 columns, the thesis
makespans are explained, a failed flight is said once."""

from __future__ import annotations

from rich.console import Console

from mapfly.commands import demo


def test_table_keeps_mission_names_and_labels_whole_at_80_columns() -> None:
    rows = [{"mission": m.name, "drones": 6, "makespan": 7.098, "duration": 7.127, "mean_error": 0.012,
             "max_error": 0.045, "min_separation": 1.021, "truth_min_separation": 1.02, "safe": True,
             "start_skew_ms": 0.12, "stage": "done"} for m in demo.MISSIONS]
    console = Console(width=80, record=True)
    console.print(demo._table(rows))
    text = console.export_text()
    assert "…" not in text and max(map(len, text.splitlines())) <= 80, text
    for label in ("plan makespan s", "min separation (truth)", "start skew ms"):
        assert f" {label} " in text, text
    for m in demo.MISSIONS:
        assert f" {m.name} " in text, text
        assert m.name == m.scene.removesuffix(".yaml") or m.thesis_schedule  # named for its scene file


def test_plan_makespan_says_why_it_differs_from_the_thesis() -> None:
    line = demo._versus_thesis(15.0, 16.414)
    assert "1.414 s shorter than the thesis' boOX schedule (16.414 s)" in line
    assert "same closed-form collision check" in line
    assert demo._versus_thesis(16.414, 16.414) == ""


def test_failed_flight_line_names_mission_and_stage_once() -> None:
    line = demo._failure("aviary_3d_margin", "flight", "drone 3 lost its radio link")
    assert line == "aviary_3d_margin: the flight failed in the air: drone 3 lost its radio link"
    assert "flight flight" not in line
