"""The CRTP-over-UDP server: n simulated Crazyflies, one UDP port each, answering the real cflib in real time.

`SimSwarm` is a context manager; it runs two daemon threads, one receiving and answering datagrams for every
drone (selectors), one stepping the simulation at wall-clock pace and streaming log blocks. Simulation time
(log timestamps, fault times) is seconds since `start()`. One more port, `broadcast_uri`, is the radio channel's
broadcast address: a datagram sent there reaches every drone at once (each may lose it, as a radio packet) and
is never answered, as a Crazyradio broadcast (no acknowledgement) is not.
"""

from __future__ import annotations

import logging
import selectors
import socket
import struct
import sys
import threading
import time
from dataclasses import dataclass
from types import TracebackType

import numpy as np

from core.errors import InputError
from sim import commands
from sim.crtp import Packet, Port
from sim.faults import Faults
from sim.localisation import DEFAULT_LOCALISATION, Localisation
from sim.logblocks import LogService
from sim.memory import MemoryService
from sim.params import CRAZYFLIE_21, Vehicle
from sim.paramservice import ParamService
from sim.planner import State
from sim.supervisor import SupervisorService
from sim.swarm import Swarm
from sim.toc import LOG_VARIABLES

logger = logging.getLogger(__name__)

DEFAULT_BASE_PORT = 19850
PROTOCOL_VERSION = 12
_LINK_SOURCE = 1
_PLATFORM_VERSION, _GET_PROTOCOL = 1, 0
_MAGIC = b"Bitcraze Crazyflie".ljust(30, b"\0")
_RPYT = struct.Struct("<fffH")
#: CRTP localization port (crtp_localization_service.c): channel 0 one position, channel 1 typed packets (EXT_POSE
#: is type 8, EXT_POSE_PACKED 9), channel 2 packed positions for several drones; packed items are addressed by id.
_EXT_POSITION, _GENERIC, _EXT_POSITION_PACKED = 0, 1, 2
_EXT_POSE, _EXT_POSE_PACKED = 8, 9
_POSITION, _POSE = struct.Struct("<fff"), struct.Struct("<fffffff")
_POSITION_ITEM, _POSE_ITEM = struct.Struct("<Bhhh"), struct.Struct("<BhhhI")  # id, mm, (compressed quaternion)
#: Linux's option for the kernel's receive time of each datagram (CLOCK_REALTIME, ns; Python names it only on some
#: versions): a packet's instant however late the receiving thread reads it. Elsewhere the read time stands in.
_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35 if sys.platform.startswith("linux") else None)
_STAMP = struct.Struct("qq")
#: s behind wall time from which a tick counts as late (`Lag.behind`); a tick is never skipped, however late
LATE = 0.02
#: s: a simulation that ran this far behind at worst is reported (its data reached the host that late, longer
#: than a radio's latency, and external positions reached its estimators in bursts)
WARN_LAG = 0.1


@dataclass(frozen=True)
class TruthLog:
    """What the drones really did, every planner tick: unix wall time (k,) s each tick stands for, true position and
    velocity (n, k, 3); the estimate's counterpart is what cflib logs as stateEstimate."""

    unix: np.ndarray
    pos: np.ndarray
    vel: np.ndarray


@dataclass(frozen=True)
class Lag:
    """How far the simulation ran behind wall time since start: the worst lag (s), the simulated seconds whose
    ticks ran more than `LATE` behind, and the simulated seconds in all. Late ticks are still computed at their
    own instants, so a lagging simulation flies what an on-time one would; its log packets reach the client
    late (latency), and the host's commands wait for the instant they were sent at."""

    worst: float
    behind: float
    simulated: float

    @property
    def matters(self) -> bool:
        """Whether the simulation ran `WARN_LAG` or more behind wall time at worst: worth a warning."""
        return self.worst >= WARN_LAG

    def describe(self) -> str:
        """One line for a warning: the worst lag and how long the simulation ran late."""
        return (f"the simulator ran up to {self.worst:.2f} s behind real time ({self.behind:.1f} s of "
                f"{self.simulated:.1f} s more than {1e3 * LATE:.0f} ms behind; a busy machine): the drones flew "
                "on their own clocks, their data reached the host that late")

    def to_json(self) -> dict[str, float | bool]:
        """For run.json ("sim_lag"): worst_s, behind_s, simulated_s and lagged (`matters`)."""
        return {"worst_s": round(self.worst, 4), "behind_s": round(self.behind, 3),
                "simulated_s": round(self.simulated, 3), "lagged": self.matters}


