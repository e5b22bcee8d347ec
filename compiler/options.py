"""How to compile, as one typed value: what `compile_schedule` takes and hands whole to the stage using each field."""

from __future__ import annotations

from dataclasses import dataclass

from core.model import Limits
from core.trajectory import Mode


@dataclass(frozen=True)
class CompileOptions:
    """How to compile (the keyword arguments of `compile_schedule`, which documents each)."""

    mode: Mode | str = Mode.SMOOTH
    limits: Limits | None = None
    fastest: bool = False
    tube: float | None = None
    iterations: int = 0
    workers: int | None = None
    margin: float | None = None
    unsafe_aborts: bool = False
