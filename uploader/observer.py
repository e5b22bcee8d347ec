"""Progress of a flight for people: a status line per drone and upload progress (the CLI draws them)."""

from __future__ import annotations

import logging
from typing import Protocol

logger = logging.getLogger(__name__)


class Observer(Protocol):
    """Receives progress: a status line per drone and upload progress in bytes (the CLI draws them)."""

    def status(self, name: str, text: str) -> None: ...

    def upload(self, name: str, done: int, total: int) -> None: ...


class Quiet:
    """An observer that only logs."""

    def status(self, name: str, text: str) -> None:
        logger.info("drone %s: %s", name, text)

    def upload(self, name: str, done: int, total: int) -> None:
        logger.debug("drone %s: uploaded %d/%d bytes", name, done, total)
