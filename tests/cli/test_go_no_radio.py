"""Flying with no Crazyradio plugged in: one result naming the reason and the drones once, no cflib traceback,
no line cut at 80 columns (`mapfly go` and `mapfly.fly`). URIs name dongle 9, absent on any lab machine too."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import mapfly
from compiler import compile_schedule
from formats.scene import load_scene
from mapf.planning import plan

ROOT = Path(__file__).resolve().parents[2]
NAMES = [f"cf{i}" for i in range(1, 11)]
URIS = [f"radio://9/80/2M/E7E7E7E7{i:02d}" for i in range(1, 11)]
REASON = f"drones {', '.join(NAMES)}: connection failed: no Crazyradio found"


@pytest.fixture(scope="module")
def ten(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The ten drones of maps/team_formation_10.yaml, compiled linear (the fastest bundle of ten); its 3 cm margin
    is below motion capture's error budget, so the flights below pass --below-budget: only the radio refuses."""
    planned = plan(load_scene(ROOT / "maps" / "team_formation_10.yaml"), algorithm="prioritized")
    assert planned.schedule is not None
    return compile_schedule(planned.schedule, mode="linear").write(tmp_path_factory.mktemp("ten") / "bundle").path


def test_go_without_a_radio_says_it_once_and_cuts_no_line(ten: Path, tmp_path: Path) -> None:
    env = {**os.environ, "COLUMNS": "80"}
    done = subprocess.run([sys.executable, "-m", "mapfly", "go", str(ten), "--below-budget", "--uris", *URIS],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 6, done
    out = done.stdout.splitlines()
    assert out[0].startswith("run folder ") and len(out) == 2, done.stdout  # no table repeating one reason
    assert out[1].startswith(f"refused before take-off: {REASON}"), out[1]
    err = [line for line in done.stderr.splitlines() if not line.startswith("mapfly go: warning: flying below")]
    assert "Traceback" not in done.stderr and "…" not in done.stderr, done.stderr
    assert len(err) == 10 and all(len(line) <= 80 for line in err), done.stderr
    assert all(line.startswith(f"drone {n:>4}") and line.rstrip().endswith("refused (why: the last line)")
               for n, line in zip(NAMES, err, strict=True)), done.stderr


def test_fly_without_a_radio_returns_one_refused_result(ten: Path, tmp_path: Path,
                                                        capfd: pytest.CaptureFixture[str]) -> None:
    """As its docstring and docs/api.md say: a RunResult, not an exception; cflib's tracebacks not printed."""
    flown = mapfly.fly(ten, URIS, run_dir=tmp_path / "run", below_budget=True)
    assert not flown.ok and flown.stage == "preflight"
    assert flown.reason is not None and flown.reason.startswith(f"refused before take-off: {REASON}")
    assert [d.outcome for d in flown.drones] == ["refused"] * 10
    assert capfd.readouterr().err == ""


def test_fly_with_a_uri_missing_is_refused_before_any_run_folder(ten: Path, tmp_path: Path,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(mapfly.InputError, match=r"^uris=: expected 10 URIs \(one per drone of the bundle, in bundle "
                       r"order\), got 9$"):
        mapfly.fly(ten, URIS[:9])
    assert not (tmp_path / "runs").exists()


def test_status_without_a_radio_is_one_line_naming_the_drones(tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, "-m", "mapfly", "status", "--uris", *URIS], cwd=tmp_path,
                          env={**os.environ, "COLUMNS": "80"}, capture_output=True, text=True, timeout=120)
    assert done.returncode == 6, done
    names = ", ".join(str(i) for i in range(1, 11))
    assert done.stdout.splitlines() == [f"drones {names}: connection failed: no Crazyradio found (cflib: Cannot find "
                                        "a Crazyradio Dongle): plug one in, or fly the simulator (--sim)"], done.stdout
    assert "Traceback" not in done.stderr
