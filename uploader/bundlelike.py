"""What the uploader needs of a bundle, as protocols (formats.bundle's records satisfy them; tests and `mapfly
hover` build their own)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np


class TrajectoryLike(Protocol):
    """What the uploader needs of a compiled trajectory (core.trajectory.Trajectory)."""

    @property
    def duration(self) -> float: ...

    def eval(self, t: float | np.ndarray, order: int = 0) -> np.ndarray: ...


class DroneLike(Protocol):
    """One drone of a bundle (formats.bundle's drone record); read-only, as that frozen record is."""

    @property
    def name(self) -> str: ...
    @property
    def start(self) -> np.ndarray: ...
    @property
    def goal(self) -> np.ndarray: ...
    @property
    def body_radii(self) -> np.ndarray: ...
    @property
    def obstacle_radius(self) -> float: ...
    @property
    def format(self) -> str: ...
    @property
    def n_pieces(self) -> int: ...
    @property
    def data(self) -> bytes: ...
    @property
    def trajectory(self) -> TrajectoryLike: ...


class BundleLike(Protocol):
    """What the uploader needs of a bundle (formats.bundle.Bundle)."""

    @property
    def drones(self) -> Sequence[DroneLike]: ...

    @property
    def duration(self) -> float: ...
