"""Land (or stop) drones now, from any process: `mapfly land` in a second terminal while `mapfly go` flies.

It opens only cflib's link driver for each URI (no TOC download, so it takes milliseconds, not seconds) and sends
the high-level commander's land — to every group (mask 0) — `repeats` times, as Crazyswarm2 repeats its
broadcasts against lost packets; `stop` cuts the motors instead (the emergency). The drones' own flight process,
if any, sees its drones leave their trajectories and lands the rest itself. It imports nothing of mapfly (only
cflib): the watchdog (`uploader.watchdog`) runs on it in a process of its own that must start fast, keeping the
drivers open (`Links`) while it flies the timed commands of the abort contingency."""

from __future__ import annotations

import functools
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import cflib.crtp
from cflib.crazyflie.high_level_commander import HighLevelCommander
from cflib.crtp import get_link_driver

REPEATS = 3
GAP = 0.02  # s between two repeats
SETTLE = 0.1  # s after the last send for the link to report an error


@functools.cache
def init_drivers() -> None:
    """Register cflib's link drivers once per process (cflib appends to a global list on every call)."""
    cflib.crtp.init_drivers()


#: The protocol version a bare link driver assumes (it cannot ask): go_to_2 and the other version-2 commands
#: exist from protocol 8 (firmware 2021.06) on; crazyflie-firmware master reports 12.
PROTOCOL_VERSION = 12


class _Platform:
    def get_protocol_version(self) -> int:
        return PROTOCOL_VERSION


class _Driver:
    """What HighLevelCommander needs of a Crazyflie (send_packet, the protocol version), over a bare link driver."""

    def __init__(self, driver: Any) -> None:
        self._driver = driver
        self.platform = _Platform()

    def send_packet(self, pk: Any) -> None:
        self._driver.send_packet(pk)


def land_now(uris: Sequence[str], duration: float, *, stop: bool = False, repeats: int = REPEATS
             ) -> dict[str, str | None]:
    """Send land (descend to the floor in `duration` s) or stop to every URI; per URI None when sent, else why
    not (no driver for the URI, the link could not be opened)."""
    if stop:
        return send_now(uris, lambda hl: hl.stop(group_mask=0), repeats=repeats)
    return send_now(uris, lambda hl: hl.land(0.0, duration, group_mask=0, yaw=0.0), repeats=repeats)


def send_now(uris: Sequence[str], act: Callable[[HighLevelCommander], None], *, repeats: int = REPEATS
             ) -> dict[str, str | None]:
    """Call `act` with a high-level commander over a bare link driver to every URI, `repeats` times; per URI None
    when sent, else why not."""
    init_drivers()

    def one(uri: str) -> str | None:
        errors: list[str] = []
        try:
            driver = get_link_driver(uri, lambda *_: None, lambda message: errors.append(str(message)))
        except Exception as exc:  # cflib raises bare Exceptions (no Crazyradio, bad URI)
            return " ".join(str(exc).split())[:160] or type(exc).__name__
        if driver is None:
            return "no cflib driver for this URI"
        try:
            hl = HighLevelCommander(_Driver(driver))
            for _ in range(repeats):
                act(hl)
                time.sleep(GAP)
            time.sleep(SETTLE)  # a refused or dead link reports itself meanwhile
        except Exception as exc:
            return " ".join(str(exc).split())[:160] or type(exc).__name__
        finally:  # closing waits up to a second for the driver's reader: not worth waiting for
            threading.Thread(target=driver.close, name="mapfly-land-close", daemon=True).start()
        if errors:
            return "link error: " + " ".join(errors[0].split("\n")[0].split())[:160]
        return None

    with ThreadPoolExecutor(max_workers=max(1, len(uris)), thread_name_prefix="mapfly-land") as pool:
        return dict(zip(uris, pool.map(one, uris), strict=True))


class Links:
    """Bare link drivers kept open to some URIs, for a sequence of timed commands (the watchdog's contingency):
    opening one per command would make each late by the SETTLE the check for a refused link costs."""

    def __init__(self, uris: Sequence[str]) -> None:
        init_drivers()
        self._drivers: dict[str, Any] = {}
        self._errors: dict[str, list[str]] = {uri: [] for uri in uris}
        self.why: dict[str, str | None] = {}  # per URI None when open, else why not
        for uri in uris:
            self._open(uri)

    def _open(self, uri: str) -> None:
        try:
            driver = get_link_driver(uri, lambda *_: None, self._errors[uri].append)
        except Exception as exc:  # cflib raises bare Exceptions (no Crazyradio, bad URI)
            self.why[uri] = " ".join(str(exc).split())[:160] or type(exc).__name__
            return
        if driver is None:
            self.why[uri] = "no cflib driver for this URI"
            return
        self._drivers[uri] = driver
        self.why[uri] = None

    def send(self, acts: Mapping[str, Callable[[HighLevelCommander], None]], repeats: int = 1
             ) -> dict[str, str | None]:
        """Call each URI's `act` with its commander now (all drones first, then the repeats, GAP s apart); per
        URI None when sent, else why not. A link that did not open is tried again (a Crazyradio is free only once
        the process that held it exited)."""
        for uri in acts:
            if uri not in self._drivers and uri in self._errors:
                self._open(uri)
        result: dict[str, str | None] = {uri: self.why.get(uri, "not opened") for uri in acts}
        for n in range(repeats):
            if n:
                time.sleep(GAP)
            for uri, act in acts.items():
                if uri not in self._drivers:
                    continue
                try:
                    act(HighLevelCommander(_Driver(self._drivers[uri])))
                except Exception as exc:
                    result[uri] = " ".join(str(exc).split())[:160] or type(exc).__name__
        for uri in acts:
            if result[uri] is None and self._errors[uri]:
                result[uri] = "link error: " + " ".join(self._errors[uri][0].split("\n")[0].split())[:160]
        return result

    def close(self) -> None:
        """Close every driver (in the background: closing waits up to a second for each driver's reader)."""
        for driver in self._drivers.values():
            threading.Thread(target=driver.close, name="mapfly-land-close", daemon=True).start()
        self._drivers = {}
