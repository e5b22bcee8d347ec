"""What the time stages take and give: the swarm (its bodies and free space) and a timed flight."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.model import Problem, Scene
from core.trajectory import Trajectory


@dataclass(frozen=True, eq=False)
class Swarm:
    """The drones and their free space: names, envelope radii (n, 3), obstacle radii (n,), the margin (m) kept
    beyond both, the scene (None: free space unknown) and the tube radius (m; None: no tube)."""

    names: list[str]
    radii: np.ndarray
    r_obs: np.ndarray
    margin: float
    scene: Scene | None
    tube: float | None

    @classmethod
    def of(cls, problem: Problem, margin: float, tube: float | None) -> Swarm:
        """The problem's drones in its scene, keeping `margin` (m), in tubes of radius `tube` (None: none)."""
        radii = np.array([a.body.radii for a in problem.agents]).reshape(-1, 3)
        r_obs = np.array([a.obstacle_radius for a in problem.agents])
        return cls([a.name for a in problem.agents], radii, r_obs, margin, problem.scene, tube)


@dataclass(frozen=True, eq=False)
class Timed:
    """A timed flight: per drone its trajectory, and the flight times (m + 1,) of the grid's boundaries; beside it
    the uniform stretch's and toppra's flight times (CompileResult documents them; None where not computed)."""

    trajectories: list[Trajectory]
    flight: np.ndarray
    uniform_duration: float | None = None
    optimal_duration: float | None = None

    @property
    def duration(self) -> float:
        return float(self.flight[-1])
