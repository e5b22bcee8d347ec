"""The bundle's contingency: what every drone does if the flight is aborted during its trajectory (its schema).

Per abort instant k, at trajectory time `times[k]` (s since the synchronised start) every drone receives
go_to(`hold[k, i]`, `brake[k]` s), rests `settle` s, moves at its hold height to above its landing spot
`spot[k, i]` in `move[k]` s (none when 0), rests `settle` s and lands straight down onto the spot in `land[k]` s.
An abort at τ flies the first instant at or after τ (the trajectories run on until then). Stored in the bundle
as `contingency.json` (compact JSON, the object `to_json` gives) named with its sha256 in the manifest's optional
`contingency` entry; `compiler.contingency` plans and verifies it, `uploader.contingency` flies it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from core.errors import InputError

#: The file in the bundle folder.
FILE = "contingency.json"
#: Metres and seconds are stored to 0.1 mm and 0.1 ms.
DECIMALS = 4


@dataclass(frozen=True, eq=False)
class Contingency:
    """Abort manoeuvres per instant k (K instants, n drones): times, brake, move, land (K,) s; hold, spot (K, n, 3)
    m; settle (s of rest after the brake and after the move) and jitter (s: how late the brake may be received
    and still be verified)."""

    times: np.ndarray
    brake: np.ndarray
    move: np.ndarray
    land: np.ndarray
    hold: np.ndarray
    spot: np.ndarray
    settle: float
    jitter: float

    def __post_init__(self) -> None:
        for name in ("times", "brake", "move", "land", "hold", "spot"):
            a = np.round(np.asarray(getattr(self, name), dtype=float), DECIMALS)
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def n_instants(self) -> int:
        return len(self.times)

    def at(self, tau: float) -> int:
        """The instant flown for an abort at trajectory time `tau` (s): the first at or after it, else the last."""
        return min(int(np.searchsorted(self.times, tau - 1e-9, side="left")), len(self.times) - 1)

    def end(self, k: int) -> float:
        """Seconds from instant k's brake until its drones are down."""
        return float(self.brake[k] + self.settle + (self.move[k] + self.settle if self.move[k] > 0 else 0.0)
                     + self.land[k])

    def only(self, drones: list[int]) -> Contingency:
        """The contingency of some drones (indices, in their new order): their manoeuvres are their own, so every
        pair among them stays as verified."""
        return Contingency(self.times, self.brake, self.move, self.land, self.hold[:, drones], self.spot[:, drones],
                           self.settle, self.jitter)

    def to_json(self) -> dict[str, Any]:
        """The contingency.json object."""
        def rows(a: np.ndarray) -> list:
            return np.round(a, DECIMALS).tolist()

        return {"settle": self.settle, "jitter": self.jitter, "times": rows(self.times), "brake": rows(self.brake),
                "move": rows(self.move), "land": rows(self.land), "hold": rows(self.hold), "spot": rows(self.spot)}

    @classmethod
    def from_json(cls, obj: object, n_drones: int, where: str) -> Contingency:
        """Read a contingency.json object for `n_drones`; InputError naming `where` if it is malformed."""
        if not isinstance(obj, dict):
            raise InputError("contingency: expected a JSON object", where)
        missing = [k for k in ("settle", "jitter", "times", "brake", "move", "land", "hold", "spot") if k not in obj]
        if missing:
            raise InputError(f"contingency: missing {', '.join(missing)}", where)
        try:
            arrays = {k: np.asarray(obj[k], dtype=float) for k in ("times", "brake", "move", "land", "hold", "spot")}
            settle, jitter = float(obj["settle"]), float(obj["jitter"])
        except (TypeError, ValueError):
            raise InputError("contingency: expected numbers", where) from None
        k = len(arrays["times"])
        shapes = {"times": (k,), "brake": (k,), "move": (k,), "land": (k,), "hold": (k, n_drones, 3),
                  "spot": (k, n_drones, 3)}
        for name, shape in shapes.items():
            if arrays[name].shape != shape or not np.all(np.isfinite(arrays[name])):
                raise InputError(f"contingency: {name} expected finite numbers of shape {shape}, got "
                                 f"{arrays[name].shape}", where)
        if k == 0 or np.any(np.diff(arrays["times"]) <= 0) or np.any(arrays["brake"] <= 0) \
                or np.any(arrays["move"] < 0) or np.any(arrays["land"] <= 0) or not settle > jitter >= 0:
            raise InputError("contingency: expected increasing instants, positive durations and settle > jitter "
                             ">= 0", where)
        return cls(settle=settle, jitter=jitter, **arrays)
