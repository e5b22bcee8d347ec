"""Compiler errors: a schedule that cannot be turned into a verifiable flight, with the drone and step named."""

from __future__ import annotations

from core.errors import MapflyError


class InfeasibleError(MapflyError):
    """No verifiable trajectory exists for this schedule (QP infeasible, margins violated, memory exceeded).

    `drone` and `step` name where it failed when known (step = global step index, 0-based)."""

    def __init__(self, message: str, drone: str | None = None, step: int | None = None) -> None:
        self.drone = drone
        self.step = step
        self.reason = message
        where = []
        if drone is not None:
            where.append(f"drone {drone}")
        if step is not None:
            where.append(f"step {step}")
        super().__init__(f"{', '.join(where)}: {message}" if where else message)
