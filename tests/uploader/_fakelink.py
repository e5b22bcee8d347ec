"""An in-memory swarm behind `uploader.protocol.DroneLink`, so the flight's sequencing and abort paths run in
milliseconds: each fake drone flies its commands exactly (rest-to-rest straight moves, its uploaded trajectory),
records every command with the time and its height, and can be told to lose its start, report no start
instant, start late, deliver its data late, or raise from a command."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from compiler.pads import bundle_pads
from core.model import Scene
from core.trajectory import Trajectory
from uploader.errors import LinkError
from uploader.flight import FlightOptions

#: Options that make a fake flight last well under a second.
FAST = FlightOptions(min_motion=0.05, settle=0.05, reset_estimator=False, takeoff_speed=100.0, move_speed=100.0,
                     land_speed=100.0, timeout=0.5, connect_timeout=0.5, log_rate=100.0)


def rest_to_rest(p0: Sequence[float], p1: Sequence[float], duration: float) -> Trajectory:
    """One degree-7 piece from p0 to p1 in `duration` s, at rest at both ends (the firmware's take-off profile)."""
    shape = np.array([0.0, 0.0, 0.0, 0.0, 35.0, -84.0, 70.0, -20.0]) / duration ** np.arange(8)
    coeffs = np.zeros((1, 4, 8))
    a, b = np.asarray(p0, float), np.asarray(p1, float)
    coeffs[0, :3, 0] = a
    coeffs[0, :3] += (b - a)[:, None] * shape
    return Trajectory(coeffs, np.array([duration]))


@dataclass(frozen=True)
class FakePlan:
    """A bundle drone for the fake (uploader.flight.DroneLike)."""

    name: str
    start: np.ndarray
    trajectory: Trajectory
    format: str = "poly4d"
    body_radii: np.ndarray = field(default_factory=lambda: np.array([0.12, 0.12, 0.3]))
    obstacle_radius: float = 0.15

    @property
    def goal(self) -> np.ndarray:
        return self.trajectory.eval(np.array([self.trajectory.duration]))[0, :3]

    @property
    def data(self) -> bytes:
        return self.trajectory.poly4d_bytes()

    @property
    def n_pieces(self) -> int:
        return self.trajectory.n_pieces


@dataclass(frozen=True)
class FakeBundle:
    """A bundle for the fake (uploader.flight.BundleLike): every drone moves `move` m along x in `duration` s."""

    drones: tuple[FakePlan, ...]
    duration: float
    scene: Scene | None = None
    margin: float = 0.0  # m the take-off and landing keep beyond every envelope (a bundle's margins.margin)

    @classmethod
    def line(cls, n: int, move: float = 0.2, duration: float = 0.3, height: float = 0.5) -> FakeBundle:
        starts = np.column_stack([0.6 * np.arange(n), np.zeros(n), np.full(n, height)])
        return cls.moves(starts, starts + np.array([move, 0.0, 0.0]), duration)

    @classmethod
    def moves(cls, starts: np.ndarray, goals: np.ndarray, duration: float = 0.3, scene: Scene | None = None,
              margin: float = 0.0) -> FakeBundle:
        """Drone i flies straight from starts[i] to goals[i] in `duration` s."""
        plans = [FakePlan(str(i + 1), np.asarray(a, float), rest_to_rest(a, b, duration))
                 for i, (a, b) in enumerate(zip(starts, goals, strict=True))]
        return cls(tuple(plans), duration, scene, margin)


@dataclass
class FakeDrone:
    """One fake drone: where it is, what it was told (`events`: (time, command, height then)), its faults."""

    position: np.ndarray
    lose_start: bool = False
    reports_start: bool = True
    start_delay: float = 0.0  # s between receiving the start and starting
    data_lag: float = 0.0  # s its data take to reach the PC (a loaded simulator's lag); commands act on arrival
    raise_on: dict[str, BaseException] = field(default_factory=dict)  # command name → exception it raises
    deaf_to: frozenset[str] = frozenset()  # commands it records but never executes (their packets lost)
    events: list[tuple[float, str, float]] = field(default_factory=list)
    memory: bytearray = field(default_factory=lambda: bytearray(4096))
    params: dict[str, float] = field(default_factory=dict)  # parameters set, as the drone holds them
    ignores: frozenset[str] = frozenset()  # parameters it echoes but does not keep (a firmware that resets them)
    closed_at: float | None = None
    started_at: float | None = None
    motors_on: bool = False
    _motion: Callable[[float], np.ndarray] | None = None
    _n_pieces: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def at(self, t: float) -> np.ndarray:
        with self._lock:
            return self.position.copy() if self._motion is None else self._motion(t)

    def height(self) -> float:
        return float(self.at(time.monotonic())[2])

    def command(self, name: str) -> None:
        """Record a command; raise the exception the test asked for; refuse it after close."""
        now = time.monotonic()
        self.events.append((now, name, float(self.at(now)[2])))
        if self.closed_at is not None:
            raise LinkError("fake", f"{name} after the link was closed")
        if name in self.raise_on:
            raise self.raise_on[name]

    def move(self, target: np.ndarray, duration: float) -> None:
        t0 = time.monotonic()
        p0 = self.at(t0)
        piece = rest_to_rest(p0, target, max(duration, 1e-3))
        with self._lock:
            self._motion = lambda t: piece.eval(np.array([min(max(t - t0, 0.0), piece.duration)]))[0, :3]

    def fly_trajectory(self) -> None:
        traj = Trajectory.from_poly4d_bytes(bytes(self.memory[: 132 * self._n_pieces]), self._n_pieces)
        t0 = time.monotonic() + self.start_delay
        self.started_at = t0
        with self._lock:
            self._motion = lambda t: traj.eval(np.array([min(max(t - t0, 0.0), traj.duration)]))[0, :3]

    def halt(self) -> None:
        """Motors off: the drone drops to the floor where it is."""
        now = time.monotonic()
        p = self.at(now)
        p[2] = 0.0
        with self._lock:
            self._motion, self.position, self.motors_on = None, p, False


class FakeCommander:
    """The high-level commander of a fake drone (uploader.protocol.Commander)."""

    def __init__(self, drone: FakeDrone) -> None:
        self._d = drone

    def takeoff(self, absolute_height_m: float, duration_s: float, group_mask: int = 0, yaw: float | None = 0.0
                ) -> None:
        self._d.command("takeoff")
        self._d.motors_on = True
        p = self._d.at(time.monotonic())
        self._d.move(np.array([p[0], p[1], absolute_height_m]), duration_s)

    def land(self, absolute_height_m: float, duration_s: float, group_mask: int = 0, yaw: float | None = 0.0
             ) -> None:
        self._d.command("land")
        if "land" in self._d.deaf_to:
            return
        p = self._d.at(time.monotonic())
        self._d.move(np.array([p[0], p[1], absolute_height_m]), duration_s)

    def go_to(self, x: float, y: float, z: float, yaw: float, duration_s: float, relative: bool = False,
              linear: bool = False, group_mask: int = 0) -> None:
        self._d.command("go_to")
        self._d.move(np.array([x, y, z]), duration_s)

    def stop(self, group_mask: int = 0) -> None:
        self._d.command("stop")
        self._d.halt()

    def start_trajectory(self, trajectory_id: int, time_scale: float = 1.0, relative: bool = False,
                         reversed: bool = False, group_mask: int = 0) -> None:
        self._d.command("start_trajectory")
        if not self._d.lose_start:
            self._d.fly_trajectory()

    def define_trajectory(self, trajectory_id: int, offset: int, n_pieces: int, type: int = 0) -> None:
        self._d.command("define_trajectory")
        self._d._n_pieces = n_pieces

    def set_group_mask(self, group_mask: int = 0) -> None:
        self._d.command("set_group_mask")


class FakeLink:
    """uploader.protocol.DroneLink over a FakeDrone."""

    def __init__(self, uri: str, timeout: float, drone: FakeDrone) -> None:
        self.uri, self.timeout, self._d = uri, timeout, drone
        self._hl = FakeCommander(drone)

    def connect(self) -> None:
        self._d.command("connect")

    def close(self, stop_motors: bool = True) -> None:
        self._d.command("close")
        self._d.closed_at = time.monotonic()
        if stop_motors:
            self._d.halt()  # cflib's close sends a zero set-point: motors off

    @property
    def lost(self) -> str | None:
        return None

    def has_param(self, name: str) -> bool:
        return True

    def set_param(self, name: str, value: float) -> None:
        self._d.command(f"param {name}")
        if name not in self._d.ignores:
            self._d.params[name] = value

    @property
    def trajectory_memory_size(self) -> int:
        return len(self._d.memory)

    def write_trajectory(self, data: bytes, progress: Callable[[int], None] | None = None) -> None:
        self._d.command("write")
        self._d.memory[: len(data)] = data

    def read_trajectory(self, length: int) -> bytes:
        return bytes(self._d.memory[:length])

    def start_logging(self, period_ms: int) -> None:
        pass

    def set_sink(self, sink: object) -> None:
        pass

    @property
    def state(self) -> tuple[float, np.ndarray]:
        seen = time.monotonic() - self._d.data_lag
        return seen, np.concatenate([self._d.at(seen), np.zeros(3)])

    @property
    def setpoint(self) -> tuple[float, np.ndarray]:
        seen = time.monotonic() - self._d.data_lag
        return seen, self._d.at(seen)

    @property
    def reports_start(self) -> bool:
        return self._d.reports_start

    @property
    def start_instant(self) -> float | None:
        started, lag = self._d.started_at, self._d.data_lag
        if not self._d.reports_start or (lag and started is not None and started > time.monotonic() - lag):
            return None  # (a late report comes with its late data)
        return started

    @property
    def health(self) -> np.ndarray:
        return np.tile([1e-4, 1e-4, 1e-4, 4.1], (10, 1))

    @property
    def silent_for(self) -> float:
        return 0.0

    def send_extpos(self, position: np.ndarray, quaternion: np.ndarray | None = None) -> None:
        if self._d.closed_at is not None:
            raise LinkError("fake", "extpos after the link was closed")

    def param(self, name: str) -> str:
        return "0"

    def read_param(self, name: str) -> str:
        return str(self._d.params.get(name, 0.0))

    def param_problem(self, name: str, value: float) -> str | None:
        return None

    @property
    def hl(self) -> FakeCommander:
        return self._hl


class FakeSwarm:
    """Fake drones on a bundle's pads (`compiler.pads`); `factory` makes their links, `uris` name them."""

    def __init__(self, bundle: FakeBundle) -> None:
        self.drones = [FakeDrone(pad.copy()) for pad in bundle_pads(bundle).pads]
        self.uris = [f"fake://{i}" for i in range(len(self.drones))]

    def factory(self, uri: str, timeout: float) -> FakeLink:
        return FakeLink(uri, timeout, self.drones[self.uris.index(uri)])

    def commands(self, i: int) -> list[str]:
        return [name for _, name, _ in self.drones[i].events]
