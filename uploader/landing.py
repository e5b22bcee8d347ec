"""The end of a flight: the moves to the landing spots (after the trajectories) or back above the pads (before
them), the landing confirmed drone by drone, and the operator's emergency stop. `go` never cuts a motor in the air
by itself: a drone is stopped only once confirmed on the floor, or by the emergency stop (uploader.interrupts)."""

from __future__ import annotations

import itertools
import logging
import time
from collections.abc import Sequence

import numpy as np

from uploader import geofence, landnow
from uploader.endings import LANDED_Z, Down, Ending
from uploader.options import FlightOptions
from uploader.stages import BACK_ABOVE_PADS, LANDING, TO_LANDING_SPOTS, Progress
from uploader.start import LEAVE_M
from uploader.swarm import WATCH_PERIOD, Drone, Swarm, height, position, stop
from uploader.watchdog import Watchdog

logger = logging.getLogger(__name__)

_RETRY_PERIOD = 0.5  # s between two land commands to a drone not heard from


class Landing:
    """How a flight's drones come down: over `swarm`'s links, with `options`' timing, noting its stages in
    `progress`, watching `fence` meanwhile, and telling the `watchdog` (if any) what it would have to land."""

    def __init__(self, swarm: Swarm, options: FlightOptions, progress: Progress, fence: geofence.Fence,
                 watchdog: Watchdog | None) -> None:
        self.swarm = swarm
        self.options = options
        self.progress = progress
        self.fence = fence
        self.watchdog = watchdog

    def to_landing_spots(self, landings: np.ndarray) -> float | None:
        """After the trajectories, send the drones whose landing spot (n, 3) is not below their goal to above it,
        at their goal height, all together (the stage the preflight checked); returns the PC time they rest there
        (None: no drone moves)."""
        drones = self.swarm.drones
        moves = [(d, spot) for d, spot in zip(drones, landings, strict=True)
                 if d.outcome is None and not np.allclose(spot[:2], np.asarray(d.plan.goal[:2], float))]
        if not moves:
            return None
        reach = max(float(np.linalg.norm(spot[:2] - np.asarray(d.plan.goal[:2], float))) for d, spot in moves)
        t_move = self.options.move_time(reach)
        goals = np.array([np.asarray(d.plan.goal[:3], float) for d in drones])
        over = goals.copy()
        for d, spot in moves:
            over[drones.index(d), :2] = spot[:2]
        self.progress.enter(geofence.PhasePlan(TO_LANDING_SPOTS, goals, over))
        if self.watchdog is not None:  # should this process die now: straight down once above the spots
            self.watchdog.landing(time.monotonic() + t_move + self.options.settle,
                                  self.options.land_time(float(goals[:, 2].max())))
        for d, spot in moves:
            self.swarm.link(d).hl.go_to(float(spot[0]), float(spot[1]), float(d.plan.goal[2]), 0.0, t_move,
                                        group_mask=0)
            self.swarm.observer.status(d.name, "moving above its landing spot")
        return time.monotonic() + t_move + self.options.settle

    def to_landing_spots_end(self, landings: np.ndarray) -> float:
        """PC time the moves to the landing spots end (with the settle after them), as begun in `progress`."""
        reach = max((float(np.linalg.norm(spot[:2] - np.asarray(d.plan.goal[:2], float)))
                     for d, spot in zip(self.swarm.drones, landings, strict=True)), default=0.0)
        return self.progress.began[TO_LANDING_SPOTS] + self.options.move_time(reach) + self.options.settle

    def above_pads(self, sat_on: np.ndarray | None) -> None:
        """Before the trajectories, fly every drone back above where it sat (`sat_on` (n, 3); None: unknown, stay),
        at its height, all together: the checked move to start walked backwards, so the landing is the checked
        climb reversed."""
        if sat_on is None:
            return
        targets = []
        for d, pad in zip(self.swarm.drones, sat_on, strict=True):
            if d.link is not None and d.link.lost is None:
                x, y, z = (float(v) for v in position(d.link))
                targets.append((d, float(pad[0]), float(pad[1]), z, float(np.hypot(pad[0] - x, pad[1] - y))))
        reach = max((t[4] for t in targets), default=0.0)
        if reach < LEAVE_M:
            return
        t_move = self.options.move_time(reach)
        self.progress.enter(geofence.PhasePlan(BACK_ABOVE_PADS))
        for d, x, y, z, _ in targets:
            try:
                self.swarm.link(d).hl.go_to(x, y, z, 0.0, t_move, group_mask=0)
            except Exception:
                logger.exception("drone %s: go_to above its pad failed", d.name)
            self.swarm.observer.status(d.name, "moving back above its pad")
        self.pause_fenced(t_move + self.options.settle)

    def bring_down(self, drones: Sequence[Drone]) -> None:
        """Land the drones and confirm each down: a fresh estimate below LANDED_Z after its landing, and only then
        its motors are stopped, on the floor. One still up gets land again (a lost packet being the likely
        cause): once more while it is heard from, and for reach_time s while it is not (its trajectory runs on
        board without the link). Never cuts a motor in the air; each drone ends `landed` or `not confirmed down`."""
        pending = [d for d in drones if d.link is not None and d.ending is None]
        above = self.swarm.positions()
        self.progress.enter(geofence.PhasePlan(LANDING, above, np.column_stack([above[:, :2],
                                                                                 np.zeros(len(above))])))
        if self.watchdog is not None:
            tops = above[np.isfinite(above[:, 2]), 2]
            self.watchdog.landing(time.monotonic(), self.options.land_time(float(tops.max()) if len(tops) else 1.0))
        give_up = time.monotonic() + self.options.reach_time
        for attempt in itertools.count():
            t_land = self.send_land(pending)
            self.pause_fenced(t_land + self.options.settle if attempt < 2 else _RETRY_PERIOD)
            self.swarm.await_data(pending, time.monotonic())  # late data would show a landed drone still up
            for d in pending:
                if self.confirmed_down(d):
                    stop(d)  # on the floor: the firmware idles after a landing; this makes sure
                    d.ending = Ending(Down.LANDED, *self.last_seen(d))
            pending = [d for d in pending if d.ending is None]
            if attempt >= 1:  # a drone heard from that did not land after two land commands will not
                pending = [d for d in pending if not self.swarm.heard(d)]
            if not pending or (attempt >= 1 and time.monotonic() > give_up):
                break
        for d in drones:
            if d.link is not None and d.ending is None:
                d.ending = Ending(Down.NOT_DOWN, *self.last_seen(d))
                logger.warning("drone %s: %s", d.name, d.ending)

    def send_land(self, drones: Sequence[Drone]) -> float:
        """Send land to the connected drones among `drones` (over a fresh link driver to one whose link was lost);
        returns the landing duration used. A send that fails is logged: the next attempt sends again."""
        targets = [d for d in drones if d.link is not None]
        heights = [height(d.link) for d in targets if d.link is not None]
        top = max([h for h in heights if np.isfinite(h)], default=1.0)
        t_land = self.options.land_time(top)
        for d in targets:
            if d.link is None:
                continue
            try:
                if d.link.lost is None:
                    d.link.hl.land(0.0, t_land, group_mask=0, yaw=0.0)
                else:
                    why = landnow.land_now([d.uri], t_land)[d.uri]
                    if why is not None:
                        logger.warning("drone %s: land over a fresh link failed: %s", d.name, why)
            except Exception:  # cflib raises bare Exception on a dead link; the next attempt sends again
                logger.exception("drone %s: land failed", d.name)
            self.swarm.observer.status(d.name, "landing")
        return t_land

    def emergency_stop(self) -> None:
        """The operator's emergency stop: cut every motor now; a drone not yet confirmed down was stopped in the
        air (at its last height)."""
        logger.warning("second Ctrl-C: emergency stop, every motor cut")
        for d in self.swarm.drones:
            if d.link is None:
                continue
            z, t = self.last_seen(d)
            down = self.confirmed_down(d)
            stop(d)
            if d.ending is None:
                d.ending = Ending(Down.LANDED if down else Down.STOPPED if self.swarm.heard(d) else Down.NOT_DOWN,
                                  z, t)

    def breaches(self) -> dict[str, str]:
        """Why each drone breaches the geofence in the phase flown now (uploader.geofence)."""
        found = geofence.breaches(self.swarm.positions(), self.fence, self.progress.plan)
        return {self.swarm.drones[i].name: why for i, why in found.items()}

    def pause_fenced(self, seconds: float) -> None:
        """Wait while the drones come down, watching the geofence: a breach cannot abort the landing it happens
        in, so it is a warning and part of the drone's reason (once per drone)."""
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            found = self.breaches()
            for d in self.swarm.drones:
                why = found.get(d.name)
                if why is not None and "geofence" not in (d.reason or ""):
                    logger.warning("drone %s: %s", d.name, why)
                    d.reason = "; ".join(r for r in (d.reason, why) if r)
            time.sleep(min(WATCH_PERIOD, left))

    def confirmed_down(self, d: Drone) -> bool:
        """Whether the drone is heard from with its estimate below LANDED_Z."""
        return d.link is not None and self.swarm.heard(d) and height(d.link) < LANDED_Z

    def last_seen(self, d: Drone) -> tuple[float, float | None]:
        """The drone's last known height (m) and when it was seen (s since the planned synchronised start)."""
        if d.link is None:
            return float("nan"), None
        t, state = d.link.state
        t0 = self.progress.t0
        return float(state[2]), (t - t0 if t0 is not None and np.isfinite(t) else None)
