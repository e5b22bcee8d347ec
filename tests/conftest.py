"""Suite-wide test settings: the real-time flights share one pytest-xdist worker.

Tests marked `realtime` fly simulated drones over UDP against the wall clock; run side by side they would
compete for the two cores and miss real time, so `--dist loadgroup` keeps them on one worker while the
CPU-bound tests run on the others.
"""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Put every real-time test into the one xdist group `realtime`."""
    for item in items:
        if item.get_closest_marker("realtime"):
            item.add_marker(pytest.mark.xdist_group("realtime"))
