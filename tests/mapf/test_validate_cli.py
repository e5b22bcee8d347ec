"""`mapfly validate` end to end: exit codes 0 / 1 / 2, JSON output, and one clear line per broken input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mapfly.cli import main

DATA = Path(__file__).resolve().parents[1] / "data" / "boox"
MAPS = Path(__file__).resolve().parents[2] / "maps"
SMALL = ["--map", str(DATA / "small00R.mapR"), "--agents", str(DATA / "small00R.kruR")]
SCHEDULE = (DATA / "small00R.smtcbsRstar.schedule").read_text()


def test_boox_samples_validate(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", *SMALL, str(DATA / "small00R.smtcbsRstar.schedule"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["valid"] is True and out["makespan"] == 8.124 and out["sum_of_costs"] == 23.013
    assert out["collisions"] == []
    grid = ["--map", str(DATA / "grid_4x4.mapR"), "--agents", str(DATA / "grid_4x4_k4.kruR")]
    assert main(["validate", *grid, str(DATA / "grid_4x4_k4.smtcbsRstar.schedule"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["valid"], out["makespan"], out["sum_of_costs"]) == (True, 4.0, 12.0)


def test_scene_and_human_output(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", "--scene", str(MAPS / "aviary_4_1b.yaml"), str(MAPS / "thesis_4_1b.schedule")]) == 0
    out = capsys.readouterr().out
    assert "valid" in out and "makespan 16.414" in out


def test_shifted_action_is_invalid(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.schedule"
    bad.write_text(SCHEDULE.replace("1 --> 1 [2.000, 2.061]\n        1 --> 5 [2.061, 4.061]",
                                    "1 --> 5 [2.000, 4.000]\n        5 --> 5 [4.000, 4.061]"))
    assert main(["validate", *SMALL, str(bad), "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["valid"] is False and {tuple(c["agents"]) for c in out["collisions"]} == {("1", "2")}
    assert main(["validate", *SMALL, str(bad)]) == 1
    assert "INVALID" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("text", "line", "words"),
    [
        ("\n".join(SCHEDULE.splitlines()[:6]), 6, "file ends early"),
        (SCHEDULE.replace("5 --> 8 [4.061", "5 --> 42 [4.061"), 6, "unknown vertex 42"),
        (SCHEDULE.replace("5 --> 8 [4.061, 6.889]", "5 --> 9 [4.061, 6.889]"), 6, "not an edge"),
        (SCHEDULE.replace("1 --> 5 [2.061", "1 --> 5 [2.000"), 5, "overlaps"),
    ],
)
def test_broken_schedule_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, line: int,
                                     words: str) -> None:
    bad = tmp_path / "bad.schedule"
    bad.write_text(text)
    assert main(["validate", *SMALL, str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"{bad}:{line}:" in err and words in err


def test_broken_map_and_missing_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    m = tmp_path / "m.mapR"
    m.write_text("\n".join((DATA / "small00R.mapR").read_text().splitlines()[:15]))
    assert main(["validate", "--map", str(m), "--agents", str(DATA / "small00R.kruR"), "x.schedule"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"{m}:15: file ends early" in err
    assert main(["validate", *SMALL, str(tmp_path / "none.schedule")]) == 2
    assert "none.schedule: no such file" in capsys.readouterr().err
    assert main(["validate", "--scene", str(MAPS / "aviary_4_1b.yaml"), "--agents", "a.kruR", "s"]) == 2
    assert "--agents goes with --map" in capsys.readouterr().err
    assert main(["validate", "--map", str(DATA / "small00R.mapR"), "s"]) == 2
    assert "--map needs --agents" in capsys.readouterr().err


def test_help_documents_exit_codes(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["validate", "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert "exit codes" in out and "--scene" in out and "--json" in out
