"""Motion capture: rigid bodies streamed to their Crazyflies as external position, and the checks that need it.

A `MocapSource` delivers frames, {body name: (position (3,) m, quaternion qx, qy, qz, qw or None)}: the
`motioncapture` library (Vicon, OptiTrack, Qualisys, VRPN, its mock; the one Crazyswarm2 uses, an optional extra)
through `open_source`, or the simulator's `sim.mocap.SimMocap`. A `MocapStream` reads frames in one daemon thread
and sends each drone's body to it through cflib (`send_extpos`, or `send_extpose` with `pose`) at the frame rate,
from the moment its link connects until the stream stops (after the motors are off). Bodies are matched to drones
by name or by the nearest body to where each drone should sit (`match_bodies`). The checks: every body seen at
the preflight, where the plan expects it, and the drone's estimate within `agree` m of it; in flight a body not
seen for more than `lost_after` s (default 0.25 s: 25 frames at 100 Hz, while the estimate runs on the IMU alone
and drifts by centimetres) fails its drone, which lands everyone.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from uploader.protocol import DroneLink

logger = logging.getLogger(__name__)

#: One rigid body in a frame: position (3,) m and orientation quaternion (qx, qy, qz, qw), or None if not tracked.
Pose = tuple[np.ndarray, np.ndarray | None]
#: The motion-capture systems the `motioncapture` library connects to (TYPE of --mocap TYPE[:HOST]).
LIBRARY_TYPES = ("vicon", "optitrack", "optitrack_closed_source", "qualisys", "nokov", "vrpn", "motionanalysis",
                 "fzmotion", "mock")
LOST_AFTER = 0.25  # s a flying drone's body may go unseen
AGREE = 0.05  # m, largest distance between a drone's estimate and its body at the preflight
FIRST_FRAME = 3.0  # s to wait for the first frame


class MocapSource(Protocol):
    """A motion-capture system: frames at `rate` Hz; `wait_frame` blocks until the next one."""

    rate: float

    def wait_frame(self) -> Mapping[str, Pose]: ...

    def close(self) -> None: ...


class LibrarySource:
    """The `motioncapture` library's connection to a system; `config` as the library takes it (hostname, …)."""

    def __init__(self, kind: str, config: Mapping[str, str], rate: float = 100.0) -> None:
        try:
            import motioncapture
        except ImportError as exc:
            raise ImportError("motion capture needs the motioncapture library: pip install 'mapfly[mocap]'") from exc
        self.rate = rate
        self._mc: Any = motioncapture.connect(kind, dict(config))

    def wait_frame(self) -> dict[str, Pose]:
        self._mc.waitForNextFrame()  # releases the GIL while it waits
        out: dict[str, Pose] = {}
        for name, body in self._mc.rigidBodies.items():
            q = body.rotation
            out[str(name)] = (np.array(body.position, dtype=float), np.array([q.x, q.y, q.z, q.w], dtype=float))
        return out

    def close(self) -> None:
        self._mc = None


def parse_spec(text: str) -> tuple[str, str | None]:
    """--mocap TYPE[:HOST] → (type, host or None); ValueError names the types."""
    kind, _, host = text.partition(":")
    kind = kind.strip().lower()
    if kind not in (*LIBRARY_TYPES, "sim"):
        raise ValueError(f"unknown motion-capture type {kind!r}; choose from {', '.join((*LIBRARY_TYPES, 'sim'))}")
    return kind, host.strip() or None


def mock_config(bodies: Mapping[str, np.ndarray], rate: float = 100.0) -> dict[str, str]:
    """The motioncapture mock's configuration: fixed rigid bodies at `bodies` (name → position), level."""
    text = ";".join(f"{name}({p[0]:.4f},{p[1]:.4f},{p[2]:.4f},1,0,0,0)" for name, p in bodies.items())
    return {"rigid_bodies": text, "frequency": str(round(rate))}


