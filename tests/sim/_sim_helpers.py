"""Bounded waits for cflib calls and callbacks (cflib itself waits forever over UDP when a reply is missing)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TypeVar

import pytest

T = TypeVar("T")
WAIT = 10.0  # s, bound on any single cflib wait over loopback


def within(seconds: float, call: Callable[[], T]) -> T:
    """Run a blocking cflib call in a thread; fail the test instead of hanging if it does not return in time."""
    result: list[T] = []
    errors: list[BaseException] = []

    def target() -> None:
        try:
            result.append(call())
        except BaseException as exc:  # re-raised in the test's thread
            errors.append(exc)

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(seconds)
    if thread.is_alive():
        pytest.fail(f"cflib call did not return within {seconds} s")
    if errors:
        raise errors[0]
    return result[0]


def wait_for(event: threading.Event, what: str, seconds: float = WAIT) -> None:
    """Wait for an event set by a cflib callback, failing with `what` on timeout."""
    if not event.wait(seconds):
        pytest.fail(f"timed out after {seconds} s waiting for {what}")
