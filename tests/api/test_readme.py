"""The README's library example runs as written (from a folder holding the repository's maps)."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

import mapfly
from formats.bundle import Bundle
from uploader import RunResult

pytestmark = pytest.mark.realtime

ROOT = Path(__file__).resolve().parents[2]


def readme_examples() -> list[str]:
    """The ```python blocks of README.md."""
    return re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)


def test_the_readme_has_an_api_example() -> None:
    assert any("mapfly.compile(" in block for block in readme_examples())


@pytest.mark.parametrize("block", readme_examples())
def test_readme_example_runs_twice(block: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """As a user runs a script again: the second run writes new run folders, it is not refused. The first run
    flies in real time over cflib and UDP; the second flies `fly`'s timeline in fast-forward (`mapfly.simulate`,
    the same run folders), as the real-time flight has nothing left to show the second time."""
    (tmp_path / "maps").symlink_to(ROOT / "maps")
    monkeypatch.chdir(tmp_path)
    runs = set()
    for again in (False, True):
        if again:
            monkeypatch.setattr(mapfly, "fly", _fast_forward_fly)
        namespace: dict[str, object] = {}
        exec(compile(block, "README.md", "exec"), namespace)
        assert (tmp_path / "out" / "api" / "run.png").is_file()
        flown = namespace["flown"]
        assert flown.ok, flown.reason  # type: ignore[attr-defined]
        assert os.path.isdir(flown.run_dir)  # type: ignore[attr-defined]
        runs |= {str(namespace["run"].run_dir), str(flown.run_dir)}  # type: ignore[attr-defined]
    assert len(runs) == 4


def _fast_forward_fly(bundle: Bundle, *, sim: bool, sim_localisation: str | None = None) -> RunResult:
    """`mapfly.fly(bundle, sim=True, …)` on the fast-forward simulator."""
    assert sim
    return mapfly.simulate(bundle, localisation=sim_localisation)
