"""Suite-wide test settings: the real-time flights share two pytest-xdist workers and keep the CPU.

Tests marked `realtime` fly simulated drones over UDP against the wall clock, mostly waiting (a few drones'
simulator takes a tenth of a core); `--dist loadgroup` keeps them in two groups of whole modules, one worker each
(a group is larger than any other unit and collected first, so it is that worker's first unit), while the
CPU-bound tests run on a third (`make test`: -n 3). Collected first,
the real-time tests also run first without xdist. A process lowers its own priority (nice +10) before its first
CPU-bound test, once no real-time test is left for it: the flights, and the simulator and `go` processes they
start, keep the CPU they need when the compiles beside them (`slow`: tens of seconds each, collected before the
other CPU-bound tests so none is the run's last) would take it. Each test gets its own folder of drone locks
(uploader.locks), so tests that reach the same URIs side by side do not refuse each other.
"""

from __future__ import annotations

import os
from typing import Any

import pytest

NICE = 10  # the CPU-bound tests' niceness: the scheduler gives a nice-0 flight ~10× their share of a core


#: tests/uploader/conftest.py's session bundles, built once for every process (its `_once`)
SHARED_BUNDLES = frozenset({"bundles", "aviary_margin"})


def _rank(item: pytest.Item) -> int:
    """Real-time tests first, then the slow compiles and the CPU-bound tests that build the bundles the real-time
    ones fly (so the other worker builds them early), then the rest (sorted stably: order kept within each)."""
    if item.get_closest_marker("realtime"):
        return 0
    return 1 if item.get_closest_marker("slow") or SHARED_BUNDLES & set(getattr(item, "fixturenames", ())) else 2


#: xdist groups the real-time tests are shared among (one worker each; `make test` runs one more for the CPU-bound)
REALTIME_GROUPS = 2


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Put the real-time tests into REALTIME_GROUPS xdist groups, whole modules each (their module fixtures are
    built once), balanced by test count, and order the collection by `_rank`."""
    modules: dict[str, int] = {}
    for item in items:
        if item.get_closest_marker("realtime"):
            modules[item.nodeid.split("::")[0]] = modules.get(item.nodeid.split("::")[0], 0) + 1
    load, group = [0] * REALTIME_GROUPS, {}
    for module, n in sorted(modules.items(), key=lambda kv: (-kv[1], kv[0])):
        g = load.index(min(load))
        group[module], load[g] = g, load[g] + n
    for item in items:
        if item.get_closest_marker("realtime"):
            item.add_marker(pytest.mark.xdist_group(f"realtime{group[item.nodeid.split('::')[0]]}"))
    items.sort(key=_rank)


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node: Any) -> None:
    """Tell each xdist worker whether the controller schedules by loadgroup (a worker's own options say "no")."""
    node.workerinput[_LOADGROUP] = node.config.option.dist == "loadgroup"


_LOADGROUP = "mapfly_loadgroup"


def _realtime_first(config: pytest.Config) -> bool:
    """True when this process runs its real-time tests before any other: one process (collection order), or an
    xdist worker under `--dist loadgroup` (the real-time group is the largest unit, handed out first)."""
    worker = getattr(config, "workerinput", None)
    return worker is None or bool(worker.get(_LOADGROUP))


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    """Lower this process's priority before its first CPU-bound test (irreversible without privileges, so only
    where no real-time test can follow in this process)."""
    if item.get_closest_marker("realtime") or item.config.stash.get(_niced, False):
        return
    if _realtime_first(item.config):
        os.nice(NICE)
    item.config.stash[_niced] = True


_niced = pytest.StashKey[bool]()


@pytest.fixture(autouse=True)
def _own_drone_locks(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MAPFLY_RUNTIME_DIR", str(tmp_path_factory.mktemp("runtime")))
