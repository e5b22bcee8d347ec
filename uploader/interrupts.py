"""Signals during a flight: SIGINT, SIGTERM and SIGHUP (a closed terminal or SSH session) all start the one abort
path (`Flight.abort`, as KeyboardInterrupt); while it brings the drones down, a second Ctrl-C within
EMERGENCY_WINDOW s of the previous one is the operator's emergency stop (`EmergencyStop`: every motor cut, the
drones fall), and any other signal is noted and the landing goes on.

Signal handlers can only be set from the main thread; elsewhere these contexts change nothing."""

from __future__ import annotations

import logging
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

logger = logging.getLogger(__name__)

#: The signals that abort a flight.
SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
#: s: a Ctrl-C this soon after the previous one, while the drones are brought down, cuts every motor.
EMERGENCY_WINDOW = 2.0
#: What the first Ctrl-C prints, when it starts bringing the drones down.
EMERGENCY_HINT = (f"Ctrl-C: landing every drone; press Ctrl-C again within {EMERGENCY_WINDOW:g} s to cut every "
                  "motor at once (an emergency stop: the drones fall)")


class EmergencyStop(BaseException):  # like KeyboardInterrupt: an operator's act, not an error
    """The operator pressed Ctrl-C twice within EMERGENCY_WINDOW s while the drones were brought down."""


class Interrupts:
    """Which signal interrupted a flight and when the last Ctrl-C came; `flying()` turns the signals into
    KeyboardInterrupt, `landing()` into an emergency stop on a quick second Ctrl-C and nothing else."""

    def __init__(self) -> None:
        self.signal: signal.Signals | None = None  # the first signal that interrupted the flight
        self.last_ctrl_c: float | None = None  # PC monotonic s of the latest Ctrl-C

    @contextmanager
    def flying(self) -> Iterator[None]:
        """Within the block every signal of SIGNALS raises KeyboardInterrupt, whatever handler was set before (a
        shell leaves SIGINT ignored in background jobs); the previous handlers come back after."""
        with _handlers(self._interrupt):
            yield

    @contextmanager
    def landing(self, ctrl_c: bool) -> Iterator[None]:
        """Within the block (the drones being brought down) a Ctrl-C within EMERGENCY_WINDOW s of the previous one
        raises EmergencyStop; other signals only log. `ctrl_c`: a Ctrl-C started this landing (it says so, with
        how to stop the motors, and counts as the previous one)."""
        if ctrl_c:
            self.last_ctrl_c = self.last_ctrl_c or time.monotonic()
            logger.warning(EMERGENCY_HINT)
        with _handlers(self._while_landing):
            yield

    @property
    def by_ctrl_c(self) -> bool:
        """Whether the flight was interrupted by Ctrl-C (SIGINT) rather than SIGTERM or SIGHUP."""
        return self.signal is signal.SIGINT

    def _interrupt(self, signum: int, _frame: FrameType | None) -> None:
        sig = signal.Signals(signum)
        self.signal = self.signal or sig
        if sig is signal.SIGINT:
            self.last_ctrl_c = time.monotonic()
        raise KeyboardInterrupt

    def _while_landing(self, signum: int, _frame: FrameType | None) -> None:
        sig = signal.Signals(signum)
        if sig is not signal.SIGINT:
            logger.warning("%s while the drones are brought down: the landing goes on", sig.name)
            return
        now = time.monotonic()
        if self.last_ctrl_c is not None and now - self.last_ctrl_c <= EMERGENCY_WINDOW:
            raise EmergencyStop
        self.last_ctrl_c = now
        logger.warning("the landing goes on; press Ctrl-C again within %g s to cut every motor", EMERGENCY_WINDOW)


@contextmanager
def _handlers(handler: signal._HANDLER) -> Iterator[None]:
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, handler) for sig in SIGNALS}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
