"""What each drone says about itself, for `mapfly status` and before `mapfly hover`: whether it answers, its
battery, its position estimate and whether it has settled, its firmware, its trajectory memory."""

from __future__ import annotations

import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uploader import preflight
from uploader.errors import LinkError
from uploader.link import HEALTH_WINDOW, CrazyflieLink

#: Parameters that name the firmware (the build's revision), where the drone has them.
FIRMWARE_PARAMS = ("firmware.revision0", "firmware.revision1", "firmware.modified")


@dataclass(frozen=True)
class DroneStatus:
    """One drone: `error` is why it did not answer (then the rest is empty); positions in m, battery in V."""

    uri: str
    error: str | None = None
    battery: float | None = None
    position: tuple[float, float, float] | None = None
    settled: bool | None = None  # the estimate's variances have settled (the preflight's convergence check)
    firmware: dict[str, str] | None = None
    memory_bytes: int | None = None
    memory_free: int | None = None  # after the given trajectory, or the whole memory

    def to_json(self) -> dict[str, Any]:
        return {"uri": self.uri, "ok": self.error is None, "error": self.error, "battery_v": self.battery,
                "position": list(self.position) if self.position is not None else None, "settled": self.settled,
                "firmware": self.firmware, "trajectory_memory_bytes": self.memory_bytes,
                "trajectory_memory_free": self.memory_free}


def read_status(uris: Sequence[str], *, timeout: float = 10.0, listen: float = 1.2,
                used: Sequence[int] | None = None, cache_dir: Path | None = None) -> list[DroneStatus]:
    """Connect every URI in parallel, listen to its state and health for `listen` s, close; `used` gives the
    bytes each drone's trajectory will take of its memory."""

    def one(k: int) -> DroneStatus:
        uri = uris[k]
        link = CrazyflieLink(uri, timeout, cache_dir=cache_dir)
        try:
            link.connect()
            link.start_logging(20)
            deadline = time.monotonic() + max(listen, HEALTH_WINDOW * 0.1 + 0.1)
            while time.monotonic() < deadline and link.lost is None:
                time.sleep(0.05)
            health = link.health
            _, state = link.state
            firmware = {p: link.param(p) for p in FIRMWARE_PARAMS if link.has_param(p)}
            size = link.trajectory_memory_size
        except LinkError as exc:
            return DroneStatus(uri, exc.reason)
        finally:
            link.close()
        battery = float(np.median(health[:, 3])) if len(health) else None
        position = tuple(float(v) for v in state[:3]) if np.all(np.isfinite(state[:3])) else None
        settled = preflight.estimate_problem(health, HEALTH_WINDOW, preflight.PreflightLimits()) is None
        free = size - (used[k] if used is not None else 0)
        return DroneStatus(uri, None, battery, position, settled, firmware, size, free)  # type: ignore[arg-type]

    with ThreadPoolExecutor(max_workers=max(1, len(uris)), thread_name_prefix="mapfly-status") as pool:
        return list(pool.map(one, range(len(uris))))
