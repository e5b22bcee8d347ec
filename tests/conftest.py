"""Suite-wide test settings: the real-time flights share one pytest-xdist worker.

Tests marked `realtime` fly simulated drones over UDP against the wall clock; run side by side they would
compete for the two cores and miss real time, so `--dist loadgroup` keeps them on one worker while the
CPU-bound tests run on the others. Each test gets its own folder of drone locks (uploader.locks), so tests
that reach the same URIs side by side do not refuse each other.
"""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Put every real-time test into the one xdist group `realtime`."""
    for item in items:
        if item.get_closest_marker("realtime"):
            item.add_marker(pytest.mark.xdist_group("realtime"))


@pytest.fixture(autouse=True)
def _own_drone_locks(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MAPFLY_RUNTIME_DIR", str(tmp_path_factory.mktemp("runtime")))