@dataclass(frozen=True)
class Snapshot:
    """The swarm at one instant: time (s), true and estimated position (n, 3) m, motors, planner states."""

    t: float
    pos: np.ndarray
    vel: np.ndarray
    est_pos: np.ndarray
    setpoint: np.ndarray
    motors_on: np.ndarray
    states: tuple[State, ...]


class _Drone:
    """The CRTP services of one drone and the address of the client that talks to it."""

    def __init__(self, swarm: Swarm, index: int, sock: socket.socket) -> None:
        self.index = index
        self.sock = sock
        self.client: tuple[str, int] | None = None
        self.params = ParamService(swarm, index)
        self.logs = LogService()
        self.memory = MemoryService(swarm.memories[index])
        self.supervisor = SupervisorService(swarm, index)


def find_free_base_port(n: int, *, host: str = "127.0.0.1", low: int = 20000, high: int = 40000) -> int:
    """A random base port in [low, high) such that n consecutive UDP ports are free right now."""
    rng = np.random.default_rng()
    for _ in range(200):
        base = int(rng.integers(low, high - n))
        probes: list[socket.socket] = []
        try:
            for i in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                probes.append(s)
                s.bind((host, base + i))
        except OSError:
            continue
        finally:
            for s in probes:
                s.close()
        return base
    raise OSError(f"no {n} consecutive free UDP ports in [{low}, {high})")


