"""Errors of the uploader: a refusal before take-off, and a link that did not answer in time."""

from __future__ import annotations

from mapf.errors import MapflyError


class LinkError(MapflyError):
    """A Crazyflie link failed or did not answer within its timeout (cflib itself would wait forever over UDP)."""

    def __init__(self, uri: str, message: str) -> None:
        self.uri = uri
        self.reason = message
        super().__init__(f"{uri}: {message}")


class PreflightError(MapflyError):
    """The swarm was refused before take-off; nothing was flown. `reasons` maps drone name to what was wrong."""

    def __init__(self, reasons: dict[str, str]) -> None:
        self.reasons = dict(reasons)
        super().__init__("; ".join(f"drone {name}: {why}" for name, why in self.reasons.items()))


class FlightError(MapflyError):
    """A drone failed in flight; the others were landed (or held). `reasons` maps drone name to what went wrong."""

    def __init__(self, reasons: dict[str, str]) -> None:
        self.reasons = dict(reasons)
        super().__init__("; ".join(f"drone {name}: {why}" for name, why in self.reasons.items()))
