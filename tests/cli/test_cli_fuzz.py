"""A table of absurd values for every option of every command (read from the parser itself, so a new option is
covered the day it is added) and for every scene, boOX and bundle field: no traceback, no hang, an exit code the
command's --help documents, and a bad value is one line on stderr naming the option (or the file and line)."""

from __future__ import annotations

import argparse
import json
import re
import shutil
from pathlib import Path
from typing import Any

import pytest
import yaml
from _cli_helpers import MAPS, SCHEDULE, THESIS

from mapfly import exitcodes
from mapfly.cli import build_parser, main

#: Values nobody means: signs, zero, non-finite, astronomic, not numbers, empty, exponent forms, a huge integer.
ABSURD = ["-1", "0", "nan", "inf", "-inf", "1e300", "-1e300", "abc", "", "1e6", "1e-9", "99999999999999999999",
          "/", "x" * 300]
#: A valid invocation per command, into which each option gets each absurd value ({tmp}, {bundle}, {run} filled in).
BASE = {
    "validate": [*THESIS, SCHEDULE],
    "plan": [*THESIS, "-o", "{tmp}/p.schedule"],
    "compile": [*THESIS, SCHEDULE, "-o", "{tmp}/b", "--mode", "linear"],
    "go": ["{bundle}", "--uris", "udp://127.0.0.1:9", "udp://127.0.0.1:10", "--dry-run", "--run-dir", "{tmp}/gorun"],
    "sim": ["--drones", "2"],
    "eval": ["{run}"],
    "plot": ["{bundle}", "-o", "{tmp}/x.png"],
    "view": ["{run}", "-o", "{tmp}/x.html"],
    "demo": ["--out", "{tmp}/out"],
    "status": ["--uris", "udp://127.0.0.1:9"],
    "land": ["--uris", "udp://127.0.0.1:9", "--duration", "3"],
    "stop": ["--uris", "udp://127.0.0.1:9"],
    "hover": ["--sim", "1", "--time", "1"],
}
#: Options whose absurd values would only start long legitimate work (a real flight of --hover-time seconds is not
#: a mistake), or that take no value.
SKIP = {"--help", "--json"}


class _Accepted(Exception):
    """Raised where a command would start serving or flying for good: the options were all accepted."""


def _documented_codes(command: str, capsys: pytest.CaptureFixture[str]) -> set[int]:
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = capsys.readouterr().out.split("exit codes:")[1]
    return {int(line.split()[0]) for line in text.splitlines() if line.strip()}


def _value_options() -> list[tuple[str, str]]:
    """(command, option) for every option of every command that takes a value."""
    out = []
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for command, parser in sorted(sub.choices.items()):
        for action in parser._actions:
            if action.option_strings and action.nargs != 0 and action.option_strings[-1] not in SKIP:
                out.append((command, action.option_strings[-1]))
    return out


def _replace_option(argv: list[str], option: str, value: str) -> list[str]:
    """argv with `option value` (and value2 for --uris, one per drone) instead of the base's own value(s) for it."""
    out = list(argv)
    if option in out:
        i = out.index(option)
        end = i + 2
        while option == "--uris" and end < len(out) and not out[end].startswith("-"):
            end += 1
        del out[i:end]
    return [*out, option, *([value, f"{value}2"] if option == "--uris" else [value])]


