"""The session's bundles (conftest.py) are what `go` accepts: the compiler's checks pass on their bytes, thesis8's
re-encoding in the compressed format included. Not real-time, so the CPU-bound worker builds them early and the
real-time flights find them built (tests/conftest.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from compiler.recheck import recheck
from core.trajectory import TrajectoryFormat
from formats.bundle import Bundle, read_bundle


@pytest.mark.parametrize("name", ["thesis4", "thesis8", "aviary4", "aviary8"])
def test_each_session_bundle_passes_the_compilers_checks(bundles: dict[str, Path], name: str) -> None:
    bundle = read_bundle(bundles[name])
    checked = recheck(bundle)
    assert checked.verification.ok and checked.duration == pytest.approx(bundle.duration, abs=1e-3)
    formats = {d.format for d in bundle.drones}
    assert formats == ({TrajectoryFormat.COMPRESSED} if name == "thesis8" else {TrajectoryFormat.POLY4D})


def test_the_margin_bundle_has_a_verified_contingency(aviary_margin: Bundle) -> None:
    c = recheck(aviary_margin).contingency
    assert c is not None and not c.unsafe and c.min_separation >= 1.0
