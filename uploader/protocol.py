"""What the flight sequencing needs of one drone: a small link protocol, so the same `Flight` drives cflib
(`uploader.link.CrazyflieLink`) and an in-memory fake in unit tests, and a factory that makes a link for a URI."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

#: Called with (PC monotonic time of the sample, state (6,)) for every state sample, from the link's thread.
StateSink = Callable[[float, np.ndarray], None]


class Commander(Protocol):
    """The high-level commander calls the flight sends (the subset of cflib's HighLevelCommander it uses)."""

    def takeoff(self, absolute_height_m: float, duration_s: float, group_mask: int = ..., yaw: float | None = ...
                ) -> None: ...

    def land(self, absolute_height_m: float, duration_s: float, group_mask: int = ..., yaw: float | None = ...
             ) -> None: ...

    def go_to(self, x: float, y: float, z: float, yaw: float, duration_s: float, relative: bool = ...,
              linear: bool = ..., group_mask: int = ...) -> None: ...

    def stop(self, group_mask: int = ...) -> None: ...

    def start_trajectory(self, trajectory_id: int, time_scale: float = ..., relative: bool = ...,
                         reversed: bool = ..., group_mask: int = ...) -> None: ...

    def define_trajectory(self, trajectory_id: int, offset: int, n_pieces: int, type: int = ...) -> None: ...

    def set_group_mask(self, group_mask: int = ...) -> None: ...


class DroneLink(Protocol):
    """One drone: connect, parameters, trajectory memory, streamed state and health, commander, close.

    Every blocking call is bounded by `timeout` (s) and raises `LinkError` naming the URI when it runs out."""

    uri: str
    timeout: float

    def connect(self) -> None: ...

    def close(self, stop_motors: bool = True) -> None:
        """Close the link; `stop_motors` False: without the zero set-point that cuts the motors (a drone in the
        air)."""

    @property
    def lost(self) -> str | None: ...

    def has_param(self, name: str) -> bool: ...

    def param_problem(self, name: str, value: float) -> str | None: ...

    def set_param(self, name: str, value: float) -> None: ...

    @property
    def trajectory_memory_size(self) -> int: ...

    def write_trajectory(self, data: bytes, progress: Callable[[int], None] | None = None) -> None: ...

    def read_trajectory(self, length: int) -> bytes: ...

    def start_logging(self, period_ms: int) -> None: ...

    def set_sink(self, sink: StateSink | None) -> None: ...

    @property
    def state(self) -> tuple[float, np.ndarray]: ...

    @property
    def setpoint(self) -> tuple[float, np.ndarray]: ...

    @property
    def reports_start(self) -> bool: ...

    @property
    def start_instant(self) -> float | None: ...

    @property
    def health(self) -> np.ndarray: ...

    @property
    def silent_for(self) -> float: ...

    @property
    def hl(self) -> Commander: ...

    def send_extpos(self, position: np.ndarray, quaternion: np.ndarray | None = None) -> None: ...

    def param(self, name: str) -> str: ...

    def read_param(self, name: str) -> str: ...


#: Makes the link to the drone at a URI, with the given timeout (s) for each wait: `CrazyflieLink` by default.
LinkFactory = Callable[[str, float], DroneLink]