def match_bodies(drones: Sequence[str], expected: np.ndarray, frame: Mapping[str, Pose],
                 names: Mapping[str, Sequence[str]], tolerance: float) -> tuple[dict[str, str], dict[str, str]]:
    """Each drone's rigid body: the first of its `names` (e.g. its robot name, its own name) that the frame has,
    else the nearest body to where it should sit (`expected` (n, 3), horizontally) that no other drone claims,
    within `tolerance` m. Returns (drone → body, drone → why none)."""
    out: dict[str, str] = {}
    for d in drones:
        found = next((b for b in names.get(d, ()) if b in frame), None)
        if found is not None:
            out[d] = found
    why: dict[str, str] = {}
    free = [b for b in frame if b not in out.values()]
    for i, d in enumerate(drones):
        if d in out:
            continue
        if not free:
            why[d] = f"no rigid body named {_named(names.get(d, ()), d)} and none left to match by position"
            continue
        pos = np.array([frame[b][0][:2] for b in free])
        dist = np.linalg.norm(pos - expected[i, :2], axis=1)
        nearest = int(np.argmin(dist))
        if dist[nearest] > tolerance:
            why[d] = (f"no rigid body named {_named(names.get(d, ()), d)}, and the nearest unnamed one "
                      f"({free[nearest]}) is {dist[nearest]:.2f} m from where it should sit "
                      f"(tolerance {tolerance:g} m)")
            continue
        out[d] = free.pop(nearest)
    claimed = list(out.values())
    for d, b in out.items():
        if claimed.count(b) > 1:
            why[d] = f"rigid body {b} matched to more than one drone"
    return {d: b for d, b in out.items() if d not in why}, why


def _named(names: Sequence[str], drone: str) -> str:
    """'cf1' or '1': the names a drone's body was looked for under."""
    return " or ".join(repr(n) for n in (names or [drone]))


@dataclass
class _Track:
    """One drone's body and what was sent to it."""

    body: str
    link: DroneLink | None = None
    seen: float = -np.inf  # monotonic s of the last frame that had the body
    position: np.ndarray | None = None
    sent: int = 0
    first_sent: float | None = None
    last_sent: float | None = None
    largest_gap: float = 0.0  # s between two sends


