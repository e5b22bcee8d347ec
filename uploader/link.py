"""One Crazyflie through cflib, with a timeout on every wait (over UDP cflib itself would wait forever).

A `CrazyflieLink` connects, sets parameters (confirmed by the drone's echo), writes and reads back the trajectory
memory, streams the state estimate, the controller's set-point (and, where the drone reports it, the moment its
trajectory started), health (Kalman variances, battery) and exposes the high-level commander. It satisfies
`uploader.protocol.DroneLink`. Every blocking call raises `LinkError` naming the URI and the step when the drone
does not answer in time."""

from __future__ import annotations

import logging
import os
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from threading import Event, Lock

import numpy as np
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.high_level_commander import HighLevelCommander
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.mem import MemoryElement
from cflib.crazyflie.param import ParamTocElement

from uploader.errors import LinkError
from uploader.landnow import init_drivers
from uploader.protocol import StateSink
from uploader.timing import DroneClock

logger = logging.getLogger(__name__)

#: Estimated state streamed at the log rate: position (m) and velocity (m/s), world frame. 24 bytes, one block.
STATE_VARS = ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z",
              "stateEstimate.vx", "stateEstimate.vy", "stateEstimate.vz")
#: Health streamed at HEALTH_PERIOD_MS: position variances of the Kalman filter (m²) and battery voltage (V).
HEALTH_VARS = ("kalman.varPX", "kalman.varPY", "kalman.varPZ", "pm.vbat")
HEALTH_PERIOD_MS = 100
#: Health samples kept for the convergence test (Bitcraze's examples use a window of 10 at 10 Hz).
HEALTH_WINDOW = 10
#: The controller's target position (the planner's set-point), streamed at the log rate: it leaves the start
#: exactly when the trajectory starts, which confirms the start without the estimate's noise.
SETPOINT_VARS = ("ctrltarget.x", "ctrltarget.y", "ctrltarget.z")
#: Where a drone reports it (the simulator does): the drone's own clock (s) at which its trajectory last started.
START_VAR = "sim.tStart"


def default_cache_dir() -> Path:
    """Where cflib caches the drones' TOCs (by CRC), so a reconnect skips the download: ~/.cache/mapfly/cflib."""
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "mapfly" / "cflib"


