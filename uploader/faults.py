"""The fault policy: who a fault marks and with what, whether the healthy drones hold (`--on-fault hover`) or land,
and each drone's final outcome once the swarm is down (a drone not confirmed down says so, whatever else
happened to it). The abort itself is `Flight.abort`, which flies what this decides."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from uploader.endings import Down
from uploader.observer import Observer
from uploader.options import FlightOptions
from uploader.results import FAILED, LANDED, NOT_DOWN, OK, STOPPED, Outcome
from uploader.swarm import Drone, Swarm, pause


def mark(drones: Sequence[Drone], reasons: Mapping[str, str], outcome: Outcome, observer: Observer) -> None:
    """Give the drones named in `reasons` that outcome and reason."""
    for d in drones:
        if d.name in reasons:
            d.outcome, d.reason = outcome, reasons[d.name]
            observer.status(d.name, f"{outcome}: {d.reason}")


def hover_time(options: FlightOptions, outcome: Outcome) -> float:
    """How long (s) the healthy drones hold before landing: hover_time on a drone's failure with on_fault="hover",
    else none (an interruption lands at once)."""
    return options.hover_time if options.on_fault == "hover" and outcome == FAILED else 0.0


def hold_others(swarm: Swarm, reasons: Mapping[str, str], seconds: float) -> None:
    """Hold the healthy drones where they are for `seconds` (land the failed ones), then return (no contingency to
    hold at: its hold points are the verified way)."""
    for d in swarm.drones:
        link = swarm.link(d)
        if d.name in reasons:
            continue
        x, y, z = (float(v) for v in link.state[1][:3])
        link.hl.go_to(x, y, z, 0.0, 1.0, group_mask=0)
        swarm.observer.status(d.name, f"holding for {seconds:g} s")
    for d in swarm.drones:
        if d.name in reasons:
            swarm.link(d).hl.land(0.0, 2.0, group_mask=0, yaw=0.0)
    pause(seconds)


def others(drones: Sequence[Drone], outcome: Outcome, cause: str | None) -> None:
    """After an abort for `outcome`, the drones not named get theirs: landed early (with `cause`, default another
    drone failed) after a failure, else the same outcome (an interruption)."""
    default = cause or ("landed because another drone failed" if outcome == FAILED else None)
    for d in drones:
        if d.outcome is None:
            d.outcome = LANDED if outcome == FAILED else outcome
            d.reason = d.reason or default


def landed(drones: Sequence[Drone]) -> dict[str, str]:
    """After the nominal landing: every drone without an outcome is ok if it landed, else failed; returns the
    endings of those that did not land (by name)."""
    problems = {d.name: str(d.ending) for d in drones if d.ending is not None and d.ending.down is not Down.LANDED}
    for d in drones:
        if d.outcome is None:
            d.outcome = FAILED if d.name in problems else OK
    return problems


def settle(drones: Sequence[Drone], observer: Observer) -> None:
    """A drone not confirmed down (or stopped in the air) has that outcome, whatever else happened to it (its
    reason keeps why); every drone that took off shows its ending."""
    for d in drones:
        if d.ending is None:
            continue
        if d.ending.down is not Down.LANDED:
            d.reason = "; ".join(r for r in (d.reason, str(d.ending)) if r)
            d.outcome = NOT_DOWN if d.ending.down is Down.NOT_DOWN else STOPPED
        down = d.ending.down is Down.LANDED
        observer.status(d.name, ("landed" if d.outcome == OK else str(d.outcome)) if down else str(d.ending))
