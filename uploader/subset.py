"""Fly a subset of a bundle (`mapfly go --only`): the other drones stay on their pads, and every flown drone's whole
flight — take-off from its pad, move to start, trajectory, move to its landing spot, landing — must keep its
ellipsoid clear of each grounded drone's ellipsoid sitting on its pad, or the subset is refused.

The flown drones keep the pads the whole bundle gives them (the grounded drones sit on the others), their landing
spots are planned among themselves (`compiler.pads`), and the check samples every path at ≤ 1 cm.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from compiler.pads import GivenPads, bundle_pads
from core.bodies import separation_radii
from core.errors import InputError
from formats.bundle import Bundle
from uploader.errors import PreflightError

SAMPLE = 0.01  # m between two checked points of a straight stage; trajectories at 10 ms


@dataclasses.dataclass(frozen=True)
class Subset:
    """The bundle with only the flown drones, and their pads where they sit among the whole bundle's pads."""

    bundle: Bundle
    pads: GivenPads


def _line(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    k = max(2, int(np.ceil(np.linalg.norm(b - a) / SAMPLE)) + 1)
    return np.linspace(a, b, k)


def only(bundle: Bundle, names: Sequence[str], pads: GivenPads | None = None) -> Subset:
    """The subset `names` of `bundle` (each drone at most once, all in the bundle: else InputError), checked clear
    of the grounded drones on their pads (`pads` given, the rest planned as `bundle_pads` does): else
    PreflightError naming the pair and the stage. Nothing is connected."""
    order = [d.name for d in bundle.drones]
    unknown = [n for n in names if n not in order]
    if unknown:
        raise InputError(f"--only: no drone {unknown[0]!r} in the bundle (it has {', '.join(order)})")
    if len(set(names)) != len(names):
        raise InputError("--only: a drone named twice")
    full = bundle_pads(bundle, pads)
    keep = [i for i, n in enumerate(order) if n in names]
    rest = [i for i in range(len(order)) if i not in keep]
    kept = tuple(bundle.drones[i] for i in keep)
    abort = bundle.manifest.contingency  # the flown drones' own manoeuvres (not checked against the grounded ones)
    sub = dataclasses.replace(bundle, manifest=dataclasses.replace(
        bundle.manifest, drones=kept, contingency=None if abort is None else abort.only(list(keep))))
    sub_pads = full.pads[keep]
    landings = bundle_pads(sub, GivenPads.at([order[i] for i in keep], sub_pads)).landings
    for k, i in enumerate(keep):
        d = bundle.drones[i]
        start, goal = np.asarray(d.start[:3], float), np.asarray(d.goal[:3], float)
        top = np.array([sub_pads[k, 0], sub_pads[k, 1], start[2]])
        over = np.array([landings[k, 0], landings[k, 1], goal[2]])
        ts = np.arange(0.0, float(d.trajectory.duration) + 0.01, 0.01)
        stages = {
            "take-off": _line(sub_pads[k], top), "the move to start": _line(top, start),
            "its trajectory": np.asarray(d.trajectory.eval(ts))[..., :3].reshape(-1, 3),
            "the move to its landing spot": _line(goal, over), "landing": _line(over, landings[k]),
        }
        for j in rest:
            g = bundle.drones[j]
            c = separation_radii(np.asarray(d.body_radii, float), np.asarray(g.body_radii, float))
            for stage, path in stages.items():
                sep = float(np.linalg.norm((path - full.pads[j]) / c, axis=1).min())
                if sep < 1.0:
                    why = (f"--only: drone {d.name} comes within separation {sep:.2f} (1 = touching) of drone "
                           f"{g.name} sitting on its pad ({full.pads[j, 0]:.2f}, {full.pads[j, 1]:.2f}) during "
                           f"{stage}; fly drone {g.name} too, or move it away")
                    raise PreflightError({d.name: why})
    return Subset(sub, GivenPads.at([order[i] for i in keep], sub_pads))
