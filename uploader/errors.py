"""Errors of the uploader: a refusal before take-off, and a link that did not answer in time."""

from __future__ import annotations

from core.errors import MapflyError


class LinkError(MapflyError):
    """A Crazyflie link failed or did not answer within its timeout (cflib itself would wait forever over UDP)."""

    def __init__(self, uri: str, message: str) -> None:
        self.uri = uri
        self.reason = message
        super().__init__(f"{uri}: {message}")


class PreflightError(MapflyError):
    """The swarm was refused before take-off; nothing was flown. `reasons` maps drone name to what was wrong.

    Drones refused for the same reason (after their link's URI) are named together: ten drones without a radio
    dongle are one line, not ten."""

    def __init__(self, reasons: dict[str, str]) -> None:
        self.reasons = dict(reasons)
        groups: dict[str, list[str]] = {}
        for name, why in self.reasons.items():
            head, sep, rest = why.partition(": ")
            groups.setdefault(rest if sep and "://" in head else why, []).append(name)
        super().__init__("; ".join(
            f"drone {names[0]}: {self.reasons[names[0]]}" if len(names) == 1 else f"drones {', '.join(names)}: {why}"
            for why, names in groups.items()))


class FlightError(MapflyError):
    """A drone failed in flight; the others were landed (or held). `reasons` maps drone name to what went wrong."""

    def __init__(self, reasons: dict[str, str]) -> None:
        self.reasons = dict(reasons)
        super().__init__("; ".join(f"drone {name}: {why}" for name, why in self.reasons.items()))