class MocapStream:
    """Frames from `source` streamed to the attached drones as external position, in one daemon thread."""

    def __init__(self, source: MocapSource, *, names: Mapping[str, Sequence[str]] | None = None, pose: bool = False,
                 lost_after: float = LOST_AFTER, agree: float = AGREE, untracked: Sequence[str] = ()) -> None:
        if not (lost_after > 0 and agree > 0):
            raise ValueError("lost_after and agree must be positive")
        self.source, self.pose, self.lost_after, self.agree = source, pose, lost_after, agree
        self.names = {d: list(v) for d, v in (names or {}).items()}  # drone → rigid body names to look for
        self.untracked = frozenset(untracked)  # drones motion capture does not track (they position themselves)
        self._tracks: dict[str, _Track] = {}
        self._frame: Mapping[str, Pose] = {}
        self._frame_time = -np.inf
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._first = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: str | None = None

    # life -----------------------------------------------------------------------------------------------------------
    def start(self) -> None:
        """Start reading frames (idempotent)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="mapfly-mocap", daemon=True)
            self._thread.start()

    def first_frame(self, timeout: float = FIRST_FRAME) -> Mapping[str, Pose]:
        """The first frame, waiting at most `timeout` s; empty if none came."""
        self.start()
        self._first.wait(timeout)
        with self._lock:
            return dict(self._frame)

    def stop(self, timeout: float = 1.0) -> None:
        """Stop streaming (the thread ends after the frame it waits for, at most `timeout` s is waited)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        try:
            self.source.close()
        except Exception:
            logger.exception("closing the motion capture failed")

    def match(self, drones: Sequence[str], expected: np.ndarray, tolerance: float) -> dict[str, str]:
        """Wait for the first frame, match a body to every drone (`match_bodies`, names from `names` then the
        drone's own) and assign them; returns why each drone without a body has none (empty: all matched)."""
        tracked = [i for i, d in enumerate(drones) if d not in self.untracked]
        if not tracked:
            return {}
        drones = [drones[i] for i in tracked]
        frame = self.first_frame()
        if not frame:
            return {d: "no frame from the motion capture within "
                       f"{FIRST_FRAME:g} s{f' ({self.error})' if self.error else ''}" for d in drones}
        names = {d: [*self.names.get(d, ()), d] for d in drones}
        bodies, why = match_bodies(drones, np.asarray(expected, float)[tracked], frame, names, tolerance)
        self.assign(bodies)
        return why

    @property
    def bodies(self) -> dict[str, str]:
        """Drone name → its rigid body's name, as matched."""
        with self._lock:
            return {name: t.body for name, t in self._tracks.items()}

    def assign(self, bodies: Mapping[str, str]) -> None:
        """Drone name → rigid body name."""
        with self._lock:
            for name, body in bodies.items():
                self._tracks[name] = _Track(body)

    def attach(self, name: str, link: DroneLink) -> None:
        """Start sending the drone's body to `link` (right after it connects)."""
        with self._lock:
            if name in self._tracks:
                self._tracks[name].link = link

    # reading --------------------------------------------------------------------------------------------------------
    def position(self, name: str) -> np.ndarray | None:
        """The drone's body position in the latest frame that had it, or None."""
        with self._lock:
            track = self._tracks.get(name)
            return None if track is None or track.position is None else track.position.copy()

    def unseen_for(self, name: str) -> float:
        """Seconds since a frame last had the drone's body (infinite if never)."""
        with self._lock:
            track = self._tracks.get(name)
            return np.inf if track is None else time.monotonic() - track.seen

    def stats(self) -> dict[str, dict[str, float]]:
        """Per drone: packets sent, their rate (Hz) and the largest gap between two (s)."""
        with self._lock:
            out = {}
            for name, t in self._tracks.items():
                span = (t.last_sent - t.first_sent) if t.first_sent is not None and t.last_sent is not None else 0.0
                out[name] = {"sent": t.sent, "rate_hz": (t.sent - 1) / span if span > 0 else 0.0,
                             "largest_gap_s": t.largest_gap}
            return out

    # checks ---------------------------------------------------------------------------------------------------------
    def rest_problem(self, name: str, pad: np.ndarray, tolerance: float) -> str | None:
        """Why the drone may not fly by its body before take-off: not seen, or not on its pad (horizontally)."""
        if name in self.untracked:
            return None
        if self.error is not None:
            return f"motion capture failed: {self.error}"
        unseen = self.unseen_for(name)
        body = self._tracks[name].body if name in self._tracks else name
        if unseen > self.lost_after:
            return (f"motion capture does not see its rigid body {body}" if not np.isfinite(unseen) else
                    f"motion capture has not seen its rigid body {body} for {unseen:.2f} s")
        pos = self.position(name)
        assert pos is not None
        off = float(np.linalg.norm(pos[:2] - np.asarray(pad[:2], float)))
        if off > tolerance:
            return (f"its rigid body {body} is at ({pos[0]:.2f}, {pos[1]:.2f}, {pos[2]:.2f}), {off:.2f} m from where "
                    f"the plan expects it ({pad[0]:.2f}, {pad[1]:.2f}, ·), tolerance {tolerance:g} m")
        return None

    def agree_problem(self, name: str, estimate: np.ndarray) -> str | None:
        """Why the drone's estimate is not its body's position (a body swapped with another drone's, a drone that
        does not fuse external position)."""
        if name in self.untracked:
            return None
        pos = self.position(name)
        if pos is None:
            return "motion capture does not see its rigid body"
        off = float(np.linalg.norm(np.asarray(estimate[:3], float) - pos))
        if not off <= self.agree:
            return (f"its position estimate is {off:.2f} m from its rigid body {self._tracks[name].body} (limit "
                    f"{self.agree:g} m): wrong body, or the drone does not fuse external position")
        return None

    def flight_problem(self, name: str) -> str | None:
        """Why a flying drone counts as failed: its body unseen for longer than lost_after."""
        if name in self.untracked:
            return None
        if self.error is not None:
            return f"motion capture failed: {self.error}"
        unseen = self.unseen_for(name)
        if unseen > self.lost_after:
            return (f"motion capture lost its rigid body {self._tracks[name].body} for {unseen:.2f} s "
                    f"(limit {self.lost_after:g} s)")
        return None

    # the thread -----------------------------------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                frame = self.source.wait_frame()
            except Exception as exc:  # the system went away: every flying drone counts as lost
                logger.exception("motion capture failed")
                self.error = " ".join(str(exc).split())[:120] or type(exc).__name__
                return
            if self._stop.is_set():
                return
            now = time.monotonic()
            with self._lock:
                self._frame, self._frame_time = frame, now
                sending = []
                for name, track in self._tracks.items():
                    pose = frame.get(track.body)
                    if pose is None:
                        continue
                    track.seen, track.position = now, np.asarray(pose[0], float)
                    if track.link is not None:
                        sending.append((name, track, pose))
            self._first.set()
            for name, track, (pos, quat) in sending:
                self._send(name, track, pos, quat, now)

    def _send(self, name: str, track: _Track, pos: np.ndarray, quat: np.ndarray | None, now: float) -> None:
        link = track.link
        if link is None or link.lost is not None:
            return
        try:
            link.send_extpos(pos, quat if self.pose else None)
        except Exception:
            logger.debug("drone %s: external position not sent", name, exc_info=True)
            return
        with self._lock:
            if track.last_sent is not None:
                track.largest_gap = max(track.largest_gap, now - track.last_sent)
            track.first_sent = now if track.first_sent is None else track.first_sent
            track.last_sent = now
            track.sent += 1
