"""How to fly (`FlightOptions`): fault policy, log rate, timing and the checks' limits, and the durations of the
take-off, moves and landing that every timeline (`Flight`, the fast-forward flight, the watchdog) derives from them."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

from compiler.phases import motion_time
from core.errorbudget import SYSTEMS
from core.errors import InputError
from core.model import Limits
from uploader import broadcast, preflight

#: s: the largest start skew measured with one start packet per link (benchmarks/results/start_skew.txt: 20
#: simulated drones, 2 shared cores, at worst 24.3 ms), what a start that no broadcast reaches is budgeted
UNICAST_SKEW = 0.025


@dataclass(frozen=True)
class FlightOptions:
    """How to fly: fault policy, log rate, timing and the checks' limits."""

    on_fault: Literal["land", "hover"] = "land"
    log_rate: float = 50.0  # Hz, 1..100, state samples per second in the logs
    goto_start: bool = False  # fly each drone to its start instead of refusing one that is not there
    dry_run: bool = False  # everything up to (not including) take-off
    limits: preflight.PreflightLimits = field(default_factory=preflight.PreflightLimits)
    timeout: float = 5.0  # s, the longest wait for any one answer from a drone
    connect_timeout: float = 10.0  # s, to connect (TOC and parameter download)
    converge_timeout: float = 10.0  # s, for the position estimate to settle
    reset_estimator: bool = True  # kalman.resetEstimation before the convergence check
    takeoff_speed: float = 0.4  # m/s average climb
    move_speed: float = 0.3  # m/s average speed of the move to start
    land_speed: float = 0.3  # m/s average descent
    settle: float = 0.5  # s of rest after the take-off and after the move to start
    hover_time: float = 10.0  # s the others hold on a fault with on_fault="hover" before landing
    min_motion: float = 1.0  # s, the shortest take-off, move to start and landing
    start_deadline: float = 0.2  # s after which a drone whose trajectory start is not confirmed counts as lost
    close_timeout: float = 5.0  # s, the longest wait for the links to close
    reach_time: float = 10.0  # s the landing goes on sending land to a drone it no longer hears from
    #: one broadcast per radio channel (uploader.broadcast; links no broadcast reaches: sequential), or one packet
    #: per link from one thread back to back, or from a thread per link (benchmarks/results/start_skew.txt)
    start_mode: Literal["broadcast", "sequential", "barrier"] = "broadcast"
    broadcast_repeats: int = 3  # copies of the broadcast start (nothing acknowledges it)
    broadcast_spacing: float = 0.0  # s between two copies: back to back (a radio copy takes 1 ms of its own)
    #: (link URI, broadcast URI) of simulated drones whose swarm has a broadcast port (sim.server.SimSwarm)
    broadcasts: tuple[tuple[str, str], ...] = ()
    group: int = 1  # group bit mask the swarm is put in and started with
    trajectory_id: int = 1
    unsafe_aborts: bool = False  # fly a bundle whose abort contingency is missing or not verified safe
    #: the speed and acceleration the take-off and the moves keep within (`Flight` and the fast-forward flight
    #: set the bundle's: what `compiler.phases` verifies); None: only the speeds above
    motion_limits: Limits | None = None
    #: the positioning system flown with (core.errorbudget.Positioning), None: the one the bundle was compiled for
    localisation: str | None = None
    #: fly a bundle whose margin is below that system's error budget (recorded in run.json)
    below_budget: bool = False

    def __post_init__(self) -> None:
        if not 1.0 <= self.log_rate <= 100.0:
            raise InputError(f"log_rate: expected 1..100 Hz, got {self.log_rate:g}")
        if self.on_fault not in ("land", "hover"):
            raise InputError(f"on_fault: expected 'land' or 'hover', got {self.on_fault!r}")
        if self.start_mode not in ("broadcast", "sequential", "barrier"):
            raise InputError(f"start_mode: expected 'broadcast', 'sequential' or 'barrier', got {self.start_mode!r}")
        if not (1 <= self.broadcast_repeats <= 50 and 0 <= self.broadcast_spacing <= 0.1):
            raise InputError(f"broadcast_repeats, broadcast_spacing: expected 1..50 copies 0..0.1 s apart, got "
                             f"{self.broadcast_repeats} and {self.broadcast_spacing}")
        if not 1 <= self.group <= 255 or not 0 <= self.trajectory_id <= 30:
            raise InputError(f"group, trajectory_id: expected a mask 1..255 and an id 0..30, got {self.group} and "
                             f"{self.trajectory_id}")
        if not (self.min_motion > 0 and self.start_deadline > 0 and self.close_timeout > 0):
            raise InputError("min_motion, start_deadline, close_timeout: expected positive seconds/metres, got "
                             f"{self.min_motion}, {self.start_deadline}, {self.close_timeout}")
        if not 0 <= self.reach_time <= 600:
            raise InputError(f"reach_time: expected 0..600 s, got {self.reach_time}")
        if self.localisation is not None and self.localisation not in SYSTEMS:
            raise InputError(f"localisation: expected one of {', '.join(SYSTEMS)} or None, got {self.localisation!r}")

    def climb_time(self, climb: float) -> float:
        """Seconds of a take-off climbing `climb` m (the fast-forward flight uses the same timeline)."""
        return motion_time(climb, self.takeoff_speed, self.min_motion, self.motion_limits)

    def move_time(self, reach: float) -> float:
        """Seconds of a horizontal move over `reach` m (to the start, above a landing spot or back above a pad)."""
        return motion_time(reach, self.move_speed, self.min_motion, self.motion_limits)

    def land_time(self, height: float) -> float:
        """Seconds of a landing from `height` m."""
        return max(self.min_motion, height / self.land_speed)

    def start_skew_bound(self, uris: Sequence[str]) -> float:
        """The start skew (s) to budget for drones on `uris`: a broadcast's (`broadcast.skew_bound`) when one
        broadcast reaches them all, else the largest measured with one packet per link (UNICAST_SKEW)."""
        if self.start_mode == "broadcast":
            reach = broadcast.plan(uris, dict(self.broadcasts))
            if not reach.unicast and len(reach.channels) <= 1:
                return broadcast.skew_bound(self.broadcast_repeats, self.broadcast_spacing)
        return UNICAST_SKEW

    @property
    def log_period_ms(self) -> int:
        """The log period in the firmware's 10 ms steps."""
        return int(max(1, round(100.0 / self.log_rate)) * 10)
