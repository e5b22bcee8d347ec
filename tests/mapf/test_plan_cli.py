"""`mapfly plan` end to end: schedule file in boOX's format, --json record, exit codes 0 / 2 / 4 (3: no plan at all
within the timeout, see test_anytime)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from _plan_helpers import DATA, MAPS

from formats.boox import load_problem, parse_bounds, read_schedule
from formats.scene import load_scene
from mapf.validate import validate
from mapfly.cli import main

SMALL = ["--map", str(DATA / "small00R.mapR"), "--agents", str(DATA / "small00R.kruR")]


def test_plan_writes_boox_schedule_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "small.schedule"
    assert main(["plan", *SMALL, "-o", str(out), "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert set(rec) >= {"solved", "optimal", "makespan", "sum_of_costs", "seconds"}
    assert rec["solved"] is True and rec["optimal"] is True
    assert rec["makespan"] == pytest.approx(8.124, abs=1e-3)
    assert out.read_text().startswith("Kruhobot schedules [")
    back = read_schedule(out, load_problem(DATA / "small00R.mapR", DATA / "small00R.kruR"))
    assert validate(back).valid
    # The file is what `mapfly validate` accepts too.
    assert main(["validate", *SMALL, str(out)]) == 0


def test_plan_prioritized_on_a_3d_scene(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "aviary.schedule"
    assert main(["plan", "--scene", str(MAPS / "aviary_3d.yaml"), "-o", str(out), "--algorithm", "prioritized",
                 "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["solved"] is True and rec["optimal"] is False
    assert "feasible" in rec["guarantee"]
    assert validate(read_schedule(out, load_scene(MAPS / "aviary_3d.yaml"))).valid


def test_plan_human_summary_names_the_guarantee(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", *SMALL, "-o", str(tmp_path / "s.schedule")]) == 0
    err = capsys.readouterr().err
    assert "makespan 8.124" in err and "makespan-optimal" in err


def test_plan_unsolvable_exits_4(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cut = tmp_path / "cut.mapR"  # vertex 3, the goal of kruhobot 3, loses both its edges
    text = (DATA / "small00R.mapR").read_text()
    cut.write_text(text.replace("Edges: 10", "Edges: 8").replace("{2,3}\n", "").replace("{3,9}\n", ""))
    out = tmp_path / "never.schedule"
    assert main(["plan", "--map", str(cut), "--agents", str(DATA / "small00R.kruR"), "-o", str(out),
                 "--json"]) == 4
    rec = json.loads(capsys.readouterr().out)
    assert rec["solved"] is False and rec["status"] == "unsolvable"
    assert not out.exists()


def test_plan_timeout_writes_the_best_plan_with_its_bounds(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    """On --timeout smtcbsr still writes a validated plan (the prioritized one at worst) and both bounds: in the
    --json record, in the summary and as the schedule file's last line."""
    scene = MAPS / "aviary_3d_margin.yaml"
    out = tmp_path / "m.schedule"
    assert main(["plan", "--scene", str(scene), "-o", str(out), "--timeout", "1", "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["solved"] is True and rec["status"] == "solved"
    assert 0 < rec["lower_bound"] <= rec["makespan"] + 1e-9
    assert rec["gap"] == pytest.approx((rec["makespan"] - rec["lower_bound"]) / rec["lower_bound"], abs=1e-6)
    if not rec["optimal"]:
        assert "(proven), gap" in rec["guarantee"] and rec["gap"] > 0
    bounds = parse_bounds(out.read_text())
    assert bounds is not None and bounds.lower <= rec["lower_bound"] and bounds.upper >= rec["makespan"] - 5e-4
    assert validate(read_schedule(out, load_scene(scene))).valid


def test_plan_bad_input_is_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    broken = tmp_path / "broken.kruR"
    broken.write_text("Kruhobots: 1\n    1: [r = oops]\n")
    assert main(["plan", "--map", str(DATA / "small00R.mapR"), "--agents", str(broken), "-o",
                 str(tmp_path / "y.schedule")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "broken.kruR" in err[0]
    assert main(["plan", *SMALL, "-o", str(tmp_path / "z.schedule"), "--timeout", "-1"]) == 2
    assert "timeout" in capsys.readouterr().err


def test_plan_help_documents_exit_codes(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["plan", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "3    plan: timeout" in text and "proven unsolvable" in text and "prioritized" in text
