"""Fixtures of the compiler tests; the schedules themselves are in _compiler_cases.py (importable by name)."""

from __future__ import annotations

import pytest
from _compiler_cases import crossing

from core.model import Schedule


@pytest.fixture
def crossing_schedule() -> Schedule:
    return crossing()