@pytest.fixture()
def guarded(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """Accepted sim and demo options stop where the simulator would serve forever and the demo fly a minute."""
    def accepted(*args: object, **kwargs: object) -> None:
        raise _Accepted

    monkeypatch.setattr("sim.server.SimSwarm.start", accepted)
    monkeypatch.setattr("mapfly.commands.demo._mission", accepted)
    monkeypatch.chdir(tmp_path)  # relative paths given as values land in the test's folder


def _check(capsys: pytest.CaptureFixture[str], command: str, argv: list[str], named: tuple[str, ...]) -> int:
    """Run and check the conventions; the exit code (0 also when _Accepted)."""
    documented = _documented_codes(command, capsys)
    try:
        rc = main([command, *argv])
    except _Accepted:
        rc = exitcodes.OK
    _, err = capsys.readouterr()
    assert "Traceback" not in err, err
    assert rc in documented, (rc, err)
    if rc == exitcodes.BAD_INPUT:
        lines = [line for line in err.strip().splitlines() if ": warning: " not in line]
        assert len(lines) == 1, err
        assert lines[0].startswith(f"mapfly {command}"), lines[0]
        assert any(n and n in lines[0] for n in named), (named, lines[0])
    return rc


@pytest.mark.timeout(60)
@pytest.mark.usefixtures("guarded")
@pytest.mark.parametrize("value", ABSURD)
@pytest.mark.parametrize(("command", "option"), _value_options())
def test_every_option_takes_every_absurd_value_in_stride(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                         bundle: Path, run_dir: Path, command: str, option: str,
                                                         value: str) -> None:
    base = [a.format(tmp=tmp_path, bundle=bundle, run=run_dir) for a in BASE[command]]
    _check(capsys, command, _replace_option(base, option, value), (option, value))


@pytest.mark.timeout(60)
@pytest.mark.usefixtures("guarded")
@pytest.mark.parametrize("value", ["", "/", "/dev/null", "missing", "{binary}", "{folder}", "x" * 300])
@pytest.mark.parametrize(("command", "index"), [("validate", 2), ("compile", 2), ("go", 0), ("eval", 0),
                                                ("plot", 0), ("view", 0)])
def test_every_positional_takes_absurd_paths_in_stride(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                       bundle: Path, run_dir: Path, command: str, index: int,
                                                       value: str) -> None:
    (tmp_path / "binary").write_bytes(b"\x00\xff\xfe" * 10)
    (tmp_path / "folder").mkdir()
    value = value.format(binary=tmp_path / "binary", folder=tmp_path / "folder")
    argv = [a.format(tmp=tmp_path, bundle=bundle, run=run_dir) for a in BASE[command]]
    argv[index] = value
    _check(capsys, command, argv, (value or "expected", "expected"))


# --- scene fields ------------------------------------------------------------------------------------------------

#: A small scene with every field; FUZZ marks the field under test.
SCENE: dict[str, Any] = {
    "name": "fuzz",
    "arena": {"lo": [0, 0, 0], "hi": [1.8, 1.8, 2.0]},
    "obstacles": [{"center": [0.9, 0.9, 0.5], "size": [0.3, 0.3, 1.0]}],
    "roadmap": {"lattice": {"spacing": 0.6, "connectivity": 6, "heights": [0.6, 1.2], "obstacle_radius": 0.15}},
    "limits": {"vmax": 1.0, "amax": 2.0},
    "defaults": {"speed": 0.5, "body": "crazyflie", "obstacle_radius": 0.15},
    "agents": [
        {"name": "a", "start": {"near": [0.3, 0.3, 0.6]}, "goal": {"near": [1.5, 1.5, 1.2]}, "speed": 0.5,
         "body": {"ellipsoid": [0.12, 0.12, 0.3]}, "obstacle_radius": 0.15, "uri": "udp://127.0.0.1:19850"},
        {"name": "b", "start": [0.3, 1.5, 0.6], "goal": [1.5, 0.3, 1.2], "body": {"radius": 0.15}},
    ],
}
SCENE_VALUES = ["-1", "0", ".nan", ".inf", "1e300", "-1e300", "abc", "''", "[]", "{}", "null", "[1, 2]", "1e6",
                "true", "[.nan, 0, 0]", "[1e300, 1e300, 1e300]", "{near: abc}", "99999999999999999999"]


def _field_paths(node: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every leaf and inner node of the scene (a key or list index path), except the root."""
    out = [path] if path else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _field_paths(v, (*path, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _field_paths(v, (*path, i))
    return out


def _with(node: Any, path: tuple[Any, ...], value: Any) -> Any:
    if not path:
        return value
    copy = dict(node) if isinstance(node, dict) else list(node)
    copy[path[0]] = _with(node[path[0]], path[1:], value)
    return copy


@pytest.mark.timeout(60)
@pytest.mark.parametrize("value", SCENE_VALUES)
@pytest.mark.parametrize("path", _field_paths(SCENE), ids=lambda p: ".".join(map(str, p)))
def test_every_scene_field_takes_every_absurd_value_in_stride(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                              path: tuple[Any, ...], value: str) -> None:
    text = yaml.safe_dump(_with(SCENE, path, "FUZZ"), default_flow_style=None, sort_keys=False, width=200)
    scene = tmp_path / "s.yaml"
    scene.write_text(text.replace("FUZZ", value))
    rc = _check(capsys, "plan", ["--scene", str(scene), "-o", str(tmp_path / "p.schedule"), "--timeout", "10"],
                (f"{scene}:",))
    if rc == exitcodes.OK:
        assert (tmp_path / "p.schedule").is_file()


# --- boOX files --------------------------------------------------------------------------------------------------

_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?")
BOOX_VALUES = ["-1", "0", "nan", "inf", "1e300", "abc", "", "99999999999999999999", "0.000001"]


def _number_slots() -> list[tuple[str, int]]:
    """(file, k): the k-th number of each thesis boOX file (every one of .kruR and .mapR, a sample of the schedule)."""
    out = []
    for name, step in (("aviary_4_1b.mapR", 1), ("thesis_4_1b.kruR", 1), ("thesis_4_1b.schedule", 3)):
        n = len(_NUMBER.findall((MAPS / name).read_text()))
        out += [(name, k) for k in range(0, n, step)]
    return out


@pytest.mark.timeout(60)
@pytest.mark.parametrize("value", BOOX_VALUES)
@pytest.mark.parametrize(("name", "k"), _number_slots())
def test_every_boox_number_takes_every_absurd_value_in_stride(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                              name: str, k: int, value: str) -> None:
    for f in ("aviary_4_1b.mapR", "thesis_4_1b.kruR", "thesis_4_1b.schedule"):
        shutil.copy(MAPS / f, tmp_path / f)
    target = tmp_path / name
    text = target.read_text()
    m = list(_NUMBER.finditer(text))[k]
    target.write_text(text[:m.start()] + value + text[m.end():])
    files = [str(tmp_path / f) for f in ("aviary_4_1b.mapR", "thesis_4_1b.kruR", "thesis_4_1b.schedule")]
    # a changed map or speed may make the schedule the file at fault: any of the three, with its line
    _check(capsys, "validate", ["--map", files[0], "--agents", files[1], files[2]], tuple(f"{f}:" for f in files))


# --- bundle manifest fields --------------------------------------------------------------------------------------

BUNDLE_VALUES: list[Any] = [-1, 0, 1e300, -1e300, "abc", "", None, [], {}, [1, 2], True, "../../etc/passwd"]


def _manifest_paths() -> list[tuple[Any, ...]]:
    keys = ["format_version", "mode", "makespan", "duration", "limits", "arena", "obstacles", "tube", "margins",
            "time_warp", "drones"]
    drone = ["name", "uri", "body_radii", "obstacle_radius", "start", "goal", "format", "pieces", "bytes", "csv",
             "bin", "schedule"]
    return [(k,) for k in keys] + [("drones", 0, k) for k in drone] + [("arena", "lo"), ("time_warp", 0)]


@pytest.mark.timeout(60)
@pytest.mark.usefixtures("guarded")
@pytest.mark.parametrize("value", BUNDLE_VALUES, ids=repr)
@pytest.mark.parametrize("path", _manifest_paths(), ids=lambda p: ".".join(map(str, p)))
def test_every_bundle_field_takes_every_absurd_value_in_stride(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                               bundle: Path, path: tuple[Any, ...],
                                                               value: Any) -> None:
    copy = tmp_path / "bundle"
    shutil.copytree(bundle, copy)
    manifest = json.loads((copy / "manifest.json").read_text())
    (copy / "manifest.json").write_text(json.dumps(_with(manifest, path, value)))
    _check(capsys, "sim", ["--bundle", str(copy)], (str(copy),))
