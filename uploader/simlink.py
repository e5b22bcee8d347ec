"""A simulated swarm for a bundle (`mapfly go --sim`, tests): drones on their pads (`compiler.pads`)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from compiler.pads import bundle_pads
from sim.faults import Faults
from sim.localisation import box_anchors
from sim.process import SimProcess
from sim.server import SimSwarm, find_free_base_port
from uploader.link import CrazyflieLink
from uploader.timing import DroneClock


@dataclass(frozen=True)
class SimDrones:
    """A running simulated swarm: one URI per bundle drone (bundle order) and the swarm itself (in this process,
    or in a child process of its own: `SimProcess`, which gives its truth and lag)."""

    uris: tuple[str, ...]
    swarm: SimSwarm | SimProcess

    @property
    def broadcasts(self) -> tuple[tuple[str, str], ...]:
        """(drone URI, the swarm's broadcast URI) for FlightOptions.broadcasts: one broadcast starts them all."""
        uri = self.swarm.broadcast_uri
        return () if uri is None else tuple((u, uri) for u in self.uris)

    def link_factory(self, uri: str, timeout: float) -> CrazyflieLink:
        """A cflib link to one of these drones whose clock maps their timestamps by the simulator's own epoch
        (`DroneClock` offset known), so data late from a loaded simulator are placed at their instants."""
        return CrazyflieLink(uri, timeout, clock=DroneClock(self.swarm.epoch))


def floor_positions(bundle: Any) -> np.ndarray:
    """(n, 3): each bundle drone's pad, where it stands before take-off (below its start where that is free)."""
    return bundle_pads(bundle).pads


@contextmanager
def simulate(bundle: Any, *, noise: float | None = None, seed: int = 0, faults: Faults | None = None,
             localisation: str | None = None, process: bool = False) -> Iterator[SimDrones]:
    """Start a simulated drone on each bundle drone's pad (with the positioning system the bundle was compiled for,
    or the named preset; Loco anchors at the arena's corners); stop it on exit. `process` runs the swarm in a child
    process of its own (sim.process), so that it keeps real time beside cflib's threads on a busy machine."""
    positions = floor_positions(bundle)
    extra: dict[str, Any] = {} if noise is None else {"noise": noise}
    named = localisation or getattr(getattr(bundle, "manifest", None), "localisation", None)
    if named is not None:
        extra["localisation"] = str(named)
    if getattr(bundle, "scene", None) is not None:  # Loco anchors in the corners of the flight space
        extra["anchors"] = box_anchors(bundle.scene.arena.lo, bundle.scene.arena.hi)
    kind = SimProcess if process else SimSwarm
    with kind(positions=positions, base_port=find_free_base_port(len(positions)), seed=seed, faults=faults,
              **extra) as swarm:
        yield SimDrones(tuple(swarm.uris), swarm)
