"""`mapfly compile` through the front door: outputs, --json, exit codes 0, 2, 5."""

from __future__ import annotations

import json
from pathlib import Path

from formats.bundle import read_bundle
from mapfly.cli import main

MAPS = Path(__file__).resolve().parents[2] / "maps"
SCENE = str(MAPS / "aviary_4_1b.yaml")
SCHEDULE = str(MAPS / "thesis_4_1b.schedule")


def test_compile_json_and_bundle(tmp_path, capsys) -> None:
    out = tmp_path / "bundle"
    assert main(["compile", "--scene", SCENE, SCHEDULE, "-o", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    for key in ("drones", "duration", "min_separation", "min_clearance", "max_speed", "max_accel", "pieces", "bytes",
                "format", "seconds"):
        assert key in summary
    assert summary["drones"] == 2 and summary["format"] == ["poly4d", "poly4d"]
    b = read_bundle(out)
    import hashlib

    assert b.manifest.schedule_sha256 == hashlib.sha256(Path(SCHEDULE).read_text().encode()).hexdigest()
    assert b.manifest.mode == "smooth" and b.manifest.margins.min_separation >= 0.99


def test_compile_bare_map_uses_a_tube(tmp_path, capsys) -> None:
    out = tmp_path / "b"
    args = ["compile", "--map", str(MAPS / "aviary_4_1b.mapR"), "--agents", str(MAPS / "thesis_4_1b.kruR"), SCHEDULE]
    assert main([*args, "-o", str(out), "--mode", "linear"]) == 0
    assert "tube 0.1 m" in capsys.readouterr().out
    assert read_bundle(out).manifest.tube == 0.1


def test_bad_input_is_exit_2(tmp_path, capsys) -> None:
    assert main(["compile", "--scene", SCENE, str(tmp_path / "missing.schedule"), "-o", str(tmp_path / "b")]) == 2
    assert "missing.schedule" in capsys.readouterr().err
    assert main(["compile", "--scene", SCENE, SCHEDULE, "-o", str(tmp_path / "b"), "--tube", "-1"]) == 2


def _long_line(tmp_path: Path, n: int) -> list[str]:
    """A bare boOX problem: one drone along n edges of a diagonal line, a short wait after every move (2n - 1
    actions; diagonal: on an axis-aligned line the compressed format stores the two still axes for free)."""
    (tmp_path / "line.mapR").write_text(
        f"Locations: {n + 1}\n" + "".join(f"{k}: {0.15 * k:.3f}, {0.1 * k:.3f}\n" for k in range(n + 1))
        + f"Vertices: {n + 1}\nEdges: {n}\n" + "".join(f"{{{k},{k + 1}}}\n" for k in range(n))
    )
    (tmp_path / "line.kruR").write_text(
        "Kruhobots: 1\n    1: [r = 0.15, lv = 1.000, la = 1.000, av = 0.785, aa = 0.524, wf = 0.200]\n"
        f"Start\n    Assignments: 1\n        1->0\nGoal\n    Assignments: 1\n        1->{n}\n"
    )
    rows, t = [], 0.0
    for k in range(n):
        rows.append(f"        {k} --> {k + 1} [{t:.3f}, {t + 0.5:.3f}]")
        t += 0.5
        if k < n - 1:
            rows.append(f"        {k + 1} --> {k + 1} [{t:.3f}, {t + 0.2:.3f}]")
            t += 0.2
    (tmp_path / "line.schedule").write_text("Kruhobot schedules [\n    schedule [1]: {\n" + "\n".join(rows)
                                            + "\n    }\n]\n")
    return ["--map", str(tmp_path / "line.mapR"), "--agents", str(tmp_path / "line.kruR"),
            str(tmp_path / "line.schedule")]


def test_infeasible_is_exit_5(tmp_path, capsys) -> None:
    """300 smoothed pieces cannot fit 4096 bytes even compressed: exit 5, the drone named, the excess given."""
    args = _long_line(tmp_path, 150)
    code = main(["compile", *args, "-o", str(tmp_path / "b")])
    err = capsys.readouterr().err
    assert code == 5
    assert "infeasible: drone 1" in err and "over by" in err
    assert not (tmp_path / "b").exists()
    # the linear baseline of the same schedule fits (linear segments are 5 bytes compressed)
    assert main(["compile", *args, "-o", str(tmp_path / "b"), "--mode", "linear"]) == 0
    assert read_bundle(tmp_path / "b").drones[0].format == "compressed"


def test_margin_on_the_command_line(tmp_path, capsys) -> None:
    """Bad margins are exit 2 with one line; the thesis plan (closest approach 1.06 × 0.4 m) keeps 2.4 cm of room
    between the drones, so 0.01 m compiles (bare boOX map: no boxes) and reports it in metres, 0.1 m is refused
    before any QP (exit 5) naming the pair."""
    bare = ["compile", "--map", str(MAPS / "aviary_4_1b.mapR"), "--agents", str(MAPS / "thesis_4_1b.kruR"), SCHEDULE]
    for bad in ("-0.1", "nan"):
        assert main([*bare, "-o", str(tmp_path / "b"), "--margin", bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--margin" in err[0]
    assert main([*bare, "-o", str(tmp_path / "ok"), "--margin", "0.01"]) == 0
    out = capsys.readouterr().out
    assert "margins (asked 0.01 m)" in out and "m outside the envelopes" in out and "-0.000" not in out
    assert read_bundle(tmp_path / "ok").manifest.margins.separation_margin_m >= 0.01 - 1e-3
    assert main([*bare, "-o", str(tmp_path / "no"), "--margin", "0.1"]) == 5
    err = capsys.readouterr().err
    assert "drones 1 and 2 come within 0.02" in err and "plan --margin 0.1" in err
    assert not (tmp_path / "no").exists()