class CrazyflieLink:
    """A connection to one Crazyflie; `timeout` (s) bounds every single wait for an answer."""

    def __init__(self, uri: str, timeout: float = 5.0, cache_dir: Path | None = None,
                 clock: DroneClock | None = None) -> None:
        init_drivers()
        self.uri = uri
        self.timeout = timeout
        self.clock = clock or DroneClock()
        cache = cache_dir or default_cache_dir()
        cache.mkdir(parents=True, exist_ok=True)
        self._cf = Crazyflie(rw_cache=str(cache))
        self._ready = Event()
        self._lost = Event()
        self._why: str | None = None
        self._lock = Lock()
        self._state = np.full(6, np.nan)
        self._state_time = -np.inf
        self._health: deque[np.ndarray] = deque(maxlen=HEALTH_WINDOW)
        self._setpoint = np.full(3, np.nan)
        self._setpoint_time = -np.inf
        self._start_s: float | None = None  # drone clock (s) of its last trajectory start, when it reports one
        self._reports_start = False
        self._last_rx = -np.inf
        self._sink: StateSink | None = None
        self._cf.fully_connected.add_callback(lambda _uri: self._ready.set())
        self._cf.connection_failed.add_callback(self._on_failed)
        self._cf.connection_lost.add_callback(self._on_failed)

    # connection ------------------------------------------------------------------------------------------------
    def connect(self) -> None:
        """Open the link and wait until the log and parameter TOCs and every parameter value have arrived."""
        self._cf.open_link(self.uri)
        deadline = time.monotonic() + self.timeout
        while not self._ready.wait(0.02):
            if self._lost.is_set():
                self.close()
                raise LinkError(self.uri, f"connection failed: {self._why}")
            if time.monotonic() > deadline:
                self.close()
                raise LinkError(self.uri, f"no answer within {self.timeout:g} s (is the drone on and in range?)")

    def close(self, stop_motors: bool = True) -> None:
        """Close the link; cflib sends a zero set-point first, which stops the motors: only after landing. With
        `stop_motors` False (a drone not confirmed down) the link closes without it: closing never cuts a motor
        in the air."""
        self.set_sink(None)
        if not stop_motors:  # shadows the method on this Crazyflie only, which closes for good
            setattr(self._cf.commander, "send_setpoint", lambda *_args: None)  # noqa: B010
        self._cf.close_link()

    @property
    def lost(self) -> str | None:
        """Why the link failed, or None while it is up."""
        return self._why if self._lost.is_set() else None

    def _on_failed(self, _uri: str, message: str) -> None:
        first = str(message).strip().split("\n")[0]  # cflib appends a traceback
        self._why = _plain(" ".join(first.split())[:160] or "link error")
        self._lost.set()

    # parameters -----------------------------------------------------------------------------------------------
    def param(self, name: str) -> str:
        """The value of a parameter as cflib read it at connection."""
        try:
            return str(self._cf.param.get_value(name, timeout=self.timeout))
        except (KeyError, ValueError) as exc:
            raise LinkError(self.uri, f"parameter {name} not in the drone's TOC") from exc

    def read_param(self, name: str) -> str:
        """Ask the drone for a parameter's value now and wait for its answer (a read-back, not cflib's copy)."""
        group, _, field = name.partition(".")
        answered = Event()
        values: list[str] = []

        def on_update(_name: str, value: str) -> None:
            values.append(str(value))
            answered.set()

        self._cf.param.add_update_callback(group=group, name=field, cb=on_update)
        try:
            try:
                self._cf.param.request_param_update(name)
            except KeyError as exc:
                raise LinkError(self.uri, f"parameter {name} not in the drone's TOC") from exc
            self._wait(answered, f"reading {name} back")
        finally:
            self._cf.param.remove_update_callback(group=group, name=field, cb=on_update)
        return values[-1]

    def has_param(self, name: str) -> bool:
        """Whether the drone's parameter TOC has `name`."""
        return self._cf.param.toc.get_element_by_complete_name(name) is not None

    def param_problem(self, name: str, value: float) -> str | None:
        """Why `value` cannot be set as parameter `name` on this drone (from its TOC, no radio traffic): not in
        the TOC, read-only, or not an integer for an integer parameter; None if it can."""
        element = self._cf.param.toc.get_element_by_complete_name(name)
        if element is None:
            return "the drone's firmware has no such parameter"
        if element.access == ParamTocElement.RO_ACCESS:
            return "the parameter is read-only"
        if element.pytype not in ("<f", "<d", "<e") and value != int(value):
            return f"the parameter is an integer ({element.ctype}), got {value:g}"
        return None

    def set_param(self, name: str, value: float) -> None:
        """Set a parameter and wait for the drone's echo of the new value."""
        group, _, field = name.partition(".")
        echoed = Event()

        def on_update(_name: str, _value: str) -> None:
            echoed.set()

        self._cf.param.add_update_callback(group=group, name=field, cb=on_update)
        try:
            try:
                self._cf.param.set_value(name, value)
            except KeyError as exc:
                raise LinkError(self.uri, f"parameter {name} not in the drone's TOC") from exc
            self._wait(echoed, f"setting {name}")
        finally:
            self._cf.param.remove_update_callback(group=group, name=field, cb=on_update)

    # trajectory memory ----------------------------------------------------------------------------------------
    def _trajectory_memory(self) -> MemoryElement:
        mems = self._cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
        if not mems:
            raise LinkError(self.uri, "the drone has no trajectory memory (firmware without the high-level commander?)")
        return mems[0]

    @property
    def trajectory_memory_size(self) -> int:
        """Size of the high-level commander's trajectory memory in bytes (4096 in the firmware)."""
        return int(self._trajectory_memory().size)

    def write_trajectory(self, data: bytes, progress: Callable[[int], None] | None = None) -> None:
        """Write `data` to the trajectory memory at offset 0; `progress(bytes_written)` as acks arrive.

        The timeout applies between two acknowledged chunks, so a long upload never times out while it moves."""
        mem = self._trajectory_memory()
        done, failed = Event(), Event()
        moved = [time.monotonic()]

        def on_done(m: MemoryElement, _addr: int) -> None:
            if m.id == mem.id:
                done.set()

        def on_failed(m: MemoryElement, _addr: int) -> None:
            if m.id == mem.id:
                failed.set()

        def on_progress(_msg: str, percent: int) -> None:
            moved[0] = time.monotonic()
            if progress is not None:
                progress(len(data) * percent // 100)

        self._cf.mem.mem_write_cb.add_callback(on_done)
        self._cf.mem.mem_write_failed_cb.add_callback(on_failed)
        try:
            self._cf.mem.write(mem, 0, bytearray(data), flush_queue=True, progress_cb=on_progress)
            while not done.wait(0.02):
                if failed.is_set():
                    raise LinkError(self.uri, f"the drone refused the trajectory write ({len(data)} bytes)")
                self._check_alive("writing the trajectory")
                if time.monotonic() - moved[0] > self.timeout:
                    raise LinkError(self.uri, f"trajectory upload stalled for {self.timeout:g} s")
        finally:
            self._cf.mem.mem_write_cb.remove_callback(on_done)
            self._cf.mem.mem_write_failed_cb.remove_callback(on_failed)
        if progress is not None:
            progress(len(data))

    def read_trajectory(self, length: int) -> bytes:
        """Read `length` bytes back from the trajectory memory at offset 0."""
        mem = self._trajectory_memory()
        done, failed = Event(), Event()
        out: list[bytes] = []

        def on_read(m: MemoryElement, _addr: int, data: bytearray) -> None:
            if m.id == mem.id:
                out.append(bytes(data))
                done.set()

        def on_failed(m: MemoryElement, _addr: int, _data: bytearray) -> None:
            if m.id == mem.id:
                failed.set()

        self._cf.mem.mem_read_cb.add_callback(on_read)
        self._cf.mem.mem_read_failed_cb.add_callback(on_failed)
        try:
            if not self._cf.mem.read(mem, 0, length):
                raise LinkError(self.uri, "a read of the trajectory memory is already under way")
            limit = self.timeout + 0.05 * -(-length // 24)  # plus 50 ms per 24-byte chunk
            deadline = time.monotonic() + limit
            while not done.wait(0.02):
                if failed.is_set():
                    raise LinkError(self.uri, "the drone refused the trajectory read-back")
                self._check_alive("reading the trajectory back")
                if time.monotonic() > deadline:
                    raise LinkError(self.uri, f"trajectory read-back not finished within {limit:.1f} s")
        finally:
            self._cf.mem.mem_read_cb.remove_callback(on_read)
            self._cf.mem.mem_read_failed_cb.remove_callback(on_failed)
        return out[0]

    # logging --------------------------------------------------------------------------------------------------
    def start_logging(self, period_ms: int) -> None:
        """Stream the state every `period_ms` (10–2540, a multiple of 10) and the health every 100 ms; the set-point
        (and the start instant, where the drone has it) every `period_ms` when the drone has those variables."""
        self._add_log("mapfly_state", STATE_VARS, period_ms, self._on_state)
        self._add_log("mapfly_health", HEALTH_VARS, HEALTH_PERIOD_MS, self._on_health)
        toc = self._cf.log.toc
        if all(toc.get_element_by_complete_name(v) is not None for v in SETPOINT_VARS):
            self._reports_start = toc.get_element_by_complete_name(START_VAR) is not None
            extra = (START_VAR,) if self._reports_start else ()
            self._add_log("mapfly_setpoint", SETPOINT_VARS + extra, period_ms, self._on_setpoint)

    def _add_log(self, name: str, variables: tuple[str, ...], period_ms: int,
                 cb: Callable[[int, dict[str, float], LogConfig], None]) -> None:
        conf = LogConfig(name=name, period_in_ms=period_ms)
        for var in variables:
            conf.add_variable(var, "float")
        started = Event()
        conf.started_cb.add_callback(lambda _conf, ok: started.set() if ok else None)
        conf.data_received_cb.add_callback(cb)
        try:
            self._cf.log.add_config(conf)
        except KeyError as exc:
            raise LinkError(self.uri, f"log variable missing from the drone's TOC: {exc.args[0]}") from exc
        except AttributeError as exc:
            raise LinkError(self.uri, f"log block {name} refused: {exc}") from exc
        conf.start()
        self._wait(started, f"starting log block {name}")

    def _on_state(self, timestamp: int, data: dict[str, float], _conf: LogConfig) -> None:
        arrival = time.monotonic()
        t = self.clock.to_pc(timestamp, arrival)
        state = np.array([data[v] for v in STATE_VARS])
        with self._lock:
            self._state, self._state_time, self._last_rx = state, t, arrival
            sink = self._sink
        if sink is not None:
            sink(t, state)

    def _on_setpoint(self, timestamp: int, data: dict[str, float], _conf: LogConfig) -> None:
        t = self.clock.to_pc(timestamp, time.monotonic())
        with self._lock:
            self._setpoint, self._setpoint_time = np.array([data[v] for v in SETPOINT_VARS]), t
            started = data.get(START_VAR)
            if started is not None and started >= 0:
                self._start_s = float(started)

    def _on_health(self, _timestamp: int, data: dict[str, float], _conf: LogConfig) -> None:
        with self._lock:
            self._health.append(np.array([data[v] for v in HEALTH_VARS]))
            self._last_rx = time.monotonic()

    def set_sink(self, sink: StateSink | None) -> None:
        """Send every further state sample to `sink` (None: stop)."""
        with self._lock:
            self._sink = sink

    @property
    def state(self) -> tuple[float, np.ndarray]:
        """The latest state sample: (PC monotonic time, [x, y, z, vx, vy, vz]); NaNs before the first."""
        with self._lock:
            return self._state_time, self._state.copy()

    @property
    def setpoint(self) -> tuple[float, np.ndarray]:
        """The latest set-point sample: (PC monotonic time, [x, y, z]); NaNs before the first or without one."""
        with self._lock:
            return self._setpoint_time, self._setpoint.copy()

    @property
    def reports_start(self) -> bool:
        """Whether the drone logs the moment its trajectory starts (`START_VAR`; the simulator does)."""
        return self._reports_start

    @property
    def start_instant(self) -> float | None:
        """PC monotonic time (s) at which the drone's trajectory last started, by its own clock; None if the drone
        does not report it (real firmware) or has not started one."""
        with self._lock:
            started = self._start_s
        return None if started is None else self.clock.drone_to_pc(started)

    @property
    def health(self) -> np.ndarray:
        """The latest health samples, (k ≤ 10, 4): varPX, varPY, varPZ (m²), vbat (V)."""
        with self._lock:
            return np.array(self._health).reshape(-1, len(HEALTH_VARS))

    @property
    def silent_for(self) -> float:
        """Seconds since the last log packet arrived."""
        with self._lock:
            return time.monotonic() - self._last_rx

    # high-level commander --------------------------------------------------------------------------------------
    @property
    def hl(self) -> HighLevelCommander:
        """cflib's high-level commander of this drone (fire-and-forget packets)."""
        return self._cf.high_level_commander

    def send_extpos(self, position: np.ndarray, quaternion: np.ndarray | None = None) -> None:
        """Send an external position (m) to the drone's estimator (cflib's extpos), with the orientation
        (qx, qy, qz, qw) as a pose when given (extpose); fire-and-forget, as a motion-capture stream is."""
        x, y, z = (float(v) for v in position[:3])
        if quaternion is None:
            self._cf.extpos.send_extpos(x, y, z)
        else:
            qx, qy, qz, qw = (float(v) for v in quaternion)
            self._cf.extpos.send_extpose(x, y, z, qx, qy, qz, qw)

    # helpers ---------------------------------------------------------------------------------------------------
    def _check_alive(self, step: str) -> None:
        if self._lost.is_set():
            raise LinkError(self.uri, f"link lost while {step}: {self._why}")

    def _wait(self, event: Event, step: str) -> None:
        deadline = time.monotonic() + self.timeout
        while not event.wait(0.02):
            self._check_alive(step)
            if time.monotonic() > deadline:
                raise LinkError(self.uri, f"no answer within {self.timeout:g} s while {step}")


#: cflib's words for a missing radio, and what a user does about it.
NO_RADIO = "Cannot find a Crazyradio Dongle"


def _plain(why: str) -> str:
    """cflib's first line of a failed link, said so that a user knows what to do (cflib's own words kept)."""
    if NO_RADIO in why:
        return f"no Crazyradio found (cflib: {NO_RADIO}): plug one in, or fly the simulator (--sim)"
    return why