class SimSwarm:
    """n simulated Crazyflies on udp://host:base_port+i, i = 0..n-1.

    Give `n` (drones in a row 0.5 m apart on the floor) or `positions` (n, 3) m. `localisation` is the
    positioning system (sim.localisation preset or name), `noise` replaces its measurement σ (m; 0 = ideal
    drones with an exact estimate), `seed` seeds every random draw, `faults` injects failures, `anchors` places
    the Loco anchors (sim.swarm.Swarm).
    """

    def __init__(
        self,
        n: int | None = None,
        *,
        positions: np.ndarray | None = None,
        base_port: int = DEFAULT_BASE_PORT,
        host: str = "127.0.0.1",
        noise: float | None = None,
        localisation: str | Localisation = DEFAULT_LOCALISATION,
        seed: int = 0,
        faults: Faults | None = None,
        vehicle: Vehicle = CRAZYFLIE_21,
        anchors: np.ndarray | None = None,
    ) -> None:
        if positions is None:
            if n is None or n < 1:
                raise InputError("n: expected ≥ 1 drones, or their positions")
            positions = np.column_stack([0.5 * np.arange(n), np.zeros(n), np.zeros(n)])
        positions = np.asarray(positions, dtype=float)
        if n is not None and n != len(positions):
            raise InputError(f"n: {n} drones but {len(positions)} positions given")
        self.faults = faults or Faults()
        self.swarm = Swarm(positions, noise=noise, localisation=localisation, seed=seed, vehicle=vehicle,
                           faults=self.faults, anchors=anchors)
        self.host = host
        self.base_port = base_port
        self.uris = [f"udp://{host}:{base_port + i}" for i in range(self.swarm.n)]
        self.broadcast_uri: str | None = None  # udp://host:port once started (a free port)
        self._broadcast: socket.socket | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._loss_rng = np.random.default_rng(seed + 1)
        self._drones: list[_Drone] = []
        self._threads: list[threading.Thread] = []
        self._t0 = 0.0
        self._started = 0.0
        self._unix_minus_monotonic = 0.0
        self._busy = 0.0
        self._worst_lag = 0.0
        self._late_ticks = 0
        self._truth: tuple[list[float], list[np.ndarray], list[np.ndarray]] = ([], [], [])
        #: per drone: when (s, the server's clock) each land command dropped by the `lose_land` fault arrived
        self.lost_lands: list[list[float]] = [[] for _ in range(self.swarm.n)]
        #: per drone: external-position packets received, wall time of the first and last, largest gap (s)
        self._external: dict[int, tuple[int, float, float, float]] = {}

    def __enter__(self) -> SimSwarm:
        self.start()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()

    def start(self) -> None:
        """Bind every drone's port and start serving; raises OSError if a port is taken."""
        try:
            for i in range(self.swarm.n):
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self._drones.append(_Drone(self.swarm, i, sock))
                sock.bind((self.host, self.base_port + i))
                sock.setblocking(False)
                if _SO_TIMESTAMPNS is not None:
                    sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
        except OSError as exc:
            port = self.base_port + len(self._drones) - 1  # the drone whose bind failed (before the list is cleared)
            self._close_sockets()
            raise OSError(f"cannot bind UDP port {port}: {exc.strerror or exc}") from exc
        self._broadcast = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._broadcast.bind((self.host, 0))
        self._broadcast.setblocking(False)
        if _SO_TIMESTAMPNS is not None:
            self._broadcast.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
        self.broadcast_uri = f"udp://{self.host}:{self._broadcast.getsockname()[1]}"
        self._t0 = self._started = time.monotonic()
        self._unix_minus_monotonic = time.time() - self._t0
        self._threads = [
            threading.Thread(target=self._receive_loop, name="sim-rx", daemon=True),
            threading.Thread(target=self._simulation_loop, name="sim-step", daemon=True),
        ]
        for thread in self._threads:
            thread.start()
        logger.info("simulating %d drones on %s..%s", self.swarm.n, self.uris[0], self.uris[-1])

    def stop(self) -> None:
        """Stop the threads and release the ports (idempotent)."""
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self._threads = []
        self._close_sockets()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until `stop()` is called or `timeout` s pass; True if stopped."""
        return self._stop.wait(timeout)

    def clock(self) -> float:
        """Wall time now on the simulation's clock (s since start): received commands are stamped with it and act
        at that simulated instant (waiting for it while the simulation runs behind)."""
        return time.monotonic() - self._t0

    @property
    def epoch(self) -> float:
        """This machine's monotonic time (s) of simulated t = 0, where every drone's clock (its log timestamps,
        ms) starts: PC time = epoch + drone time, however late the data arrive."""
        return self._t0

    def lag(self) -> Lag:
        """How far the simulation has run behind wall time since start."""
        with self._lock:
            period = self.swarm.period
            return Lag(self._worst_lag, self._late_ticks * period, self.swarm.t)

    def load(self) -> tuple[float, float, float]:
        """(simulated s, wall s, CPU s the simulation thread spent stepping and building log packets) since start:
        keeping up when the first two agree; the third over the first is its CPU per simulated second."""
        with self._lock:
            return self.swarm.t, time.monotonic() - self._started, self._busy

    def plan_starts(self) -> list[float | None]:
        """Per drone, the simulation time (s) its current plan began: when it received the last takeoff, land,
        go_to or start_trajectory that it accepted (None before the first)."""
        with self._lock:
            return [None if p.trajectory is None else p.trajectory.t_begin for p in self.swarm.planners]

    def snapshot(self) -> Snapshot:
        """A consistent copy of the swarm's state."""
        with self._lock:
            s = self.swarm
            return Snapshot(
                t=s.t,
                pos=s.dynamics.pos.copy(),
                vel=s.dynamics.vel.copy(),
                est_pos=s.est_pos.copy(),
                setpoint=s.sp_pos.copy(),
                motors_on=s.motors_on.copy(),
                states=tuple(s.states()),
            )

    def truth(self) -> TruthLog:
        """The true states recorded so far (every tick since start)."""
        with self._lock:
            unix, pos, vel = list(self._truth[0]), list(self._truth[1]), list(self._truth[2])
        if not unix:
            return TruthLog(np.zeros(0), np.zeros((self.swarm.n, 0, 3)), np.zeros((self.swarm.n, 0, 3)))
        return TruthLog(np.array(unix), np.stack(pos, axis=1), np.stack(vel, axis=1))

    def _close_sockets(self) -> None:
        for drone in self._drones:
            drone.sock.close()
        self._drones = []
        if self._broadcast is not None:
            self._broadcast.close()
            self._broadcast = None

    def _dropped(self) -> bool:
        return self.faults.packet_loss > 0 and self._loss_rng.random() < self.faults.packet_loss

    def _receive_loop(self) -> None:
        selector = selectors.DefaultSelector()
        for drone in self._drones:
            selector.register(drone.sock, selectors.EVENT_READ, drone)
        if self._broadcast is not None:
            selector.register(self._broadcast, selectors.EVENT_READ, None)
        try:
            while not self._stop.is_set():
                for key, _ in selector.select(timeout=0.05):
                    sock = key.fileobj
                    assert isinstance(sock, socket.socket)
                    try:
                        datagram, ancillary, _, address = sock.recvmsg(64, socket.CMSG_SPACE(_STAMP.size))
                    except (BlockingIOError, ConnectionError):
                        continue
                    if key.data is None:
                        self._serve_broadcast(datagram, self._arrival(ancillary))
                    else:
                        self._serve(key.data, datagram, address, self._arrival(ancillary))
        except (OSError, ValueError):
            if not self._stop.is_set():
                raise
        finally:
            selector.close()

    def _arrival(self, ancillary: list[tuple[int, int, bytes]]) -> float:
        """Simulation time a datagram arrived: the kernel's stamp when there is one (the receiving thread may have
        waited for the lock while a tick ran), else now."""
        now = time.monotonic()
        for level, kind, data in ancillary:
            if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(data) >= _STAMP.size:
                seconds, nanoseconds = _STAMP.unpack_from(data)
                stamped = seconds + 1e-9 * nanoseconds - (time.time() - now)
                if now - 30.0 < stamped <= now:  # else the wall clock stepped meanwhile: the read time instead
                    return stamped - self._t0
        return now - self._t0

    def _serve(self, drone: _Drone, datagram: bytes, address: tuple[str, int], received: float) -> None:
        """Answer one datagram that arrived at simulation time `received`: its commands act then, however late
        the simulation runs."""
        if self.faults.is_silent(drone.index, received) or self._dropped() or not datagram:
            return
        packet = Packet.parse(datagram)
        with self._lock:
            if packet.port == Port.LOG:  # log blocks stream to whoever set them up: a second client that only
                drone.client = address   # sends commands (mapfly land from another terminal) does not take them
            try:
                reply = self._handle(drone, packet, received)
            except (ValueError, IndexError, struct.error) as exc:  # a malformed packet must not stop the server
                logger.warning("drone %d: ignored malformed packet %s: %s", drone.index, datagram.hex(), exc)
                return
        if reply is not None and not self._dropped():
            drone.sock.sendto(reply.encode(), address)

    def _serve_broadcast(self, datagram: bytes, received: float) -> None:
        """One broadcast datagram, received by every drone that hears it at `received` (each may lose it, as a
        radio packet; a silent drone is out of range); nothing is answered."""
        if not datagram:
            return
        packet = Packet.parse(datagram)
        hearing = [d for d in self._drones if not self.faults.is_silent(d.index, received) and not self._dropped()]
        with self._lock:
            for drone in hearing:
                try:
                    self._handle(drone, packet, received)
                except (ValueError, IndexError, struct.error) as exc:
                    logger.warning("broadcast: ignored malformed packet %s: %s", datagram.hex(), exc)
                    return

    def _handle(self, drone: _Drone, packet: Packet, received: float) -> Packet | None:
        """Answer one packet received at simulation time `received`: commands act then (sim.swarm.Swarm.apply),
        answers give the state the simulation has reached."""
        port, t = packet.port, min(received, self.swarm.t)
        if port == Port.LINK:
            if packet.channel == _LINK_SOURCE:
                return packet.reply(_MAGIC)
            return packet  # echo (channel 0) and the scan's null packet (0xFF) are answered in kind
        if port == Port.PLATFORM:
            if packet.channel == _PLATFORM_VERSION and packet.data[:1] == bytes([_GET_PROTOCOL]):
                return packet.reply(bytes([_GET_PROTOCOL, PROTOCOL_VERSION, 0, 0, 0]))
            return None
        if port == Port.PARAM:
            return drone.params.handle(packet)
        if port == Port.LOG:
            return drone.logs.handle(packet, t)
        if port == Port.MEM:
            return drone.memory.handle(packet)
        if port == Port.SUPERVISOR:
            return drone.supervisor.handle(packet, received)
        if port == Port.LOCALIZATION:
            self._localization(drone, packet)
            return None
        if port == Port.SETPOINT_HL and packet.channel == 0:
            try:
                command = commands.decode(packet.data, received)
            except commands.CommandFormatError as exc:
                logger.warning("drone %d: %s", drone.index, exc)
                return None
            if isinstance(command, commands.StartTrajectory) and drone.index in self.faults.lose_start:
                return None  # the fault: this drone's start packets are lost
            if isinstance(command, commands.Land) and drone.index in self.faults.lose_land:
                self.lost_lands[drone.index].append(received)
                return None  # the fault: this drone's land commands are lost
            self.swarm.apply(drone.index, command)
            return None
        if port == Port.COMMANDER and packet.channel == 0 and len(packet.data) >= _RPYT.size:
            if _RPYT.unpack_from(packet.data)[3] == 0:  # zero thrust: the firmware cuts the motors
                self.swarm.apply(drone.index, commands.Stop(received))
            return None
        return None

    def _localization(self, drone: _Drone, packet: Packet) -> None:
        """External positions (extpos, extpose and their packed forms) go to the drone's estimator."""
        data, channel = packet.data, packet.channel
        found: list[tuple[float, float, float]] = []
        orientation = None  # an extpose's quaternion (w, x, y, z), fused by the filter (mm_pose.c)
        if channel == _EXT_POSITION and len(data) >= _POSITION.size:
            found.append(_POSITION.unpack_from(data))
        elif channel == _GENERIC and data[:1] == bytes([_EXT_POSE]) and len(data) >= 1 + _POSE.size:
            x, y, z, qx, qy, qz, qw = _POSE.unpack_from(data, 1)
            found.append((x, y, z))
            orientation = np.array([qw, qx, qy, qz])
        elif channel == _EXT_POSITION_PACKED or (channel == _GENERIC and data[:1] == bytes([_EXT_POSE_PACKED])):
            item = _POSITION_ITEM if channel == _EXT_POSITION_PACKED else _POSE_ITEM
            body = data if channel == _EXT_POSITION_PACKED else data[1:]
            for k in range(len(body) // item.size):
                ident, x, y, z = item.unpack_from(body, k * item.size)[:4]
                if ident == self.radio_id(drone.index):
                    found.append((x / 1000.0, y / 1000.0, z / 1000.0))
        sigma = drone.params.value("locSrv.extPosStdDev")
        if found:
            now = time.monotonic()
            count, first, last, gap = self._external.get(drone.index, (0, now, now, 0.0))
            self._external[drone.index] = (count + 1, first, now, max(gap, now - last))
        for pos in found:  # packed poses: the positions only (their compressed orientations are not decoded)
            self.swarm.external_position(drone.index, np.array(pos), sigma, orientation)

    def external_received(self) -> dict[int, tuple[int, float, float]]:
        """Per drone that received any: (external-position packets received, their rate in Hz, the largest gap
        between two in s)."""
        with self._lock:
            return {i: (n, (n - 1) / (last - first) if last > first else 0.0, gap)
                    for i, (n, first, last, gap) in sorted(self._external.items())}

    def radio_id(self, index: int) -> int:
        """The id a packed external position addresses drone `index` by: the last byte of its address, which for
        a simulated drone is its UDP port (a radio's is the last byte of its radio address)."""
        return (self.base_port + index) & 0xFF

    def true_poses(self) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """(simulation time s, true positions (n, 3) m, attitudes (n, 4) as qx, qy, qz, qw, seconds each drone's
        motors have run (n,)): what a motion-capture system sees, and for how long each drone has flown."""
        with self._lock:
            s = self.swarm
            wxyz = s.dynamics.quat
            return s.t, s.dynamics.pos.copy(), wxyz[:, [1, 2, 3, 0]].copy(), s.flight_time.copy()

    def _simulation_loop(self) -> None:
        """Tick at wall-clock pace. A tick run late is computed at its own simulated instant with the fixed step
        (the clock never skips ahead): behind wall time the loop ticks back to back until it has caught up."""
        while not self._stop.is_set():
            with self._lock:
                due = self._t0 + self.swarm.t
            lag = time.monotonic() - due
            if lag < 0:
                self._stop.wait(-lag)
                continue
            with self._lock:
                began = time.thread_time()
                self._worst_lag = max(self._worst_lag, lag)
                self._late_ticks += lag > LATE
                self.swarm.tick()
                # the wall time this state stands for, as its log packets stamp it: a tick run late under load
                # is still the state at its own simulated instant
                self._truth[0].append(self._unix_minus_monotonic + self._t0 + self.swarm.t)
                self._truth[1].append(self.swarm.dynamics.pos.copy())
                self._truth[2].append(self.swarm.dynamics.vel.copy())
                outgoing = self._log_packets()
                self._busy += time.thread_time() - began
            for drone, packet in outgoing:
                if drone.client is not None and not self._dropped():
                    try:
                        drone.sock.sendto(packet.encode(), drone.client)
                    except OSError:
                        return

    def _log_packets(self) -> list[tuple[_Drone, Packet]]:
        t = self.swarm.t
        sending = [d for d in self._drones if d.logs.due(t) and not self.faults.is_silent(d.index, t)]
        if not sending:
            return []
        values = np.stack([v.column(self.swarm) for v in LOG_VARIABLES], axis=1)
        return [(d, p) for d in sending for p in d.logs.packets(t, values[d.index])]
