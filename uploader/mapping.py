"""Which Crazyflie flies which bundle drone: URIs in bundle order, by name or initial position in Crazyswarm2's
crazyflies.yaml (read by `uploader.crazyflies`), or the URIs the scene gave (carried in the bundle)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from core.errors import InputError
from uploader.crazyflies import Crazyflies, Robot, check_uri, load_config

if TYPE_CHECKING:
    from formats.bundle import Bundle

#: m, how far (horizontally) a robot's initial_position may be from a drone's pad to be matched to it by position.
MATCH_TOLERANCE = 0.25

__all__ = ["Robot", "check_uri", "load_crazyflies", "map_by_bundle", "map_by_name", "map_by_order", "map_robots"]


def map_by_order(names: Sequence[str], uris: Sequence[str]) -> dict[str, str]:
    """Drone name → URI, pairing the bundle's drones in order with the URIs given."""
    if len(uris) != len(names):
        raise InputError(f"expected {len(names)} URIs (one per drone of the bundle, in bundle order), got {len(uris)}")
    if len(set(uris)) != len(uris):
        raise InputError("expected distinct URIs, got a URI twice")
    return {name: check_uri(uri) for name, uri in zip(names, uris, strict=True)}


def map_by_bundle(bundle: Bundle) -> dict[str, str]:
    """Each drone on the URI its scene gave it (carried in the bundle), when no other source is named."""
    missing = [d.name for d in bundle.drones if not d.uri]
    if missing:
        raise InputError(f"drone {missing[0]} has no URI in the bundle (its scene gave none): expected --uris, "
                         "--crazyflies or --sim", str(bundle.path / "manifest.json"))
    return map_by_order([d.name for d in bundle.drones], [str(d.uri) for d in bundle.drones])


def load_crazyflies(path: str | Path) -> dict[str, Robot]:
    """The robots of a Crazyswarm2 crazyflies.yaml by name (uploader.crazyflies has the whole file)."""
    return load_config(path).robots


def map_robots(names: Sequence[str], config: Crazyflies, pads: np.ndarray | None = None,
               tolerance: float = MATCH_TOLERANCE) -> dict[str, Robot]:
    """Drone name → robot: the robot named like the drone, else `cf<name>` (Crazyswarm's cf1…), else (with the
    drones' planned `pads` (n, 3)) the enabled robot not yet taken whose initial_position is nearest the drone's pad,
    within `tolerance` m horizontally. A disabled robot a drone needs, or a drone without a robot, is an InputError
    naming the file and the robot's line."""
    out: dict[str, Robot] = {}
    for name in names:
        robot = config.robots.get(name) or config.robots.get(f"cf{name}")
        if robot is not None:
            if not robot.enabled:
                raise InputError(f"robot {robot.name} (drone {name} of the bundle) is disabled", config.file,
                                 robot.line)
            out[name] = robot
    for i, name in enumerate(names):
        if name in out:
            continue
        taken = {r.name for r in out.values()}
        free = [r for r in config.robots.values() if r.enabled and r.initial_position is not None
                and r.name not in taken]
        where = ""
        if pads is not None and free:
            dist = [float(np.linalg.norm(r.initial_position[:2] - pads[i, :2])) for r in free]  # type: ignore[index]
            k = int(np.argmin(dist))
            if dist[k] <= tolerance:
                out[name] = free[k]
                continue
            where = (f", and no enabled robot's initial_position is within {tolerance:g} m of its pad "
                     f"({pads[i, 0]:.2f}, {pads[i, 1]:.2f}) (nearest: {free[k].name}, {dist[k]:.2f} m)")
        raise InputError(f"no robot named {name!r} or 'cf{name}' for drone {name} of the bundle{where}", config.file)
    return out


def map_by_name(names: Sequence[str], path: str | Path, pads: np.ndarray | None = None) -> dict[str, str]:
    """Drone name → URI from crazyflies.yaml (`map_robots`)."""
    return {name: robot.uri for name, robot in map_robots(names, load_config(path), pads).items()}
