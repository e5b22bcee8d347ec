"""How each drone that took off ended, as the flight can prove it: landed (confirmed below LANDED_Z, then its
motors stopped on the floor), not confirmed down (last seen at a height, at a time), or stopped in the air by the
operator's emergency stop. The run's exit code and last line say when a drone is not confirmed down."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

#: m: a drone whose fresh position estimate is below this after its landing is down.
LANDED_Z = 0.15


class Down(StrEnum):
    """The three endings of a drone that took off."""

    LANDED = "landed"
    NOT_DOWN = "not confirmed down"
    STOPPED = "stopped in the air"


@dataclass(frozen=True)
class Ending:
    """One drone's ending: what, at which height (m) and when (s since the planned synchronised start, or None)."""

    down: Down
    z: float
    t: float | None = None

    def __str__(self) -> str:
        z = f"{self.z:.2f} m" if np.isfinite(self.z) else "unknown"
        if self.down is Down.LANDED:
            return f"landed (z = {z}, motors off)"
        if self.down is Down.STOPPED:
            return f"stopped in the air (emergency stop at z = {z})"
        when = f"{self.t:.2f} s" if self.t is not None and np.isfinite(self.t) else "unknown"
        return f"not confirmed down (last seen at z = {z}, t = {when})"


def summary(endings: dict[str, Ending]) -> str | None:
    """The last line of a run when a drone is not confirmed down (None when every drone that flew is)."""
    up = {name: e for name, e in endings.items() if e.down is Down.NOT_DOWN}
    if not up:
        return None
    names = ", ".join(f"{name} ({e})" for name, e in up.items())
    return (f"{len(up)} drone(s) not confirmed down: {names}; they may still be flying: look before entering the "
            "arena, and land them with `mapfly land` (or cut them with `mapfly stop`)")
