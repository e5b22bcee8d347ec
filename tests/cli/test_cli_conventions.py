"""The house's command-line conventions, command by command: --help lists each command's own exit codes, a user's
mistake (unreadable file, bad output path, bad option, damaged run folder) is one line naming it with exit code 2,
and any MapflyError that escapes a command is one line with its exit code, never a traceback."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from _cli_helpers import MAPS, SCHEDULE, THESIS
from _cli_helpers import one_line as _one_line
from _cli_helpers import run as _run

from mapfly import exitcodes
from mapfly.cli import main

pytestmark = pytest.mark.realtime


@pytest.mark.parametrize(("command", "listed", "not_listed"), [
    ("validate", (0, 1, 2, 130), (3, 5, 6)),
    ("plan", (0, 2, 3, 4, 130), (1, 5, 6)),
    ("compile", (0, 2, 5, 130), (1, 3, 6)),
    ("go", (0, 2, 6, 7, 9, 130), (1, 3, 5)),
    ("sim", (0, 2), (1, 3, 130)),
    ("eval", (0, 1, 2, 130), (3, 5, 6)),
    ("plot", (0, 2, 130), (1, 3, 5)),
    ("view", (0, 2, 130), (1, 3, 5)),
    ("demo", (0, 2, 7, 130), (3, 5, 6)),
    ("status", (0, 2, 6, 130), (1, 3, 5, 7)),
    ("land", (0, 2, 6, 130), (1, 3, 5, 7)),
    ("hover", (0, 1, 2, 6, 7, 130), (3, 4, 5)),
])
def test_help_lists_the_commands_own_exit_codes(capsys: pytest.CaptureFixture[str], command: str,
                                                listed: tuple[int, ...], not_listed: tuple[int, ...]) -> None:
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    help_text = capsys.readouterr().out
    assert "--json" in help_text
    codes = {int(line.split()[0]) for line in help_text.split("exit codes:")[1].splitlines() if line.strip()}
    assert set(listed) <= codes and not codes & set(not_listed), codes


@pytest.mark.parametrize(("error", "code"), [
    ("mapf.planning:PlanningError", exitcodes.INVALID),
    ("core.errors:UsageError", exitcodes.INVALID),
    ("compiler.errors:InfeasibleError", exitcodes.INFEASIBLE),
    ("core.errors:ModelError", exitcodes.BAD_INPUT),
])
def test_an_escaping_mapfly_error_is_one_line_and_its_code(capsys: pytest.CaptureFixture[str],
                                                           monkeypatch: pytest.MonkeyPatch, error: str,
                                                           code: int) -> None:
    import importlib

    module, name = error.split(":")
    cls = getattr(importlib.import_module(module), name)

    def fail(*args: object, **kwargs: object) -> None:
        raise cls("the checker found something")

    monkeypatch.setattr("mapf.validate.validate", fail)  # the command imports it when it runs
    rc, _, err = _run(capsys, "validate", *THESIS, SCHEDULE)
    assert rc == code
    _one_line(err, "mapfly validate:", "the checker found something")


def test_reading_a_folder_or_binary_file_says_so(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    rc, _, err = _run(capsys, "validate", *THESIS, str(tmp_path))
    assert rc == exitcodes.BAD_INPUT
    _one_line(err, str(tmp_path), "is a folder, expected a file")
    binary = tmp_path / "x.schedule"
    binary.write_bytes(b"\x00\xff\xfe")
    rc, _, err = _run(capsys, "validate", *THESIS, str(binary))
    assert rc == exitcodes.BAD_INPUT
    _one_line(err, str(binary), "not UTF-8 text")


def test_plan_refuses_a_bad_output_path_before_planning(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    def never(*args: object, **kwargs: object) -> None:
        raise AssertionError("planned although the output cannot be written")

    monkeypatch.setattr("mapf.planning.plan", never)
    rc, _, err = _run(capsys, "plan", *THESIS, "-o", str(tmp_path))
    assert rc == exitcodes.BAD_INPUT
    _one_line(err, str(tmp_path), "is a folder")
    afile = tmp_path / "a.txt"
    afile.write_text("x")
    rc, _, err = _run(capsys, "plan", *THESIS, "-o", str(afile / "plan.schedule"))
    assert rc == exitcodes.BAD_INPUT
    _one_line(err, str(afile / "plan.schedule"), "is not a folder")


@pytest.mark.parametrize("value", ["-1", "0", "nan"])
def test_plan_names_the_timeout_option(capsys: pytest.CaptureFixture[str], tmp_path: Path, value: str) -> None:
    rc, _, err = _run(capsys, "plan", *THESIS, "-o", str(tmp_path / "p.schedule"), "--timeout", value)
    assert rc == exitcodes.BAD_INPUT
    _one_line(err, "--timeout: expected a positive number of seconds")


def test_plan_makes_a_missing_output_folder(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = tmp_path / "new" / "plan.schedule"
    rc, _, _ = _run(capsys, "plan", *THESIS, "-o", str(out))
    assert rc == exitcodes.OK
    assert out.read_text().startswith("Kruhobot schedules [")
    assert [p.name for p in out.parent.iterdir()] == ["plan.schedule"]  # no temporary file left


def test_atomic_write_into_an_unwritable_place_is_an_input_error(tmp_path: Path) -> None:
    from core.errors import InputError
    from core.files import atomic_write_text

    (tmp_path / "taken").mkdir()
    with pytest.raises(InputError, match="is a folder") as exc:
        atomic_write_text(tmp_path / "taken", "text")
    assert exc.value.file == str(tmp_path / "taken")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken"]


def test_compile_rejects_a_worker_count_below_one(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    rc, _, err = _run(capsys, "compile", *THESIS, SCHEDULE, "-o", str(tmp_path / "b"), "--workers", "0")
    assert rc == exitcodes.BAD_INPUT
    _one_line(err, "--workers", "got 0")
    assert not (tmp_path / "b").exists()


def test_go_refuses_a_run_dir_that_is_a_file(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                             bundle: Path) -> None:
    from uploader.runlog import RunFolder

    afile = tmp_path / "run.txt"
    afile.write_text("x")
    with pytest.raises(Exception, match="exists and is not a folder") as exc:
        RunFolder.create(afile, bundle)
    assert exc.value.file == str(afile)  # type: ignore[attr-defined]
    rc, _, err = _run(capsys, "go", str(bundle), "--uris", "udp://127.0.0.1:1", "udp://127.0.0.1:2",
                      "--dry-run", "--run-dir", str(afile))
    assert rc == exitcodes.BAD_INPUT
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == f"mapfly go: {afile}: exists and is not a folder; choose another --run-dir"


def test_plot_refuses_a_folder_as_picture(capsys: pytest.CaptureFixture[str], tmp_path: Path, bundle: Path) -> None:
    taken = tmp_path / "flight.png"
    taken.mkdir()
    rc, _, err = _run(capsys, "plot", str(bundle), "-o", str(taken))
    assert rc == exitcodes.BAD_INPUT
    _one_line(err, str(taken), "is a folder")


def test_eval_names_a_missing_log_that_run_json_names(capsys: pytest.CaptureFixture[str], run_dir: Path) -> None:
    assert _run(capsys, "eval", str(run_dir))[0] == exitcodes.OK
    (run_dir / "2.csv").unlink()
    rc, _, err = _run(capsys, "eval", str(run_dir))
    assert rc == exitcodes.BAD_INPUT
    _one_line(err, str(run_dir / "2.csv"), "cannot read flight log")


def test_eval_names_the_line_of_a_truncated_log(capsys: pytest.CaptureFixture[str], run_dir: Path) -> None:
    log = run_dir / "1.csv"
    lines = log.read_text().splitlines()
    log.write_text("\n".join(lines[:40]) + "\n" + lines[40][:9])  # cut mid-line, as a crash leaves it
    rc, _, err = _run(capsys, "eval", str(run_dir))
    assert rc == exitcodes.BAD_INPUT
    _one_line(err, f"{log}:41:", "expected 7 numbers")


@pytest.mark.parametrize(("argv", "expected"), [
    (["--drones", "2", "--port", "65535"], "--port: expected 1..65534 for 2 drones, got 65535"),
    (["--drones", "2", "--port", "0"], "--port: expected"),
    (["--drones", "2", "--loss", "2"], "--loss: expected a probability in [0, 1), got 2.0"),
])
def test_sim_rejects_bad_options_before_binding(capsys: pytest.CaptureFixture[str], argv: list[str],
                                                expected: str) -> None:
    rc, _, err = _run(capsys, "sim", *argv)
    assert rc == exitcodes.BAD_INPUT
    _one_line(err, expected)


def test_demo_rejects_negative_noise_before_any_work(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    rc, _, err = _run(capsys, "demo", "--noise", "-1", "--out", str(tmp_path / "out"))
    assert rc == exitcodes.BAD_INPUT
    _one_line(err, "--noise: expected metres >= 0, got -1.0")
    assert not (tmp_path / "out").exists()


def test_demo_refuses_an_output_that_is_a_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    afile = tmp_path / "out"
    afile.write_text("x")
    rc, _, err = _run(capsys, "demo", "--out", str(afile))
    assert rc == exitcodes.BAD_INPUT
    _one_line(err, str(afile), "--out: exists and is not a folder")



@pytest.mark.parametrize(("scene_text", "line", "named"), [
    ("name: x\nroadmap: {mapR: gone.mapR}\nagents:\n  - {name: '1', start: 0, goal: 7}\n", 2, "gone.mapR"),
    ("name: x\nroadmap: {mapR: m.mapR}\nagents_file: gone.kruR\n", 3, "gone.kruR"),
])
def test_a_missing_file_the_scene_names_points_at_the_scene_line(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                                  scene_text: str, line: int, named: str) -> None:
    shutil.copy(MAPS / "aviary_4_1b.mapR", tmp_path / "m.mapR")
    scene = tmp_path / "s.yaml"
    scene.write_text(scene_text)
    rc, _, err = _run(capsys, "validate", "--scene", str(scene), SCHEDULE)
    assert rc == exitcodes.BAD_INPUT
    _one_line(err, f"{scene}:{line}:", str(tmp_path / named), "no such file")


def test_go_interrupted_while_disconnecting_records_the_run(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                            bundle: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from uploader.flight import Flight

    disconnect = Flight.disconnect

    def interrupted(self: Flight) -> None:
        disconnect(self)
        raise KeyboardInterrupt

    monkeypatch.setattr(Flight, "disconnect", interrupted)
    rc, out, _ = _run(capsys, "go", str(bundle), "--sim", "--dry-run", "--run-dir", str(tmp_path / "run"), "--json",
                      "--below-budget")  # the thesis schedule keeps no margin
    assert rc == exitcodes.INTERRUPTED
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["stage"] == "interrupted" and json.loads(out)["ok"] is False
    assert [d["outcome"] for d in meta["drones"]] == ["interrupted", "interrupted"]


@pytest.mark.parametrize(("text", "expected"), [
    ("0 0 0\n# a comment\n1,2\n", ":3: expected 'x y z' or 'x,y,z' in metres, got '1,2'"),
    ("0 0 0\n1 1 nan\n", ":2: expected 'x y z'"),
    ("\n", ": expected one 'x y z' line per drone, found none"),
])
def test_sim_names_the_bad_line_of_a_positions_file(capsys: pytest.CaptureFixture[str], tmp_path: Path, text: str,
                                                    expected: str) -> None:
    positions = tmp_path / "starts.txt"
    positions.write_text(text)
    rc, _, err = _run(capsys, "sim", "--positions", str(positions))
    assert rc == exitcodes.BAD_INPUT
    _one_line(err, f"{positions}{expected}")


@pytest.mark.parametrize("argv", [
    ["compile", *THESIS, SCHEDULE, "-o", "{tmp}/b", "--amax", "inf"],
    ["compile", *THESIS, SCHEDULE, "-o", "{tmp}/b", "--vmax", "nan"],
    ["go", "{bundle}", "--sim", "--dry-run", "--hover-time", "nan", "--run-dir", "{tmp}/run"],
    ["sim", "--drones", "1", "--noise", "nan"],
])
def test_non_finite_option_values_are_bad_input(capsys: pytest.CaptureFixture[str], tmp_path: Path, bundle: Path,
                                                argv: list[str]) -> None:
    rc, _, err = _run(capsys, *(a.format(tmp=tmp_path, bundle=bundle) for a in argv))
    assert rc == exitcodes.BAD_INPUT
    _one_line(err, f"mapfly {argv[0]}: -", "expected")
    assert list(tmp_path.iterdir()) == []


def test_a_scene_agent_uri_must_be_a_cflib_uri(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    shutil.copy(MAPS / "aviary_4_1b.mapR", tmp_path / "m.mapR")
    scene = tmp_path / "s.yaml"
    scene.write_text("name: x\nroadmap: {mapR: m.mapR}\nagents:\n  - {name: '1', start: 0, goal: 7, uri: 42}\n"
                     "  - {name: '2', start: 1, goal: 6}\n")
    rc, _, err = _run(capsys, "validate", "--scene", str(scene), SCHEDULE)
    assert rc == exitcodes.BAD_INPUT
    _one_line(err, f"{scene}:4: agent 1 uri: expected a cflib URI", "got '42'")
