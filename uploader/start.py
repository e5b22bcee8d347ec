"""The synchronised start: start-trajectory sent to every link at T0 (`send_start`), each drone's start confirmed
(by the start instant it reports, else by its logged set-point leaving the start), and the start skew.

The start packets race cflib's threads for the GIL; `send_start` cuts Python's switch interval while they go out.
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from collections.abc import Sequence
from typing import Literal

import numpy as np

from uploader.bundlelike import DroneLike
from uploader.protocol import Commander, DroneLink
from uploader.results import SkewSource
from uploader.swarm import Drone
from uploader.timing import sleep_until

logger = logging.getLogger(__name__)

_START_SWITCH_INTERVAL = 5e-5  # s, GIL switch interval while the start packets go out
#: m: a set-point this far from the start has left it (a held go_to set-point sits on the start to float precision)
LEAVE_M = 0.01
_BARRIER_TIMEOUT = 2.0  # s, the longest wait for the start threads


def send_start(commanders: Sequence[Commander], t0: float, mode: Literal["sequential", "barrier"],
               trajectory_id: int, group: int) -> list[float]:
    """Send start-trajectory (time scale 1, addressed to `group`) on every link at PC monotonic time `t0`:
    back to back from this thread ("sequential") or from one thread per link released together ("barrier").
    Returns each link's send time. Python's GIL switch interval is cut to 50 µs meanwhile: every send releases
    the GIL, and a cflib thread that takes it would otherwise keep it for up to 5 ms."""
    interval = sys.getswitchinterval()
    sys.setswitchinterval(_START_SWITCH_INTERVAL)
    try:
        return _send_start(commanders, t0, mode, trajectory_id, group)
    finally:
        sys.setswitchinterval(interval)


def _send_start(commanders: Sequence[Commander], t0: float, mode: Literal["sequential", "barrier"],
                trajectory_id: int, group: int) -> list[float]:
    def go(hl: Commander) -> float:
        hl.start_trajectory(trajectory_id, time_scale=1.0, group_mask=group)
        return time.monotonic()

    if mode == "sequential":
        sleep_until(t0)
        return [go(hl) for hl in commanders]
    times = [0.0] * len(commanders)
    barrier = threading.Barrier(len(commanders))

    def run(i: int) -> None:
        barrier.wait(_BARRIER_TIMEOUT)
        sleep_until(t0)
        times[i] = go(commanders[i])

    threads = [threading.Thread(target=run, args=(i,), name=f"mapfly-start-{i}", daemon=True)
               for i in range(len(commanders))]
    for th in threads:
        th.start()
    deadline = max(t0, time.monotonic()) + _BARRIER_TIMEOUT
    for th in threads:
        th.join(max(0.0, deadline - time.monotonic()))
    return times


def confirm_deadline(d: Drone, link: DroneLink, sent: float, t0: float, deadline: float) -> float | None:
    """PC time by which the drone's start must show: `deadline` s after the send when the drone reports its start
    instant, else after its trajectory first leaves the start (None if it never does)."""
    if link.reports_start:
        return sent + deadline
    tau = leave_time(d.plan)
    if tau is None:
        logger.warning("drone %s: its trajectory never leaves its start; its start cannot be confirmed", d.name)
        return None
    return max(sent, t0) + tau + deadline


def start_problems(drones: Sequence[Drone], deadline: float) -> tuple[dict[str, str], bool]:
    """Confirm the starts that show now; the reason for every drone whose start is overdue (whose data, stamped
    by its own clock, go past its confirmation deadline without the start), and whether any start is confirmed."""
    reasons = {}
    confirmed = False
    for d in drones:
        if d.started is not None or d.confirm_by is None or d.outcome is not None or d.sent_start is None:
            continue
        link = d.link
        if link is None:
            continue
        if link.reports_start:
            instant = link.start_instant
            if instant is not None and instant != d.instant_before:
                d.started, d.start_source = instant, SkewSource.DRONE
        else:
            t_sp, sp = link.setpoint
            start = np.asarray(d.plan.start[:3], float)
            if t_sp > d.sent_start and np.linalg.norm(sp - start) >= LEAVE_M:
                d.started, d.start_source = t_sp - tau_of(d.plan, sp), SkewSource.SETPOINT
        confirmed = confirmed or d.started is not None
        if d.started is None and _heard_until(link) > d.confirm_by:  # by the drone's clock: its data may lag
            reasons[d.name] = (f"start lost: no trajectory start reported within {deadline:g} s of the start command"
                               if link.reports_start else
                               f"start lost: its set-point still held the start {deadline:g} s after its "
                               "trajectory leaves it")
    return reasons, confirmed


def skew(drones: Sequence[Drone], source: SkewSource | None) -> tuple[float, SkewSource] | None:
    """The start skew (ms) and its source: from the drones' own start instants once all are known, else from the
    send times while nothing better was measured (`source` is the one measured so far; None: keep it)."""
    if all(d.started is not None for d in drones):
        instants = [float(d.started) for d in drones if d.started is not None]
        sources = {d.start_source for d in drones}
        return 1e3 * float(np.ptp(instants)), (SkewSource.DRONE if sources == {SkewSource.DRONE}
                                               else SkewSource.SETPOINT)
    if source is None:
        sent = [float(d.sent_start) for d in drones if d.sent_start is not None]
        return 1e3 * float(np.ptp(sent)), SkewSource.SEND
    return None


def leave_time(plan: DroneLike, dt: float = 0.01) -> float | None:
    """First time (s, to dt) the drone's trajectory is LEAVE_M from its start, or None if it never is."""
    traj = plan.trajectory
    end = float(traj.duration)
    ts = np.arange(0.0, end + dt, dt)
    pos = np.asarray(traj.eval(ts))[..., :3].reshape(-1, 3)
    away = np.flatnonzero(np.linalg.norm(pos - np.asarray(plan.start[:3], float), axis=1) >= LEAVE_M)
    return float(ts[away[0]]) if len(away) else None


def tau_of(plan: DroneLike, setpoint: np.ndarray, dt: float = 5e-4) -> float:
    """The trajectory time (s) at which the plan is nearest `setpoint`, searched from its start to a second after
    it leaves the start: how far into its trajectory a drone with that set-point is."""
    lead = leave_time(plan) or 0.0
    ts = np.arange(0.0, lead + 1.0, dt)
    pos = np.asarray(plan.trajectory.eval(ts))[..., :3].reshape(-1, 3)
    return float(ts[int(np.argmin(np.linalg.norm(pos - setpoint, axis=1)))])


def _heard_until(link: DroneLink) -> float:
    """PC time of the drone's latest set-point sample (where the start instant comes), else of its latest state
    sample: how far its own clock has been heard from."""
    t_sp = link.setpoint[0]
    return t_sp if np.isfinite(t_sp) else link.state[0]
